"""``torchfem export`` and ``torchfem render`` on result directories."""

import json

import matplotlib.image
import numpy as np
import pytest
import trimesh
from fab_fields import annulus, sphere
from fab_readback import dxf_rings, signed_area, svg_rings
from fab_resultdirs import write_result
from helpers import usage_error

from cli.main import main
from fabrication import keep_components
from fabrication._components import threshold
from fabrication._contours import upsample


def _run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out


def _export_json(capsys, result, stem, width_mm):
    """``torchfem export RESULT --svg STEM.svg --dxf STEM.dxf --stl STEM.stl --png STEM.png
    --width-mm WIDTH_MM --kerf-mm 0 --json``: (exit code, captured output, the files by format)."""
    files = {f: f"{stem}.{f}" for f in ("svg", "dxf", "stl", "png")}
    outputs = [a for f, p in files.items() for a in (f"--{f}", p)]
    argv = ["export", str(result), *outputs, "--width-mm", str(width_mm), "--kerf-mm", "0"]
    return *_run(capsys, *argv, "--json"), files


@pytest.fixture()
def result2d(tmp_path):
    d = annulus()
    d[1:3, 1:3] = 1  # a loose piece away from the anchors
    anchors = np.zeros(d.shape, bool)
    anchors[20:28, 4:6] = True
    return write_result(tmp_path / "r2", d, anchors)


def test_export_2d_json(result2d, tmp_path, capsys):
    code, out, files = _export_json(capsys, result2d, tmp_path / "part", 96)
    assert code == 0 and out.err == ""
    rep = json.loads(out.out)  # exactly one JSON object
    assert rep["cell_size_mm"] == [2.0, 2.0]
    assert rep["components_removed"] == {"count": 1, "area_mm2": 16.0, "cells": 4}
    by_fmt = {f["format"]: f for f in rep["files"]}
    assert set(by_fmt) == set(files)
    assert by_fmt["svg"]["contours"] == 2
    # the kept annulus at 1 mm pixels (2 mm cells upsampled x2), as the SVG and DXF read back
    d = annulus()
    up = upsample(keep_components(threshold(d), np.zeros(d.shape, bool))[0], 2)
    field_area = np.count_nonzero(up > 0.5) * 1.0
    assert by_fmt["svg"]["area_mm2"] == pytest.approx(field_area, rel=0.01)
    svg, _ = svg_rings(files["svg"])
    dxf, _, _ = dxf_rings(files["dxf"])
    for rings in (svg, dxf):
        assert len(rings) == 2
        assert sum(signed_area(r) for r in rings) == pytest.approx(
            by_fmt["svg"]["area_mm2"], rel=1e-5
        )
    assert by_fmt["stl"]["watertight"] is True
    mesh = trimesh.load(files["stl"])
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(by_fmt["svg"]["area_mm2"] * 3.0, rel=1e-6)


def test_export_3d_and_render(tmp_path, capsys):
    res = write_result(tmp_path / "r3", sphere(16, 6.0), cell_size=[0.5] * 3, length_unit="mm")
    stl, png = tmp_path / "s.stl", tmp_path / "s.png"
    code, out = _run(
        capsys, "export", str(res), "--stl", str(stl), "--3mf", str(tmp_path / "s.3mf"), "--json"
    )
    rep = json.loads(out.out)
    assert code == 0 and rep["files"][0]["watertight"] is True
    assert rep["files"][1]["format"] == "3mf" and rep["files"][1]["unit"] == "millimeter"
    # the surface encloses the voxels' volume (the normal offset restores what the cut edges
    # lose), and both files read back with it
    voxels = sphere(16, 6.0).sum() * 0.125
    assert rep["files"][0]["volume"] == pytest.approx(voxels, rel=1e-4)
    assert trimesh.load(stl).volume == pytest.approx(voxels, rel=1e-4)
    assert trimesh.load(tmp_path / "s.3mf", force="mesh").volume == pytest.approx(voxels, rel=1e-4)
    pytest.importorskip("pyvista")
    code, out = _run(capsys, "render", str(stl), "--png", str(png), "--json")
    assert code == 0 and json.loads(out.out)["triangles"] == len(trimesh.load(stl).faces)
    pic = matplotlib.image.imread(png)[..., :3]
    assert pic.shape[:2] == (600, 800)
    assert 0.01 < (pic.min(axis=-1) < 0.95).mean() < 0.5  # the part drawn on white


