"""Tile libraries, mapping cells to tiles with boundary matching (Zhu et al. 2017, §7), assembly."""

import numpy as np
import pytest

from fabrication import TileLibrary, assemble_voxels, builtin_library, map_cells, voxel_surface
from fabrication._microstructures import (
    _face_tables,
    box_frame_tile,
    cross_tile,
    interface_mismatch,
)
from torchfem.errors import TorchFEMError


def _smooth_field(shape, lo=0.15, hi=0.6):
    axes = np.meshgrid(*[np.linspace(0, 1, n) for n in shape], indexing="ij")
    return lo + (hi - lo) * np.mean(axes, axis=0)


def test_builtin_families_have_expected_volume_fractions():
    r, w = 16, 4
    # cross in 3D: three orthogonal w x w bars through the centre
    assert cross_tile(r, w, 3).sum() == 3 * w * w * r - 2 * w**3
    # the box frame is the cross translated by half a tile (Zhu et al. 2017: same properties)
    np.testing.assert_array_equal(
        np.roll(cross_tile(r, w, 3), r // 2, axis=(0, 1, 2)), box_frame_tile(r, w, 3)
    )
    lib = builtin_library(3, r)
    assert len(lib) == 2 * 3 * (r - 3)
    np.testing.assert_allclose(lib.properties[:, 0], lib.tiles.reshape(len(lib), -1).mean(1))
    lib2 = builtin_library(2, 8, families=("cross",), widths=[2], half_translations=False)
    assert lib2.tiles.shape == (1, 8, 8) and lib2.properties[0, 0] == pytest.approx(28 / 64)


def test_face_tables_count_mismatched_voxels():
    lib = builtin_library(
        2, 8, families=("cross", "box_frame"), widths=[2], half_translations=False
    )
    m = _face_tables(lib.tiles)
    # cross against cross: the bar ends (2 voxels) meet exactly; the frame's face slab is all
    # solid (its bar runs along the face), so against a cross 8 - 2 voxels differ
    assert m[0][0, 0] == 0 and m[1][0, 0] == 0
    assert lib.tiles[0][-1].sum() == 2 and lib.tiles[1][0].sum() == 8
    assert m[0][0, 1] == 6 and m[0][1, 0] == 6 and m[0][1, 1] == 0


# mismatched voxels the greedy pass reaches (seeded random start, then the nearest-tile start):
# upper bounds at what it reaches today, so a worse pass fails
REACHED = {2: (1044, 274, 36, 30), 3: (11976, 4316, 6852, 6028)}


@pytest.mark.parametrize("dim, shape", [(2, (12, 10)), (3, (5, 4, 4))])
def test_mismatch_drops_on_a_smooth_field(dim, shape):
    lib = builtin_library(dim, 12)
    field = _smooth_field(shape)
    cm = map_cells(field, lib, tolerance=0.03, seed=1)
    start, reached, nearest_start, nearest_reached = REACHED[dim]
    assert cm.mismatch_initial == start  # the seeded random start
    assert cm.mismatch_final <= reached
    assert cm.mismatch_final == interface_mismatch(cm.tile_index, _face_tables(lib.tiles))
    # every chosen tile stays a candidate: within tolerance of the nearest property
    nearest = np.abs(field[..., None] - lib.properties[:, 0]).min(-1)
    chosen = lib.properties[cm.tile_index, 0]
    assert np.all(np.abs(chosen - field) <= nearest + 0.03 + 1e-6)
    greedy_from_nearest = map_cells(field, lib, tolerance=0.03, init="nearest")
    assert greedy_from_nearest.mismatch_initial == nearest_start
    assert greedy_from_nearest.mismatch_final <= nearest_reached


def test_assembled_voxel_count_and_layout():
    lib = builtin_library(3, 8, widths=[2, 4])
    idx = np.arange(2 * 3 * 2).reshape(2, 3, 2) % len(lib)
    vox = assemble_voxels(idx, lib)
    assert vox.dtype == bool and vox.shape == (16, 24, 16)
    assert vox.size == idx.size * 8**3
    np.testing.assert_array_equal(vox[8:16, 16:24, 0:8], lib.tiles[idx[1, 2, 0]])
    assert vox.sum() == lib.tiles[idx.ravel()].sum()


@pytest.mark.slow
def test_million_voxel_surface_in_chunks():
    lib = builtin_library(3, 32, families=("cross", "box_frame"), widths=[6, 8, 10])
    cm = map_cells(_smooth_field((4, 4, 3), 0.1, 0.3), lib, tolerance=0.02)
    vox = assemble_voxels(cm.tile_index, lib)
    assert vox.size == 48 * 32**3 >= 1_000_000
    mesh = voxel_surface(vox, 0.05, chunk=40)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(vox.sum() * 0.05**3, rel=0.02)


def test_chunked_surface_equals_one_piece():
    lib = builtin_library(3, 8, widths=[2, 4])
    vox = assemble_voxels(np.arange(8).reshape(2, 2, 2) % len(lib), lib)
    one = voxel_surface(vox, 1.0, chunk=1000)
    many = voxel_surface(vox, 1.0, chunk=3)
    assert many.is_watertight
    assert len(many.faces) == len(one.faces)
    assert many.volume == pytest.approx(one.volume, rel=1e-12)


def test_library_and_field_validation():
    with pytest.raises(TorchFEMError, match="equal sides"):
        TileLibrary(np.zeros((2, 4, 5), bool), [0.1, 0.2], ("a", "b"))
    with pytest.raises(TorchFEMError, match="ids"):
        TileLibrary(np.zeros((2, 4, 4), bool), [0.1, 0.2], ("a",))
    lib = builtin_library(2, 8)
    with pytest.raises(TorchFEMError, match="field must be"):
        map_cells(np.zeros((3, 3, 3)), lib)
    with pytest.raises(TorchFEMError, match="unknown tile family"):
        builtin_library(3, 8, families=("gyroid",))
