"""
# A shelf, a phone stand and an arch by exemplar

The scenarios of Martínez et al. 2015 (Figs. 7, 11, 12), each with two exemplars: a shelf
fixed on the ground with shelves cantilevered from its sides (Fig. 11), a phone stand (Fig.
12) and an arch that carries only its own weight (Fig. 7, Pedersen's interpolation, v_min =
20 %). Each is optimized at α = 1.2 for the ``cells`` and the ``grid`` exemplar on the built-in
problem's grid (the paper's: 96 × 144, 128 × 128, 128 × 64 cells), with N = 11
neighbourhoods over three levels. ``TORCHFEM_EXAMPLE_SMALL=1`` runs a quarter of each grid on
two levels: quick, and too coarse to show an exemplar.

Run ``python docs/examples/plot_appearance_scenarios.py``; it writes
``appearance_scenarios.png`` to ``TORCHFEM_EXAMPLE_OUT`` (default ``out``).
"""

import os
from dataclasses import replace
from pathlib import Path

import matplotlib.pyplot as plt

import fabrication
from designs import appearance

SMALL = os.environ.get("TORCHFEM_EXAMPLE_SMALL") == "1"
OUT = Path(os.environ.get("TORCHFEM_EXAMPLE_OUT", "out"))
SCENARIOS = ("shelf", "phone_stand", "arch_selfweight")
EXEMPLARS = ("cells", "grid")

if SMALL:  # a quarter of each built-in grid (sizes divisible by 4), two levels
    grids = {"shelf": (24, 36), "phone_stand": (32, 32), "arch_selfweight": (32, 16)}
    settings = appearance.Settings(
        delta=2, levels=2, iterations=[6, 3], copt_iterations=[20, 10], progress=False
    )
    size, feature = 40, 8
else:  # the built-in grids, N = 11
    grids = {name: (None, None) for name in SCENARIOS}
    settings = appearance.Settings(
        delta=5, iterations=[20, 10, 6], copt_iterations=[60, 30, 15], progress=False
    )
    size, feature = 128, 16

# %%
# One C_opt per scenario, shared by its two exemplars.

rows = []
for name in SCENARIOS:
    nx, ny = grids[name]
    problem = appearance.builtin(
        name, nelx=nx, nely=ny, exemplar_size=size, exemplar_feature=feature
    )
    reference = appearance.compliance_reference(problem, settings)
    results = {
        kind: appearance.run(replace(problem, exemplar=kind), settings, reference=reference)
        for kind in EXEMPLARS
    }
    rows.append((name, reference, results))
    print(name, {k: f"C/C_opt {r.compliance_ratio:.3f}" for k, r in results.items()})

# %%
# Each design as it would be cut (thresholded at 0.5, the components anchored to a support, a
# load or a passive plate kept), under its exemplar. A/A_opt is the appearance energy (eq. 2,
# measured on the optimized density field before thresholding) over the C_opt shape's under
# the same exemplar: below 1, the design looks more like the exemplar than the plain optimum.

fig = plt.figure(figsize=(9, 3.0 * (len(rows) + 0.7)), layout="constrained")
axes = fig.subplots(len(rows) + 1, 3, height_ratios=[0.7] + [1.0] * len(rows))


def show(ax, image, title):
    ax.imshow(image.T, origin="lower", cmap="Greys", vmin=0, vmax=1, interpolation="nearest")
    ax.set_title(title, fontsize=8)
    ax.set_axis_off()


axes[0, 0].set_axis_off()
for ax, kind in zip(axes[0, 1:], EXEMPLARS, strict=True):
    show(ax, rows[0][2][kind].exemplar, f"exemplar {kind!r}")
for (name, reference, results), ax_row in zip(rows, axes[1:], strict=True):
    show(ax_row[0], reference.density > 0.5, f"{name}: C_opt shape")
    for ax, (kind, res) in zip(ax_row[1:], results.items(), strict=True):
        cut = fabrication.cut_paths(res.density, res.anchors)
        rel = res.appearance_energy / res.appearance_energy_c_opt
        show(ax, cut.solid, f"{kind}: C/C_opt {res.compliance_ratio:.2f}, A/A_opt {rel:.2f}")
OUT.mkdir(parents=True, exist_ok=True)
fig.savefig(OUT / "appearance_scenarios.png", dpi=110)
print("wrote", OUT / "appearance_scenarios.png")
