"""The fabrication example runs end to end at reduced size: MBB optimization -> result directory
-> SVG, DXF, STL, STEP, PNG that read back with the expected sizes."""

import matplotlib.image
import numpy as np
import pytest
import trimesh
from fab_readback import dxf_rings, signed_area, svg_rings
from helpers import run_example

from fabrication import cut_paths, read_result


@pytest.mark.slow
def test_fabricate_plate_example(tmp_path):
    pytest.importorskip("cadquery")
    run_example("plot_fabricate_plate.py", tmp_path)
    result = read_result(tmp_path / "result")
    assert result.design == "compliance" and result.dim == 2
    assert result.anchors.any()
    cut = cut_paths(
        result.density, result.anchors, width_mm=240.0, kerf_mm=0.15, min_feature_mm=1.0
    )
    assert cut.size_mm == (240.0, 80.0)
    assert cut.n_contours >= 2  # an optimized MBB beam has holes
    # every file holds the part the same cut paths describe
    rings, _ = svg_rings(tmp_path / "mbb.svg")
    assert len(rings) == cut.n_contours
    assert sum(signed_area(r) for r in rings) == pytest.approx(cut.area_mm2, rel=1e-5)
    rings, doc, audit = dxf_rings(tmp_path / "mbb.dxf")
    assert not audit.has_errors and len(rings) == cut.n_contours
    assert sum(signed_area(r) for r in rings) == pytest.approx(cut.area_mm2, rel=1e-9)
    mesh = trimesh.load(tmp_path / "mbb.stl")
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(cut.area_mm2 * 3.0, rel=1e-6)
    import cadquery as cq

    step = cq.importers.importStep(str(tmp_path / "mbb.step")).val()
    assert step.Volume() == pytest.approx(cut.area_mm2 * 3.0, rel=1e-6)
    # the preview: 7 inches wide, 7 * 80 / 240 + 1 inches tall, at 150 dpi
    assert matplotlib.image.imread(tmp_path / "mbb.png").shape[:2] == (500, 1050)


def test_fabricate_microstructure_example(tmp_path):
    proc = run_example("fabricate_microstructure.py", tmp_path)
    # the example's small lattice: 4 x 3 x 3 cells of 8 mm, 12 voxels a side, 62208 voxels of
    # which 19 872 are solid (volume fraction 0.32, graded from 0.45 to 0.15 along x)
    voxel_mm3 = 19_872 * (8.0 / 12) ** 3
    assert f"62208 voxels, volume fraction {19_872 / 62_208:.3f}" in proc.stdout
    mesh = trimesh.load(tmp_path / "lattice.stl")
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.body_count == 1
    np.testing.assert_allclose(mesh.bounds, [[0, 0, 0], [32, 24, 24]], atol=1e-6)
    # marching cubes cuts the bars' convex edges: 1.5 % of the voxels' volume
    assert mesh.volume / voxel_mm3 == pytest.approx(0.985, abs=0.003)
    picture = matplotlib.image.imread(tmp_path / "lattice.png")[..., :3]
    assert picture.shape[:2] == (600, 800) and np.ptp(picture) > 0.5
