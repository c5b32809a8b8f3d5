"""``torchfem run compliance``: JSON output, config files, resume and user errors."""

import json

import pytest

from cli.main import main


def run_json(capsys, *args):
    assert main(["run", "compliance", *args, "--json", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1  # exactly one JSON object on stdout
    return json.loads(out)


def test_cli_json_and_resume(tmp_path, capsys):
    out = tmp_path / "mbb"
    common = ["--nelx", "20", "--nely", "6", "--rmin", "1.5", "--filter", "density"]
    a = run_json(capsys, *common, "--max-iter", "3", "--checkpoint-every", "1", "--out", str(out))
    assert {"iterations", "compliance", "volume_fraction", "history", "time_s"} <= set(a)
    assert a["iterations"] == 3 and len(a["history"]) == 3
    assert abs(a["volume_fraction"] - 0.5) < 1e-3
    b = run_json(capsys, *common, "--max-iter", "5", "--resume", "--out", str(out))
    assert b["iterations"] == 5 and b["history"][:3] == a["history"]
    meta = json.loads((out / "result.json").read_text())
    assert meta["summary"]["iterations"] == 5


def test_cli_config_and_3d(tmp_path, capsys):
    cfg = tmp_path / "p.toml"
    cfg.write_text('base = "cantilever"\nshape = [8, 4, 2]\noptimizer = "mma"\n')
    r = run_json(capsys, "--config", str(cfg), "--max-iter", "2", "--out", str(tmp_path / "c"))
    assert r["shape"] == [8, 4, 2] and r["iterations"] == 2


@pytest.mark.parametrize(
    "args, message",
    [
        (["--problem", "tower"], "invalid choice: 'tower' (choose from 'mbb', 'cantilever'"),
        (["--volfrac", "1.5"], "volfrac = 1.5: Input should be less than or equal to 1"),
        (["--config", "missing.toml"], "does not exist"),
    ],
)
def test_cli_user_errors(tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) as exc:
        main(["run", "compliance", *args, "--out", str(tmp_path / "x"), "--no-progress"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
