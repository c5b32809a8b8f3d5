"""``torchfem run compliance``: JSON output, config files, resume and user errors."""

import json

import pytest
from helpers import usage_error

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
        (["--volfrac", "half"], "argument --volfrac: 'half' is not a number"),
        (["--volfrac", "nan"], "volfrac = nan: Input should be a finite number"),
        (["--nelx", "0"], "shape[0] = 0: Input should be greater than 0"),
        (["--max-iter", "2.5"], "argument --max-iter: '2.5' is not a whole number"),
        (["--optimizer", "adam"], "invalid choice: 'adam'"),
        (["--symmetry", "q"], "symmetry[0] = 'q': Input should be 'x', 'y' or 'z'"),
        (["--backend", "petsc"], "backend = 'petsc': choose one of auto"),
        (["--device", "cuda:7"], "device 'cuda:7' is not available here"),
        (["--resume"], "no checkpoint to resume in"),
        (["--checkpoint-every", "-1"], "checkpoint_every = -1: Input should be greater than"),
        (["--nelx", "200000", "--nely", "100000"], "a 200000 x 100000 grid needs about"),
        (["--nelx", "600", "--max-memory", "100MB"], "more than the max_memory limit of 95.4"),
        (["--max-memory", "lots"], "max_memory = 'lots': could not parse"),
    ],
)
def test_cli_user_errors(tmp_path, capsys, args, message):
    err = usage_error(
        capsys, ["run", "compliance", *args, "--out", str(tmp_path / "x"), "--no-progress"]
    )
    assert message in err and "Traceback" not in err


@pytest.mark.parametrize(
    "text, message",
    [
        ('shape = "abc"', "shape = 'abc': Input should be a valid list"),
        ('volfrac = "half"', "volfrac = 'half': Input should be a valid number"),
        ("volfrac = true", "volfrac = True: Input should be a valid number"),
        ("max_iter = 1.5", "max_iter = 1.5: Input should be a valid integer"),
        ("colour = 3", "unknown key 'colour'; valid keys: name, shape"),
        ('[[loads]]\nforce = [0, -1]\nbox = [[0, 0], [1, 1]]\nkind = "point"', "unknown key"),
        ("[[loads]]\nforce = 3\nbox = [[0, 0], [1, 1]]", "loads[0].force = 3: Input should be a"),
        ('base = "mbb"\nshape = [20, 6]\nvolfrac = -1', "volfrac = -1"),
        ('base = "tower"', "unknown problem 'tower'"),
        ("volfrac = [", "is not valid TOML"),
    ],
)
def test_cli_config_errors(tmp_path, capsys, text, message):
    """A type error in any config key ends in one line naming the key, the value and what is
    valid."""
    cfg = tmp_path / "p.toml"
    cfg.write_text(text + "\n")
    err = usage_error(
        capsys, ["run", "compliance", "--config", str(cfg), "--out", str(tmp_path / "x")]
    )
    assert err.count("\n") == 1 and err.startswith("torchfem: error: "), err
    assert message in err, err


def test_cli_out_is_a_file(tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("x")
    err = usage_error(
        capsys, ["run", "compliance", "--nelx", "6", "--nely", "3", "--out", str(target)]
    )
    assert "exists and is not a directory" in err
