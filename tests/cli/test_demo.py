"""``torchfem demo`` through the console script: the MBB design it optimizes is top88's, and the
files it writes are valid and hold the part: the SVG and DXF enclose the cut area, the STL is the
closed 3 mm plate of that area, the PNG pictures decode at their sizes."""

import json
import subprocess
import sys
from pathlib import Path

import ezdxf
import matplotlib.image
import numpy as np
import pytest
import svgelements
import trimesh
from helpers import usage_error

from fabrication import read_result

pytestmark = pytest.mark.slow  # one 60 x 20 optimization, about 10 s on an idle core

TORCHFEM = Path(sys.executable).with_name("torchfem")
TOP88_COMPLIANCE = 203.1925  # top88.m, MBB 60 x 20, volfrac 0.5, penal 3, rmin 1.5, ft = 1
CELL_MM, KERF_MM, THICKNESS_MM = 2.0, 0.1, 3.0  # the demo's export settings (kerf: default)
DOMAIN_MM = (120.0, 40.0)


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    proc = subprocess.run(
        [str(TORCHFEM), "demo", "--out", str(out), "--json"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert len(proc.stdout.splitlines()) == 1, proc.stdout[-2000:]
    return out, json.loads(proc.stdout)


def test_summary_is_top88s_design(demo):
    out, summary = demo
    assert json.loads((out / "summary.json").read_text()) == summary
    assert summary["compliance"] == pytest.approx(TOP88_COMPLIANCE, rel=1e-3)
    assert summary["volume_fraction"] == pytest.approx(0.5, abs=1e-3)
    result = read_result(out / "mbb")
    assert result.design == "compliance" and result.grid_shape == (60, 20)
    assert result.density.mean() == pytest.approx(summary["volume_fraction"], rel=1e-12)
    names = sorted(Path(f).name for f in summary["files"])
    expected = ["convergence.png", "design.png", "result.json", "result.npz"]
    assert names == sorted(expected + [f"mbb.{ext}" for ext in ("svg", "dxf", "stl", "png")])
    assert all(Path(f).is_file() for f in summary["files"])


def _signed_area(ring) -> float:
    """Shoelace area of an (n, 2) ring: positive counter-clockwise (outlines), negative for
    holes, so the sum over all rings is the part's area."""
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _reported(summary, fmt):
    (report,) = [f for f in summary["exports"] if f["format"] == fmt]
    return report


def _field_area(out):
    """Area of the thresholded, anchored field at 1 mm pixels (2 mm cells upsampled x2): what
    the cut encloses before the kerf (the iso-line chamfers corners by well under 1 %)."""
    from fabrication._components import keep_components, threshold
    from fabrication._contours import upsample

    result = read_result(out / "mbb")
    solid, _ = keep_components(threshold(result.density), result.anchors)
    return np.count_nonzero(upsample(solid, 2) > 0.5) * (CELL_MM / 2) ** 2


def test_svg_encloses_the_part(demo):
    out, summary = demo
    svg = svgelements.SVG.parse(str(out / "mbb.svg"), ppi=25.4)  # user units are mm
    report = _reported(summary, "svg")
    # the page: the domain plus what the kerf pushes outside it, plus 1 mm on each side
    assert svg.width == pytest.approx(DOMAIN_MM[0] + KERF_MM + 2.0, abs=1e-3)
    assert svg.height == pytest.approx(DOMAIN_MM[1] + KERF_MM + 2.0, abs=1e-3)
    rings = []
    for element in svg.elements():
        if isinstance(element, svgelements.Path):
            for sub in element.as_subpaths():
                sub = svgelements.Path(sub)
                assert isinstance(sub[-1], svgelements.Close)  # every cut path is closed
                rings.append(np.array([(s.end.x, svg.height - s.end.y) for s in sub]))
    assert len(rings) == report["contours"] >= 2  # the beam has holes
    x, y = np.concatenate(rings).T
    area = sum(_signed_area(r) for r in rings)
    assert area == pytest.approx(report["area_mm2"], rel=1e-5)
    grown = _field_area(out) + report["cut_length_mm"] * KERF_MM / 2
    assert area == pytest.approx(grown, rel=0.01)
    assert 0.45 * DOMAIN_MM[0] * DOMAIN_MM[1] < area < 0.55 * DOMAIN_MM[0] * DOMAIN_MM[1]
    assert x.max() - x.min() == pytest.approx(DOMAIN_MM[0] + KERF_MM, abs=1e-3)


def test_dxf_holds_the_same_paths(demo):
    out, summary = demo
    doc = ezdxf.readfile(out / "mbb.dxf")
    audit = doc.audit()
    assert not audit.has_errors and not audit.has_fixes
    assert doc.header["$INSUNITS"] == 4  # millimetres
    polylines = doc.modelspace().query("LWPOLYLINE")
    assert all(p.closed and p.dxf.layer == "CUT" for p in polylines)
    assert len(polylines) == _reported(summary, "dxf")["contours"]
    area = sum(_signed_area(np.array(p.get_points("xy"))) for p in polylines)
    assert area == pytest.approx(_reported(summary, "svg")["area_mm2"], rel=1e-9)


def test_stl_is_the_closed_plate(demo):
    out, summary = demo
    mesh = trimesh.load(out / "mbb.stl")
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.body_count == 1
    area = _reported(summary, "svg")["area_mm2"]
    assert mesh.volume == pytest.approx(area * THICKNESS_MM, rel=1e-6)
    # the file holds float32 coordinates; the report measured the float64 mesh
    assert _reported(summary, "stl")["volume"] == pytest.approx(mesh.volume, rel=1e-6)
    np.testing.assert_allclose(mesh.bounds[:, 2], [0.0, THICKNESS_MM], atol=1e-9)
    np.testing.assert_allclose(
        np.ptp(mesh.bounds[:, :2], axis=0), np.add(DOMAIN_MM, KERF_MM), rtol=1e-6
    )


def test_pictures_decode_at_their_sizes(demo):
    out, _ = demo
    preview = matplotlib.image.imread(out / "mbb.png")
    # a 7 inch wide figure at 150 dpi, 7 * 40 / 120 + 1 inches tall
    assert preview.shape[:2] == (500, 1050)
    assert np.ptp(preview[..., :3]) > 0.5  # drawn on, not blank
    convergence = matplotlib.image.imread(out / "mbb" / "convergence.png")
    assert convergence.ndim == 3 and min(convergence.shape[:2]) > 100
    assert np.ptp(convergence[..., :3]) > 0.5


def test_out_that_is_a_file_is_one_line_exit_2(tmp_path, capsys):
    (tmp_path / "taken").write_text("a file")
    err = usage_error(capsys, ["demo", "--out", str(tmp_path / "taken")])
    assert err == f"torchfem: error: --out '{tmp_path / 'taken'}' is a file, not a folder\n"
