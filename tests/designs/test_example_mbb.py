"""docs/examples/plot_mbb.py (reduced size) reproduces top88 on the same 30 × 10 beam."""

import os
import runpy
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))
from top88_numpy import top88  # noqa: E402


def user_lines(path):
    """Lines of code, not counting the docstring, comments and blank lines."""
    text = path.read_text().split('"""', 2)[2]
    return [ln for ln in text.splitlines() if ln.strip() and not ln.strip().startswith("#")]


def test_mbb_example_small(capsys, monkeypatch):
    monkeypatch.setitem(os.environ, "TORCHFEM_EXAMPLE_SMALL", "1")
    runpy.run_path(str(ROOT / "docs" / "examples" / "plot_mbb.py"), run_name="__main__")
    out = capsys.readouterr().out
    _, ref = top88(30, 10, 0.5, 3.0, 1.5, 1)
    assert f"iterations: {len(ref['compliance'])}," in out
    assert f"compliance: {ref['compliance'][-1]:.4f}" in out
    assert len(user_lines(ROOT / "docs" / "examples" / "plot_mbb.py")) < 30


def test_compliance_gallery_small(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(os.environ, "TORCHFEM_EXAMPLE_SMALL", "1")
    monkeypatch.setitem(os.environ, "TORCHFEM_EXAMPLE_OUT", str(tmp_path))
    runpy.run_path(str(ROOT / "docs" / "examples" / "plot_lbracket_bridge.py"), run_name="__main__")
    out = capsys.readouterr().out
    assert "lbracket: 10 iterations" in out and "bridge: 10 iterations" in out
    for name in ("lbracket", "bridge"):
        assert (tmp_path / name / "design.png").is_file()
        assert (tmp_path / name / "result.json").is_file()
