"""docs/guide/new-method.md is a working template: its code, loaded as ``designs.springs`` and
``cli.run_springs``, is a design method the command line runs, checks and resumes, and it finds
the closed-form optimum (uniform sections, compliance P² n² / V)."""

from __future__ import annotations

import json
import re
import sys
import types
from pathlib import Path

import pytest

import cli.main

PAGE = Path(__file__).resolve().parents[2] / "docs" / "guide" / "new-method.md"


@pytest.fixture
def springs(monkeypatch):
    blocks = re.findall(r"```python\n(.*?)```", PAGE.read_text(), flags=re.S)
    method, command = blocks[0], blocks[1]
    for name, code, package in (
        ("designs.springs", method, "designs"),
        ("cli.run_springs", command, "cli"),
    ):
        module = types.ModuleType(name)
        module.__package__ = package
        monkeypatch.setitem(sys.modules, name, module)  # dataclasses look their module up
        exec(compile(code, f"<{name}>", "exec"), module.__dict__)
    monkeypatch.setattr(cli.main, "RUNNERS", (*cli.main.RUNNERS, "cli.run_springs"))
    return sys.modules["designs.springs"]


def _run(capsys, *argv):
    code = cli.main.main(["run", "springs", *argv, "--json"])
    return code, json.loads(capsys.readouterr().out)


def test_the_guide_method_runs_from_the_command_line(springs, tmp_path, capsys):
    code, report = _run(capsys, "--n", "12", "--volume", "6", "--out", str(tmp_path / "a"))
    assert code == 0
    assert report["compliance"] == pytest.approx(12**2 / 6.0, rel=1e-6)  # P² n² / V
    meta = json.loads((tmp_path / "a" / "result.json").read_text())
    assert meta["design"] == "springs" and meta["problem"]["n"] == 12


def test_the_guide_method_resumes_and_validates(springs, tmp_path, capsys):
    out = str(tmp_path / "b")
    start = ["--n", "3", "--start", "1,2,3", "--out", out]
    _, first = _run(capsys, *start, "--max-iter", "5")
    _, resumed = _run(capsys, *start, "--max-iter", "30", "--resume")
    _, straight = _run(capsys, *start[:-1], str(tmp_path / "c"), "--max-iter", "30")
    assert first["iterations"] == 5
    strip = lambda r: {k: v for k, v in r.items() if k not in ("out", "files")}
    assert strip(resumed) == strip(straight)  # bit for bit where the straight run ends
    for argv, message in (
        (["--n", "0"], "n = 0: Input should be greater than 0"),
        (["--volume", "nan"], "volume = nan: Input should be a finite number"),
        (["--n", "3", "--start", "1,2"], "start has 2 values for 3 springs"),
    ):
        with pytest.raises(SystemExit) as exc:
            cli.main.main(["run", "springs", *argv, "--out", str(tmp_path / "x")])
        assert exc.value.code == 2 and message in capsys.readouterr().err
