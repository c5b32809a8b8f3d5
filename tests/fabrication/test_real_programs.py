"""Real programs read the files: Inkscape (SVG size in mm), PrusaSlicer (slices the STL),
OpenSCAD (imports the DXF). Each test skips with the reason when its program is absent;
``.ci/run`` installs all three from Debian so CI runs them."""

import re
import shutil
import subprocess

import numpy as np
import pytest
from fab_fields import annulus

from fabrication import cut_paths, export

pytestmark = pytest.mark.slow


def _need(program):
    path = shutil.which(program)
    if path is None:
        pytest.skip(f"{program} is not installed (apt-get install {program})")
    return path


@pytest.fixture(scope="module")
def cut():
    return cut_paths(annulus(), cell_size_mm=1.5, kerf_mm=0.2)


def _run(cmd, cwd, timeout=240):
    env = {"HOME": str(cwd), "PATH": "/usr/bin:/bin", "QT_QPA_PLATFORM": "offscreen"}
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)


def test_inkscape_reports_the_size_in_mm(cut, tmp_path):
    inkscape = _need("inkscape")
    export(cut, tmp_path / "a.svg")
    out = _run([inkscape, "--query-id=part0", "--query-width", "--query-height", "a.svg"], tmp_path)
    assert out.returncode == 0, out.stderr
    w_px, h_px = (float(v) for v in out.stdout.split())
    minx, miny, maxx, maxy = cut.polygons.bounds
    # Inkscape answers in CSS px (96 per inch); a hairline adds no width to the visual box
    assert w_px * 25.4 / 96 == pytest.approx(maxx - minx, abs=1e-3)
    assert h_px * 25.4 / 96 == pytest.approx(maxy - miny, abs=1e-3)


def test_inkscape_draws_the_cut_paths(cut, tmp_path):
    inkscape = _need("inkscape")
    export(cut, tmp_path / "a.svg")
    width_px = 600
    cmd = [inkscape, "--export-type=png", f"--export-width={width_px}", "--export-filename=a.png"]
    cmd += ["--export-background=white", "--export-background-opacity=1", "a.svg"]
    out = _run(cmd, tmp_path)
    assert out.returncode == 0, out.stderr
    from PIL import Image

    image = np.asarray(Image.open(tmp_path / "a.png").convert("RGB")).astype(int)
    # the strokes are red lines about one pixel wide (a 0.01 mm stroke would leave the page
    # white): the drawn pixels add up to about the cut length in pixels
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    red = (r > 200) & (g < 200) & (g == b)
    px_per_mm = width_px / float(
        re.search(r'width="([0-9.]+)mm"', (tmp_path / "a.svg").read_text())[1]
    )
    assert red.sum() > 0.7 * cut.cut_length_mm * px_per_mm


def _extrusions(gcode):
    """(z, x, y) of every extruding move (``G1 X.. Y.. E..``) of a G-code text."""
    z, out = 0.0, []
    for line in gcode.splitlines():
        if line.startswith(";Z:"):
            z = float(line[3:])
        elif line.startswith("G1 ") and " E" in line and " X" in line and " Y" in line:
            words = dict((w[0], float(w[1:])) for w in line.split()[1:] if w[0] in "XYE")
            out.append((z, words["X"], words["Y"]))
    return np.array(out)


def test_prusaslicer_slices_the_stl(cut, tmp_path):
    slicer = _need("prusa-slicer")
    export(cut, tmp_path / "a.stl", thickness_mm=2.0)
    out = _run([slicer, "--export-gcode", "-o", "a.gcode", "a.stl"], tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    gcode = (tmp_path / "a.gcode").read_text()
    moves = _extrusions(gcode)
    # layers up to the plate's thickness (to within one layer height)
    assert moves[:, 0].max() == pytest.approx(2.0, abs=0.35)
    # above the first layer (which has the skirt), the outer perimeter's centre line spans the
    # part less one extrusion width: the slicer saw the part at its size in mm
    (width,) = re.findall(r"^; external perimeters extrusion width = ([0-9.]+)mm$", gcode, re.M)
    upper = moves[moves[:, 0] > moves[:, 0].min()]
    minx, miny, maxx, maxy = cut.polygons.bounds
    assert np.ptp(upper[:, 1]) == pytest.approx(maxx - minx - float(width), abs=0.01)
    assert np.ptp(upper[:, 2]) == pytest.approx(maxy - miny - float(width), abs=0.01)


def test_openscad_imports_the_dxf(cut, tmp_path):
    openscad = _need("openscad")
    export(cut, tmp_path / "a.dxf")
    (tmp_path / "a.scad").write_text('linear_extrude(height=2) import("a.dxf");\n')
    out = _run([openscad, "-o", "a.stl", "a.scad"], tmp_path)
    assert out.returncode == 0, out.stderr
    import trimesh

    mesh = trimesh.load(tmp_path / "a.stl")
    # OpenSCAD's STL: the DXF's area (holes subtracted) extruded by 2 mm
    assert mesh.volume == pytest.approx(cut.area_mm2 * 2.0, rel=1e-4)
