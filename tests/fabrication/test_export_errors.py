"""``torchfem export`` and ``render`` on bad input: one line on stderr, exit code 2, no traceback,
and no file written (not the requested ones, not a temporary one, nothing in the result)."""

import json
import os
import re

import numpy as np
import pytest
from fab_fields import annulus, sphere
from fab_resultdirs import write_result
from helpers import usage_error

import fabrication.exporters
from torchfem.errors import TorchFEMError


def _two_blocks():
    d = np.zeros((24, 12))
    d[2:10, 2:10] = 1
    d[12:20, 2:10] = 1  # 2 cells (2 mm) to the right of the first
    return d


def _edit_json(res, **changes):
    meta = json.loads((res / "result.json").read_text())
    meta.update(changes)
    (res / "result.json").write_text(json.dumps(meta))


def _edit_npz(res, **changes):
    with np.load(res / "result.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays.update(changes)
    np.savez(res / "result.npz", **arrays)


def make_result(res, setup):
    """The result directory ``res`` of one kind of (bad) input."""
    if setup == "missing":
        return
    if setup == "empty":
        res.mkdir()
        return
    field = {"two_blocks": _two_blocks(), "faint": 0.6 * annulus(), "sphere": sphere(10, 3.0)}
    write_result(res, field.get(setup, annulus()))
    if setup == "bad_json":
        (res / "result.json").write_text('{"format_version": 1, "design": ')
    elif setup == "json_list":
        (res / "result.json").write_text("[1, 2]")
    elif setup == "bad_npz":
        (res / "result.npz").write_bytes(b"PK\x03\x04 truncated")
    elif setup == "text_density":
        _edit_npz(res, density=np.full((48, 48), "x"))
    elif setup == "empty_grid":
        _edit_npz(res, density=np.zeros((0, 48)), grid_shape=np.array([0, 48]))
    elif setup == "version2":
        _edit_json(res, format_version=2)
    elif setup == "version_true":
        _edit_json(res, format_version=True)


CASES = {
    # kerf and geometry: the annulus is 40 x 40 mm at 1 mm cells, its hole 18 mm across
    "kerf larger than the part": (
        "annulus",
        ["--kerf-mm", "50"],
        r"kerf_mm=50 is as large as the part: the part is 40 x 40 mm$",
    ),
    "kerf wider than the hole": (
        "annulus",
        ["--kerf-mm", "20"],
        r"kerf_mm=20 closes 1 of the part's 1 holes \(the part is 40 x 40 mm; the narrowest hole "
        r"is 1[78](\.\d+)? mm across\)",
    ),
    "kerf wider than the gap": (
        "two_blocks",
        ["--kerf-mm", "3", "--keep", "all"],
        r"kerf_mm=3 joins parts that are 2 mm apart",
    ),
    "kerf nan": (
        "annulus",
        ["--kerf-mm", "nan"],
        r"--kerf-mm must be a number of mm >= 0, got nan$",
    ),
    "kerf negative": ("annulus", ["--kerf-mm", "-0.1"], r"--kerf-mm must be .* got -0\.1"),
    "threshold leaves nothing": ("faint", ["--threshold", "0.7"], r"all void at threshold 0\.7"),
    "threshold nan": ("annulus", ["--threshold", "nan"], r"open interval \(0, 1\), got nan"),
    "threshold one": ("annulus", ["--threshold", "1"], r"open interval \(0, 1\), got 1\.0"),
    "cell size zero": ("annulus", ["--cell-size-mm", "0"], r"--cell-size-mm must be a positive"),
    "cell size negative": ("annulus", ["--cell-size-mm", "-2"], r"--cell-size-mm .* got -2\.0"),
    "cell size nan": ("annulus", ["--cell-size-mm", "nan"], r"--cell-size-mm .* got nan"),
    "cell size inf": ("annulus", ["--cell-size-mm", "inf"], r"--cell-size-mm .* got inf"),
    "width nan": ("annulus", ["--width-mm", "nan"], r"--width-mm must be a positive"),
    "thickness zero": ("annulus", ["--thickness-mm", "0"], r"--thickness-mm must be a positive"),
    "min feature inf": ("annulus", ["--min-feature-mm", "inf"], r"--min-feature-mm .* got inf"),
    "upsample zero": ("annulus", ["--upsample", "0"], r"--upsample must be in 1\.\.16, got 0"),
    "upsample huge": ("annulus", ["--upsample", "100000"], r"--upsample must be in 1\.\.16"),
    "smooth negative": ("sphere", ["--smooth", "-1"], r"--smooth must be an iteration count"),
    # result directories
    "missing result": ("missing", [], r"result directory '.*r' does not exist"),
    "empty result directory": ("empty", [], r"not a result directory: result.json is missing"),
    "corrupt result.json": ("bad_json", [], r"corrupt '.*result.json'"),
    "result.json not an object": ("json_list", [], r"corrupt '.*result.json': expected a JSON"),
    "corrupt result.npz": ("bad_npz", [], r"corrupt '.*result.npz'"),
    "density of text": ("text_density", [], r"density must be float64 numbers, got <U1"),
    "empty grid": ("empty_grid", [], r"density has shape \(0, 48\), grid_shape is \(0, 48\)"),
    "other format_version": ("version2", [], r"format_version 2; this reader knows \(1,\)"),
    "format_version true": ("version_true", [], r"format_version True; this reader knows"),
    "cut paths of a 3D result": ("sphere", [], r"--svg needs a 2D result"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_export_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, case):
    setup, extra, message = CASES[case]
    res = tmp_path / "r"
    make_result(res, setup)
    before = sorted(os.listdir(res)) if res.is_dir() else None
    outputs = ["--svg", str(tmp_path / "a.svg"), "--stl", str(tmp_path / "a.stl")]
    if setup == "sphere":  # a printable result: the STL alone would be fine
        outputs += ["--3mf", str(tmp_path / "a.3mf")]
    err = usage_error(capsys, ["export", str(res), *outputs, *extra])
    assert len(err.splitlines()) == 1 and err.startswith("torchfem: error: "), err
    assert "Traceback" not in err
    assert re.search(message, err), err
    assert sorted(os.listdir(tmp_path)) == (["r"] if setup != "missing" else [])
    if before is not None:
        assert sorted(os.listdir(res)) == before


@pytest.mark.parametrize(
    "setup, extra, message",
    [
        ("bad_npz", [], r"corrupt '.*result.npz'"),
        ("annulus", ["--width-mm", "-5"], r"--width-mm must be a positive number of mm, got -5"),
        ("faint", ["--threshold", "0.9"], r"all void at threshold 0\.9"),
    ],
)
def test_bad_render_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, setup, extra, message):
    res = tmp_path / "r"
    make_result(res, setup)
    err = usage_error(capsys, ["render", str(res), "--png", str(tmp_path / "a.png"), *extra])
    assert len(err.splitlines()) == 1 and re.search(message, err), err
    assert sorted(os.listdir(tmp_path)) == ["r"]


def test_render_of_a_mesh_file_without_triangles(tmp_path, capsys):
    (tmp_path / "empty.stl").write_text("solid empty\nendsolid empty\n")
    err = usage_error(
        capsys, ["render", str(tmp_path / "empty.stl"), "--png", str(tmp_path / "a.png")]
    )
    assert "holds no triangles" in err and len(err.splitlines()) == 1
    assert sorted(os.listdir(tmp_path)) == ["empty.stl"]


def test_a_failing_writer_leaves_every_file_as_it_was(tmp_path, capsys, monkeypatch):
    """All or none: the DXF writer fails after the SVG is written; the SVG's old content stays,
    no new file appears, no temporary file is left."""
    res = write_result(tmp_path / "r", annulus())
    (tmp_path / "a.svg").write_text("old svg")

    def broken_dxf(obj, path, **_):
        path.write_bytes(b"half a DXF")
        raise TorchFEMError("the DXF writer failed")

    monkeypatch.setitem(fabrication.exporters._EXPORTERS, ".dxf", broken_dxf)
    args = ["export", str(res), "--svg", str(tmp_path / "a.svg"), "--dxf", str(tmp_path / "a.dxf")]
    err = usage_error(capsys, args + ["--png", str(tmp_path / "a.png")])
    assert err == "torchfem: error: the DXF writer failed\n"
    assert sorted(os.listdir(tmp_path)) == ["a.svg", "r"]
    assert (tmp_path / "a.svg").read_text() == "old svg"
