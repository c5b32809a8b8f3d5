"""The fabrication example runs end to end at reduced size: MBB optimization -> result directory
-> SVG, DXF, STL, STEP, PNG that read back with the expected sizes."""

import os
import subprocess
import sys
from pathlib import Path

import ezdxf
import pytest
import trimesh

from fabrication import cut_paths, read_result

EXAMPLE = Path(__file__).parents[2] / "docs" / "examples" / "fabricate_plate.py"


@pytest.mark.slow
def test_fabricate_plate_example(tmp_path):
    pytest.importorskip("cadquery")
    env = {**os.environ, "TORCHFEM_EXAMPLE_SMALL": "1"}
    proc = subprocess.run(
        [sys.executable, str(EXAMPLE), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    for name in ("mbb.svg", "mbb.dxf", "mbb.stl", "mbb.step", "mbb.png"):
        assert (tmp_path / name).stat().st_size > 0
    result = read_result(tmp_path / "result")
    assert result.design == "compliance" and result.dim == 2
    assert result.anchors.any()
    cut = cut_paths(
        result.density, result.anchors, width_mm=240.0, kerf_mm=0.15, min_feature_mm=1.0
    )
    assert cut.size_mm == (240.0, 80.0)
    assert cut.n_contours >= 2  # an optimized MBB beam has holes
    doc = ezdxf.readfile(tmp_path / "mbb.dxf")
    assert not doc.audit().has_errors
    assert len(doc.modelspace().query("LWPOLYLINE")) == cut.n_contours
    mesh = trimesh.load(tmp_path / "mbb.stl")
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(cut.area_mm2 * 3.0, rel=1e-6)


MICRO = EXAMPLE.parent / "fabricate_microstructure.py"


def test_fabricate_microstructure_example(tmp_path):
    env = {**os.environ, "TORCHFEM_EXAMPLE_SMALL": "1"}
    proc = subprocess.run(
        [sys.executable, str(MICRO), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    mesh = trimesh.load(tmp_path / "lattice.stl")
    assert mesh.is_watertight and mesh.volume > 0
    assert (tmp_path / "lattice.png").stat().st_size > 1000
