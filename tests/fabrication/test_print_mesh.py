"""The 3D printing flow: marching cubes, components, smoothing, decimation, union."""

import numpy as np
import pytest
import trimesh
from fab_fields import sphere

from fabrication import decimate, mesh_report, print_mesh, union
from fabrication._surface import marching_surface, taubin_smooth
from torchfem.errors import TorchFEMError


def test_sphere_is_closed_with_voxel_volume():
    d = sphere(28, 11.0)
    pm = print_mesh(d, cell_size_mm=0.5, smooth_iterations=0)
    m = pm.measurements()
    assert m["watertight"] and m["winding_consistent"] and m["volume"] > 0
    assert pm.voxel_volume_mm3 == pytest.approx(d.sum() * 0.125)
    assert m["volume"] == pytest.approx(pm.voxel_volume_mm3, rel=0.02)
    # and the voxel volume is the sphere's to within the staircase error
    assert pm.voxel_volume_mm3 == pytest.approx(4 / 3 * np.pi * 5.5**3, rel=0.03)


def test_spacing_and_origin():
    d = np.zeros((6, 5, 4))
    d[1:4, 1:3, 1:2] = 1
    mesh = marching_surface(d, 0.5, (2.0, 3.0, 0.5), origin=(10.0, 0.0, -1.0))
    lo, hi = mesh.bounds
    # the iso-surface of a binary field lies on the voxel faces (chamfered at edges)
    np.testing.assert_allclose(lo, [10 + 2.0, 3.0, -1 + 0.5], atol=1e-9)
    np.testing.assert_allclose(hi, [10 + 8.0, 9.0, -1 + 1.0], atol=1e-9)


def test_field_touching_the_boundary_is_capped():
    d = np.zeros((8, 8, 8))
    d[:, :4, :] = 1  # fills three faces of the box
    pm = print_mesh(d, smooth_iterations=0)
    assert pm.mesh.is_watertight
    assert pm.mesh.volume == pytest.approx(8 * 4 * 8, rel=0.05)


def test_taubin_keeps_volume_within_one_percent():
    mesh = marching_surface(sphere(24, 9.0), 0.5, (1, 1, 1))
    smooth, change = taubin_smooth(mesh, iterations=20)
    assert change < 0.01
    assert abs(smooth.volume - mesh.volume) / mesh.volume == pytest.approx(change)
    # smoothing removes the staircase: the surface area drops
    assert smooth.area < mesh.area


def test_components_largest_and_anchored():
    d = np.zeros((20, 10, 10))
    d[1:6, 1:6, 1:6] = 1  # 125 cells
    d[10:18, 1:9, 1:9] = 1  # 512 cells
    pm = print_mesh(d, keep="largest", smooth_iterations=0)
    assert pm.components.removed == 1 and pm.components.removed_cells == 125
    anchors = np.zeros_like(d, bool)
    anchors[2, 2, 2] = True
    pm = print_mesh(d, anchors, cell_size_mm=2.0, smooth_iterations=0)
    assert pm.components.removed_cells == 512
    assert pm.components.removed_measure == pytest.approx(512 * 8.0)
    assert pm.voxel_volume_mm3 == pytest.approx(125 * 8.0)


def test_union_of_overlapping_boxes_with_manifold():
    a = trimesh.creation.box((2, 2, 2))
    b = trimesh.creation.box((2, 2, 2))
    b.apply_translation((1, 0, 0))
    u = union([a, b])
    rep = mesh_report(u)
    assert rep["watertight"] and rep["bodies"] == 1
    assert rep["volume"] == pytest.approx(12.0, rel=1e-6)


def _surface_distances(a, b):
    """Distance of every vertex of ``a`` to the surface of ``b`` (VTK's exact point-triangle
    distance)."""
    pv = pytest.importorskip("pyvista")

    def poly(m):
        return pv.PolyData(np.asarray(m.vertices), np.c_[np.full(len(m.faces), 3), m.faces])

    return np.abs(poly(a).compute_implicit_distance(poly(b))["implicit_distance"])


def test_decimation_stays_within_its_tolerance():
    """A smoothed sphere (no coplanar facets to merge for free) decimated within 0.1 mm: every
    vertex of either surface lies within 0.1 mm of the other, and less than half the triangles
    remain (1422 of 3068)."""
    mesh, _ = taubin_smooth(marching_surface(sphere(24, 9.0), 0.5, (1, 1, 1)), 20)
    dec = decimate(mesh, 0.1)
    assert dec.is_watertight and dec.is_winding_consistent
    assert len(dec.faces) < 0.5 * len(mesh.faces)
    assert _surface_distances(dec, mesh).max() <= 0.1
    assert _surface_distances(mesh, dec).max() <= 0.1
    assert dec.volume == pytest.approx(mesh.volume, rel=1e-3)
    # a marching-cubes surface of a binary field is made of planes: merging them moves nothing
    raw = marching_surface(sphere(24, 9.0), 0.5, (1, 1, 1))
    flat = decimate(raw, 0.1)
    assert len(flat.faces) < 0.35 * len(raw.faces)
    assert _surface_distances(flat, raw).max() < 1e-9
    assert flat.volume == pytest.approx(raw.volume, rel=1e-12)


def test_bad_fields():
    with pytest.raises(TorchFEMError, match="all void"):
        print_mesh(np.zeros((4, 4, 4)))
    with pytest.raises(TorchFEMError, match="3D field"):
        print_mesh(np.ones((4, 4)))
    with pytest.raises(TorchFEMError, match="positive"):
        print_mesh(sphere(10, 3.0), cell_size_mm=0.0)


def test_topology_optimized_cantilever_stl(tmp_path):
    """A 3D cantilever from the compliance design (32 x 12 x 8 cells, 40 OC iterations, stored
    in data/): the STL is closed and holds the kept voxels' volume to within 2 %."""
    from pathlib import Path

    from fabrication import export

    z = np.load(Path(__file__).parent / "data" / "cantilever3d.npz")
    pm = print_mesh(z["density"], z["anchors"], cell_size_mm=1.5)
    export(pm.mesh, tmp_path / "c.stl")
    mesh = trimesh.load(tmp_path / "c.stl")
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.body_count == 1
    assert mesh.volume == pytest.approx(pm.voxel_volume_mm3, rel=0.02)
    assert pm.mesh.volume == pytest.approx(pm.voxel_volume_mm3, rel=1e-4)
    # the volume-matching offset is a small fraction of a cell (docs: 0.034 cells): the surface
    # stays the voxels'
    assert pm.volume_offset_mm / 1.5 == pytest.approx(0.034, abs=0.002)
    raw = print_mesh(z["density"], z["anchors"], cell_size_mm=1.5, preserve_volume=False)
    # what the offset is for: marching cubes cuts the thin bars' edges, 5.6 % of the material
    assert raw.mesh.volume / pm.voxel_volume_mm3 == pytest.approx(0.944, abs=0.005)
