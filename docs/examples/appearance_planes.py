"""Two crossing planks of a table, designed jointly in 3D (Martínez et al. 2015 §5.3, Figs. 9
and 13).

Plank A (x–z plane) and plank B (y–z plane) cross in a "+" and share the column of hexes where
they meet. The four bottom ends are clamped and a downward load is spread over the top. Minimize
the sum of both planks' appearance energies under the 3D compliance bound C <= 1.2 C_opt and
V <= 40 %, then write the result directory, the PNG (C_opt planks | result planks | 3D view) and
each plank's laser-cut SVG. Run it as ``python docs/examples/appearance_planes.py``; with
``TORCHFEM_EXAMPLE_SMALL=1`` it runs a reduced problem in well under a minute, and
``TORCHFEM_EXAMPLE_OUT=DIR`` picks the output folder (default ``out/appearance_planes``).
"""

import os
from pathlib import Path

from designs import appearance

SMALL = os.environ.get("TORCHFEM_EXAMPLE_SMALL") == "1"
OUT = Path(os.environ.get("TORCHFEM_EXAMPLE_OUT", "out/appearance_planes"))
EXEMPLAR = "cells"  # plank A: cells, grid, sponge, web, or the path of an image
EXEMPLAR_B = None  # plank B (None: the same as plank A)

if SMALL:  # 11 cells per plank, 8 high (168 hexes), N = 5
    size = dict(n=11, height=8, exemplar_size=32, exemplar_feature=7)
    settings = appearance.Settings(
        alpha=1.2, delta=2, levels=1, iterations=[12], copt_iterations=[30]
    )
else:  # 31 cells per plank, 20 high (1220 hexes), N = 7, one level of 40 iterations
    size = dict(n=31, height=20, exemplar_size=64, exemplar_feature=12)
    settings = appearance.Settings(
        alpha=1.2, delta=3, levels=1, iterations=[40], copt_iterations=[100]
    )
problem = appearance.PlanesProblem(volfrac=0.4, exemplar=EXEMPLAR, exemplar_b=EXEMPLAR_B, **size)
result = appearance.run(problem, settings, out=OUT)
print(
    f"C/C_opt = {result.compliance_ratio:.4f} (alpha {settings.alpha}), "
    f"A = {result.appearance_energy:.5g} (C_opt shape: {result.appearance_energy_c_opt:.5g}), "
    f"V = {result.volume_fraction:.3f}, {result.iterations} iterations, "
    f"{result.timings['total_s']:.1f} s"
)
print("time split:", ", ".join(f"{k} {v:.1f}" for k, v in result.timings.items()))
print("wrote", ", ".join(sorted(result.files)))
