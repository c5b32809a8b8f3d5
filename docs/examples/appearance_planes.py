"""Two crossing planks of a table, designed jointly in 3D (Martínez et al. 2015 §5.3, Figs. 9
and 13).

Plank A (x–z plane) and plank B (y–z plane) cross in a "+" and share the column of hexes where
they meet. The four bottom ends are clamped and a downward load is spread over the top. Minimize
the sum of both planks' appearance energies under the 3D compliance bound C <= 1.2 C_opt and
V <= 40 %, then write the result directory, the PNG (C_opt planks | result planks | 3D view) and
each plank's laser-cut SVG. Run it as ``python docs/examples/appearance_planes.py [--small]
[--out DIR]``; with ``--small`` (or ``TORCHFEM_EXAMPLE_SMALL=1``) it runs a reduced problem in
well under a minute.
"""

import argparse
import os

from designs import appearance

parser = argparse.ArgumentParser()
parser.add_argument("--small", action="store_true", help="reduced size (tests)")
parser.add_argument("--out", default="out/appearance_planes")
parser.add_argument(
    "--exemplar", default="cells", help="plank A: cells, grid, sponge, web or an image"
)
parser.add_argument("--exemplar-b", default=None, help="plank B (default: the same as plank A)")
args = parser.parse_args()
small = args.small or os.environ.get("TORCHFEM_EXAMPLE_SMALL") == "1"

if small:  # 11 cells per plank, 8 high (168 hexes), N = 5
    size = dict(n=11, height=8, exemplar_size=32, exemplar_feature=7)
    settings = appearance.Settings(
        alpha=1.2, delta=2, levels=1, iterations=[12], copt_iterations=[30]
    )
else:  # 31 cells per plank, 20 high (1220 hexes), N = 7, one level of 40 iterations
    size = dict(n=31, height=20, exemplar_size=64, exemplar_feature=12)
    settings = appearance.Settings(
        alpha=1.2, delta=3, levels=1, iterations=[40], copt_iterations=[100]
    )
problem = appearance.PlanesProblem(
    volfrac=0.4, exemplar=args.exemplar, exemplar_b=args.exemplar_b, **size
)
result = appearance.run(problem, settings, out=args.out)
print(
    f"C/C_opt = {result.compliance_ratio:.4f} (alpha {settings.alpha}), "
    f"A = {result.appearance_energy:.5g} (C_opt shape: {result.appearance_energy_c_opt:.5g}), "
    f"V = {result.volume_fraction:.3f}, {result.iterations} iterations, "
    f"{result.timings['total_s']:.1f} s"
)
print("time split:", ", ".join(f"{k} {v:.1f}" for k, v in result.timings.items()))
print("wrote", ", ".join(sorted(result.files)))
