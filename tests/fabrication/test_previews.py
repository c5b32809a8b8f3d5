"""PNG previews: their pictures, and no side effects on the caller's process (matplotlib backend,
pyplot, pyvista's global settings, environment variables, warnings on stderr)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
from fab_fields import annulus, sphere

from fabrication import cut_paths, export, print_mesh

ROOT = Path(__file__).parents[2]
FIELDS = Path(__file__).parent

# Run in a fresh interpreter: the test process has long chosen its backend and pyvista settings.
PROBE = """
import json, os, sys
sys.path[:0] = [{root!r}, {fields!r}]
import matplotlib
before = matplotlib.get_backend()
import pyvista
off_screen = pyvista.OFF_SCREEN
from fab_fields import annulus, sphere
from fabrication import cut_paths, export, print_mesh
export(cut_paths(annulus(), cell_size_mm=1.0), {cut!r})
pyplot = "matplotlib.pyplot" in sys.modules  # (pyvista's plotting imports it, for its colours)
export(print_mesh(sphere(12, 4.0)).mesh, {mesh!r})
print(json.dumps({{
    "before": before,
    "after": matplotlib.get_backend(),
    "pyplot": pyplot,
    "off_screen": [off_screen, pyvista.OFF_SCREEN],
    "vtk_window": os.environ.get("VTK_DEFAULT_OPENGL_WINDOW"),
}}))
"""


def test_previews_leave_the_process_as_it_was(tmp_path):
    pytest.importorskip("pyvista")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "VTK_DEFAULT_OPENGL_WINDOW")}
    env["MPLBACKEND"] = "pdf"  # a user's choice that is not Agg
    code = PROBE.format(
        root=str(ROOT),
        fields=str(FIELDS),
        cut=str(tmp_path / "c.png"),
        mesh=str(tmp_path / "m.png"),
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    state = json.loads(proc.stdout)
    assert state == {
        "before": "pdf",
        "after": "pdf",
        "pyplot": False,
        "off_screen": [False, False],
        "vtk_window": None,
    }
    assert "X server" not in proc.stderr and "WARN" not in proc.stderr, proc.stderr[-2000:]
    assert matplotlib.image.imread(tmp_path / "m.png").shape[:2] == (600, 800)


def test_cut_preview_shows_the_paths_over_the_density(tmp_path):
    """A 40 x 40 mm annulus: a 7 x 8 inch figure at 150 dpi; red outer contour, blue hole, the
    grey density inside the ring and white in the hole."""
    cut = cut_paths(annulus(), cell_size_mm=1.0)
    report = export(cut, tmp_path / "cut.png")
    assert report["contours"] == 2 and report["area_mm2"] == pytest.approx(cut.area_mm2)
    pic = matplotlib.image.imread(tmp_path / "cut.png")[..., :3]
    assert pic.shape[:2] == (8 * 150, 7 * 150)
    red = (pic[..., 0] > 0.7) & (pic[..., 1] < 0.4) & (pic[..., 2] < 0.4)
    blue = (pic[..., 2] > 0.6) & (pic[..., 0] < 0.4)
    black = pic.max(axis=-1) < 0.1  # density 1, "Greys" colour map
    assert red.sum() > 500 and blue.sum() > 200
    # the hole (radius 9 mm) encloses fewer blue-outlined pixels than the ring holds black ones
    assert black.sum() > 10 * blue.sum()
    rows, cols = np.nonzero(red)
    # the red ring is centred in the axes: symmetric about its own centre to within 2 %
    assert np.ptp(cols) == pytest.approx(np.ptp(rows), rel=0.02)


def test_mesh_preview_draws_the_part(tmp_path):
    pytest.importorskip("pyvista")
    report = export(print_mesh(sphere(12, 4.0)).mesh, tmp_path / "mesh.png")
    pic = matplotlib.image.imread(tmp_path / "mesh.png")[..., :3]
    assert pic.shape[:2] == (600, 800)
    assert report["triangles"] > 100
    part = pic.min(axis=-1) < 0.95  # not the white background
    assert 0.01 < part.mean() < 0.5  # a sphere in the middle, not an empty or full picture
    rows, cols = np.nonzero(part[100:500, 200:600])
    assert len(rows) > 0.5 * part.sum()  # most of it near the centre (the axes sit in a corner)
