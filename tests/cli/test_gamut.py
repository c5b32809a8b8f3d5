"""``torchfem gamut build|show``: a small database end to end, and one-line errors for what a
user gets wrong."""

import json

import numpy as np
from helpers import usage_error

from cli.main import main
from designs.twoscale.database import load_database


def test_build_writes_a_database_and_show_summarizes_it(tmp_path, capsys):
    out = tmp_path / "db.npz"
    argv = ["gamut", "build", "--dim", "2", "--symmetry", "cubic", "--materials", "void,1",
            "--resolution", "12", "--initial", "60", "--samples", "20", "--continuous", "2",
            "--mma-steps", "3", "--cycles", "1", "--seed", "3", "--json",
            "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 1
    r = json.loads(lines[0])
    db = load_database(out)
    assert r["cells"] == len(db) > 0 and r["resolution"] == 12 and r["out"] == str(out)
    assert db.info["settings"]["seed"] == 3 and db.is_void
    assert main(["gamut", "show", str(out), "--png", str(tmp_path / "g.png"), "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["cells"] == len(db) and (tmp_path / "g.png").read_bytes()[:4] == b"\x89PNG"
    assert main(["gamut", "show", "2d-cubic"]) == 0
    assert "cells" in capsys.readouterr().out


def test_wrong_input_exits_with_one_line(tmp_path, capsys):
    out = str(tmp_path / "db.npz")
    (tmp_path / "bad.npz").write_bytes(b"not a zip file")
    cases = [
        (["gamut", "build", "--dim", "3", "--out", out], "--dim 3"),
        (["gamut", "build", "--symmetry", "orthotropic", "--out", out], "orthotropic"),
        (["gamut", "build", "--materials", "steel,1", "--out", out], "steel"),
        (["gamut", "build", "--materials", "2,1", "--out", out], "soft material"),
        (["gamut", "build", "--resolution", "15", "--out", out], "--resolution"),
        (["gamut", "build", "--nu", "0.7", "--out", out], "Poisson"),
        (["gamut", "build", "--out", str(tmp_path / "db.txt")], ".npz"),
        (["gamut", "build", "--out", str(tmp_path / "no" / "dir" / "db.npz")], "db.npz"),
        (["gamut", "build"], "--out"),
        (["gamut", "show", str(tmp_path / "missing.npz")], "no such database"),
        (["gamut", "show", str(tmp_path / "bad.npz")], "not a database"),
        (["gamut"], "ACTION"),
    ]
    for argv, words in cases:
        err = usage_error(capsys, argv)
        assert words in err and len(err.strip().splitlines()) == 1, (argv, err)
    assert not np.any([p.name.startswith(".") for p in tmp_path.iterdir()])
