"""Map a graded density field to voxel microstructure tiles and write a printable STL.

Each design cell gets the tile of the built-in library (crosses, box frames, hollow cubes and
their half-shifted copies) nearest its target volume fraction; a greedy pass then swaps
candidates to reduce the mismatched voxels across cell faces (Zhu et al. 2017, §7). The
assembled voxel model is surfaced slab by slab, so it scales to millions of voxels.

    python docs/examples/fabricate_microstructure.py

``TORCHFEM_EXAMPLE_SMALL=1``: fewer cells, coarser tiles (for tests);
``TORCHFEM_EXAMPLE_OUT=DIR``: the output folder (default ``out/fabricate_microstructure``).
"""

import os
from pathlib import Path

import numpy as np

import fabrication

SMALL = os.environ.get("TORCHFEM_EXAMPLE_SMALL") == "1"
OUT = Path(os.environ.get("TORCHFEM_EXAMPLE_OUT", "out/fabricate_microstructure"))
OUT.mkdir(parents=True, exist_ok=True)

cells, r = ((4, 3, 3), 12) if SMALL else ((8, 4, 4), 32)  # 8*4*4 cells of 32^3 = 4.2M voxels
cell_mm = 8.0

# a target volume fraction graded along x (dense at the clamped end, light at the tip)
x = (np.arange(cells[0]) + 0.5) / cells[0]
target = np.broadcast_to((0.45 - 0.3 * x)[:, None, None], cells)

# crosses and box frames (the cross shifted by half a tile) connect to their own kind only, so
# start from the nearest tile and let the greedy pass fix the boundary mismatch from there
library = fabrication.builtin_library(dim=3, resolution=r, families=("cross", "box_frame"))
mapping = fabrication.map_cells(target, library, tolerance=0.03, init="nearest")
print(
    f"{len(library)} tiles; boundary mismatch {mapping.mismatch_initial} -> "
    f"{mapping.mismatch_final} voxels in {mapping.sweeps} sweeps; "
    f"max property error {mapping.property_error:.3f}"
)

voxels = fabrication.assemble_voxels(mapping.tile_index, library)  # bool, cells * r^3
voxels, removed = fabrication.keep_components(voxels, rule="largest")  # no loose bar ends
mesh = fabrication.voxel_surface(voxels, voxel_size_mm=cell_mm / r)
mesh = fabrication.decimate(mesh, 0.02)  # within 0.02 mm of the voxel surface
print(
    f"{voxels.size} voxels, volume fraction {voxels.mean():.3f}, "
    f"{removed.removed} loose piece(s) removed"
)
for name in ("lattice.stl", "lattice.png"):
    report = fabrication.export(mesh, OUT / name)
    print(f"{name}: " + ", ".join(f"{k}={v}" for k, v in report.items() if k != "path"))
