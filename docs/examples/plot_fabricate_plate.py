"""
# From a design to a laser cutter, a printer and CAD

From an optimized MBB beam to files for a laser cutter, a 3D printer and CAD.

Optimizes the classic MBB beam (SIMP, designs.compliance), writes its result directory, then turns
the density into cut paths and writes SVG and DXF (laser cutter), STL (printer), STEP (CAD) and a
PNG preview. The same as ``torchfem export RESULT --svg ... --dxf ... --stl ... --png ...``.

    python docs/examples/plot_fabricate_plate.py

``TORCHFEM_EXAMPLE_SMALL=1`` runs a coarse, short optimization for tests;
``TORCHFEM_EXAMPLE_OUT=DIR`` picks the output folder (default ``out/fabricate_plate``).
"""

import os
from pathlib import Path

import matplotlib.pyplot as plt

import fabrication
from designs.compliance import Settings, run
from designs.compliance.problems import mbb

SMALL = os.environ.get("TORCHFEM_EXAMPLE_SMALL") == "1"
OUT = Path(os.environ.get("TORCHFEM_EXAMPLE_OUT", "out/fabricate_plate"))
OUT.mkdir(parents=True, exist_ok=True)

# %%
# 1. optimize (the design side) and write the result directory
nelx, nely, iters = (48, 16, 30) if SMALL else (120, 40, 100)
run(mbb(nelx, nely, max_iter=iters), Settings(progress=False, plot=False), out=OUT / "result")

# %%
# 2. read it back (the fabrication side knows only the directory format)
result = fabrication.read_result(OUT / "result")

# 3. cut paths: threshold 0.5, keep what is anchored to supports and loads, upsample x2,
#    contours in mm (the beam 240 mm wide), 0.15 mm kerf, no bars thinner than 1 mm
cut = fabrication.cut_paths(
    result.density, result.anchors, width_mm=240.0, kerf_mm=0.15, min_feature_mm=1.0
)
print(f"removed {cut.components.removed} loose piece(s), {cut.components.removed_measure:.1f} mm²")

# %%
# 4. one call per file; the suffix picks the writer
for name in ("mbb.svg", "mbb.dxf", "mbb.stl", "mbb.step", "mbb.png"):
    report = fabrication.export(cut, OUT / name, thickness_mm=3.0)
    details = ", ".join(
        f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}"
        for k, v in report.items()
        if k not in ("path", "format")
    )
    print(f"{name}: {details}")

# %%
# The files: [mbb.svg](plot_fabricate_plate/mbb.svg) and [mbb.dxf](plot_fabricate_plate/mbb.dxf)
# for the laser cutter, [mbb.stl](plot_fabricate_plate/mbb.stl) for the printer,
# [mbb.step](plot_fabricate_plate/mbb.step) for CAD, and the preview mbb.png: the cut paths
# over the density.

image = plt.imread(OUT / "mbb.png")
plt.figure(figsize=(image.shape[1] / 100, image.shape[0] / 100)).figimage(image)