def test_render_2d_result(result2d, tmp_path, capsys):
    code, out = _run(capsys, "render", str(result2d), "--png", str(tmp_path / "r.png"), "--json")
    assert code == 0 and json.loads(out.out)["contours"] == 2
    assert (tmp_path / "r.png").read_bytes()[:4] == b"\x89PNG"


def test_export_human_output(result2d, tmp_path, capsys):
    code, out = _run(capsys, "export", str(result2d), "--svg", str(tmp_path / "a.svg"))
    assert code == 0 and "removed 1 component" in out.out and "a.svg" in out.out


@pytest.mark.parametrize(
    "setup, extra, match",
    [
        ("void", [], "all void"),
        ("solid", [], "all solid"),
        ("ok", ["--svg", "/nonexistent/dir/a.svg"], "does not exist"),
        ("ok", ["--svg", "a.dxf"], "ending in .svg"),
        ("none", [], "nothing to write"),
    ],
)
def test_bad_input_one_line_and_exit_2(tmp_path, capsys, monkeypatch, setup, extra, match):
    monkeypatch.chdir(tmp_path)
    res = tmp_path / "r"
    if setup == "void":
        write_result(res, np.zeros((8, 8)))
    elif setup == "solid":
        write_result(res, np.ones((8, 8)))
    else:
        write_result(res, annulus())
    args = ["export", str(res)]
    if setup != "none" and not any(a.startswith("--svg") for a in extra):
        args += ["--svg", str(tmp_path / "a.svg")]
    err = usage_error(capsys, args + extra)
    assert len(err.strip().splitlines()) == 1 and match in err


@pytest.mark.slow
def test_mbb_from_torchfem_run_through_export(tmp_path, capsys):
    """The issue's 'done when': the optimizer's MBB result -> SVG, DXF, STL, PNG that pass the
    checks (round trips, audit, watertight)."""
    import ezdxf
    from fab_readback import signed_area, svg_rings

    from fabrication import read_result
    from fabrication._components import threshold
    from fabrication._contours import upsample

    res = tmp_path / "mbb"
    code, out = _run(
        capsys,
        "run",
        "compliance",
        "--problem",
        "mbb",
        "--nelx",
        "36",
        "--nely",
        "12",
        "--max-iter",
        "25",
        "--no-progress",
        "--out",
        str(res),
        "--json",
    )
    assert code == 0, out.err
    code, out, files = _export_json(capsys, res, tmp_path / "mbb", 180)
    assert code == 0, out.err
    rep = {f["format"]: f for f in json.loads(out.out)["files"]}
    data = read_result(res)
    # reference area: thresholded, anchored, upsampled field (5 mm cells, 2.5 mm pixels)
    up = upsample(threshold(data.density), 2)
    ref = (
        np.count_nonzero(up > 0.5) * 2.5**2 - json.loads(out.out)["components_removed"]["area_mm2"]
    )
    rings, _ = svg_rings(files["svg"])
    assert sum(signed_area(r) for r in rings) == pytest.approx(ref, rel=0.01)
    doc = ezdxf.readfile(files["dxf"])
    assert not doc.audit().has_errors
    assert len(doc.modelspace().query("LWPOLYLINE")) == rep["dxf"]["contours"]
    mesh = trimesh.load(files["stl"])
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(rep["svg"]["area_mm2"] * 3.0, rel=1e-6)
