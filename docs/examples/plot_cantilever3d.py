"""
# A 3D cantilever, printed

A cantilever clamped on its left face and loaded down along the bottom edge of its free end
(top3d's example, 30 % material), optimized in 3D (SIMP, ``designs.compliance``), then turned
into what a 3D printer reads: the density thresholded at 0.5, the components not anchored to
a support or the load dropped, the surface extracted (marching cubes on the twice-upsampled
solid), smoothed and offset so that it encloses the kept voxels' volume, and written as binary
STL. The picture is pyvista's off-screen render of that STL (what
``torchfem render cantilever.stl --png`` draws).

Run ``python docs/examples/plot_cantilever3d.py`` (``TORCHFEM_EXAMPLE_SMALL=1``: 24 × 8 × 6
cells); ``TORCHFEM_EXAMPLE_OUT=DIR`` picks the output folder (default ``out/cantilever3d``).
"""

import os
from pathlib import Path

import matplotlib.pyplot as plt

import fabrication
from designs.compliance import Settings, cantilever, run

SMALL = os.environ.get("TORCHFEM_EXAMPLE_SMALL") == "1"
OUT = Path(os.environ.get("TORCHFEM_EXAMPLE_OUT", "out/cantilever3d"))

# %%
# The design: a result directory, as ``torchfem run cantilever --nelz ...`` writes it.

nelx, nely, nelz = (24, 8, 6) if SMALL else (48, 16, 12)
problem = cantilever(nelx, nely, nelz, max_iter=30 if SMALL else 60)
result = run(problem, Settings(progress=False), out=OUT / "result")
print(f"{result.summary()['iterations']} iterations, c = {result.summary()['compliance']:.4f}")

# %%
# The fabrication side reads only the result directory. 2 mm cells make the part 96 mm long.

data = fabrication.read_result(OUT / "result")
printed = fabrication.print_mesh(
    data.density, data.anchors, cell_size_mm=2.0 * 48 / nelx, upsample_factor=2
)
print(f"removed {printed.components.removed} loose piece(s)")
for name in ("cantilever.stl", "cantilever.png"):
    report = fabrication.export(printed.mesh, OUT / name)
    print(f"{name}: " + ", ".join(f"{k}={v}" for k, v in report.items() if k != "path"))

# %%
# [cantilever.stl](plot_cantilever3d/cantilever.stl) as rendered:

image = plt.imread(OUT / "cantilever.png")
plt.figure(figsize=(image.shape[1] / 100, image.shape[0] / 100)).figimage(image)
