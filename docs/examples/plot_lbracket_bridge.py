"""
# An L-bracket and a bridge (SIMP)

The built-in compliance problems of ``designs.compliance``, each optimized by ``run`` into a
result directory (result.json/npz, design.png, convergence.png): the L-bracket with its void
corner passive, and a bridge of which one half is optimized (paper 001 §5.2, ``symmetry``).

Run ``python docs/examples/plot_lbracket_bridge.py``; the result directories go under
``TORCHFEM_EXAMPLE_OUT`` (default ``out/gallery``). ``TORCHFEM_EXAMPLE_SMALL=1`` runs small
grids for a quick check.
"""

import os
from pathlib import Path

import matplotlib.pyplot as plt

from designs.compliance import Settings, bridge, lbracket, run

SMALL = os.environ.get("TORCHFEM_EXAMPLE_SMALL") == "1"
OUT = Path(os.environ.get("TORCHFEM_EXAMPLE_OUT", "out/gallery"))
problems = {
    "lbracket": lbracket(20, 20, max_iter=10) if SMALL else lbracket(80, 80),
    # one half of the symmetric bridge is optimized (paper 001 §5.2)
    "bridge": bridge(40, 12, max_iter=10, symmetry=["x"])
    if SMALL
    else bridge(120, 40, symmetry=["x"], filter="density"),
}
for name, problem in problems.items():
    result = run(problem, Settings(progress=False), out=OUT / name)
    summary = result.summary()
    print(f"{name}: {summary['iterations']} iterations, c = {summary['compliance']:.4f}")

# %%
# Each run drew its design (the density, black = solid) and its convergence into its result
# directory; here they are as written.

for name in problems:
    for picture in ("design.png", "convergence.png"):
        image = plt.imread(OUT / name / picture)
        plt.figure(figsize=(image.shape[1] / 100, image.shape[0] / 100)).figimage(image)
