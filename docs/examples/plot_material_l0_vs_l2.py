"""
# Material from a measurement: the bar, and L0 versus L2

Material design from one force–displacement pair (Li & Zheng 2022): first the paper's bar,
then L0 (few regions) versus L2 (smooth) on a figure.

A sculpture-like figure carries three materials (3e7, 1e7, 5e7 Pa from top to bottom). A push on
the forehead deforms it; from the force and the displacements of the forehead and of two more
front vertex sets (chest and knee height, zero force: the paper's Fig. 4 setting) we recover a
material distribution with L0-regularized ADMM (Li & Zheng 2022) and with L2 smoothing, then show
the μ/r_p trade-off: larger ratios give fewer regions. With the forehead alone the data hardly
constrain E below the head, and both methods return a nearly uniform figure.

Run ``python docs/examples/plot_material_l0_vs_l2.py`` (``TORCHFEM_EXAMPLE_SMALL=1`` for a quick,
coarse run); the pictures go to ``TORCHFEM_EXAMPLE_OUT`` (default ``out/material``).
"""

import os
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import torch

from designs.material import Settings, bar_problem, figure_problem, middle_slice, run

warnings.simplefilter("ignore", UserWarning)
torch.set_default_dtype(torch.float64)
SMALL = os.environ.get("TORCHFEM_EXAMPLE_SMALL") == "1"
HEIGHT = 20 if SMALL else 32  # cells; 80 gives the ~12k-hex case of benchmarks/bench_material.py
ADMM = Settings(
    max_iterations=4 if SMALL else 300,
    inner_iterations=10 if SMALL else 30,
    refit_iterations=10 if SMALL else 30,
)
EXTRA = 2  # observed vertex sets besides the loaded forehead
L2 = Settings(l2_iterations=40 if SMALL else 1000)
OUT = Path(os.environ.get("TORCHFEM_EXAMPLE_OUT", "out/material"))
OUT.mkdir(parents=True, exist_ok=True)

# %%
# The paper's bar (§4, Fig. 2b): 5 cm × 5 cm × 50 cm, 4 × 4 × 32 hexahedra, clamped at one end
# and pushed down at the other, its displacements observed at the free end and at mid-length.
# L0 by ADMM recovers a few regions; E is drawn per cross-section (the mean of its 16 cells).

bar = run(bar_problem(extra_sets=1), ADMM)
print(
    f"bar: ε_u = {bar.eps_u_max:.3%}, ε_E = {bar.eps_E:.1%}, {bar.n_regions} regions, "
    f"{bar.time_s:.1f} s"
)
along = bar.problem.grid.centroids()[:, 0].reshape(32, 16).mean(1)  # cells in C order, x slowest
fig, ax = plt.subplots(figsize=(7, 3.2), constrained_layout=True)
for E, style, label in (
    (bar.problem.E_true, "k--", "ground truth"),
    (bar.E, "o-", f"L0: {bar.n_regions} regions, ε_u = {bar.eps_u_max:.2%}"),
):
    ax.plot(100 * along, E.reshape(32, 16).mean(1) / 1e7, style, ms=4, label=label)
ax.set_xlabel("distance from the clamp (cm)")
ax.set_ylabel("E (1e7 Pa), section mean")
ax.legend(fontsize=9)
fig.savefig(OUT / "material_bar.png", dpi=110)

# %%
# The figure: the two regularizations on the same data.

# default weights: mu, r_p per observed displacement component and per adjacent pair
# (Problem.weights = "mean"), so they carry over to the 12k-hex figure unchanged
l0 = run(figure_problem(HEIGHT, regularization="l0", extra_sets=EXTRA), ADMM)
l2 = run(figure_problem(HEIGHT, regularization="l2", mu=2e-5, extra_sets=EXTRA), L2)
for name, r in (("L0", l0), ("L2", l2)):
    print(
        f"{name}: eps_u = {r.eps_u_max:.3%}, eps_E = {r.eps_E:.1%}, regions = {r.n_regions}, "
        f"distinct values = {r.quantization.n_values}, {r.time_s:.1f} s"
    )

# %%
# The middle slice of the figure: the truth and the two recoveries.

fields = [
    ("ground truth", l0.problem.E_true.numpy()),
    (f"L0: {l0.n_regions} regions, ε_u = {l0.eps_u_max:.2%}", l0.E.numpy()),
    (f"L2: {l2.n_regions} regions, ε_u = {l2.eps_u_max:.2%}", l2.E.numpy()),
]
fig, axes = plt.subplots(1, 3, figsize=(10, 5), constrained_layout=True)
for ax, (title, E) in zip(axes, fields, strict=True):
    slice_ = middle_slice(l0.problem, E / 1e7)
    im = ax.imshow(slice_, origin="lower", cmap="viridis", vmin=0, vmax=10)
    ax.set_title(title, fontsize=10)
    ax.set_axis_off()
fig.colorbar(im, ax=axes, shrink=0.8, label="E (1e7 Pa), middle slice")
fig.savefig(OUT / "material_l0_vs_l2.png", dpi=110)

# %%
# The μ/r_p trade-off: larger ratios tie more neighbours into one region.

r_p = 2e-4  # the default
ratios = (0.01, 1.0) if SMALL else (0.001, 0.01, 0.1, 1.0)
counts = []
for ratio in ratios:
    r = run(figure_problem(HEIGHT, mu=ratio * r_p, r_p=r_p, extra_sets=EXTRA), ADMM)
    counts.append((ratio, r.n_regions, r.eps_u_max))
    print(f"mu/r_p = {ratio:g}: {r.n_regions} regions, eps_u = {r.eps_u_max:.3%}")
fig, ax = plt.subplots(figsize=(5, 3.5), constrained_layout=True)
ax.semilogx([c[0] for c in counts], [c[1] for c in counts], "o-")
ax.set_xlabel("μ / r_p")
ax.set_ylabel("material regions")
ax.set_title("L0: larger μ/r_p, sparser material")
fig.savefig(OUT / "material_tradeoff.png", dpi=110)
