"""
# A bridge that looks like its exemplar

Structure and appearance together (Martínez et al. 2015, Figs. 1–3): minimize the appearance
energy of an exemplar pattern under the compliance bound C <= 1.2 C_opt and V <= 35 %, for two
exemplars on the same bridge, then cut each design as a laser would. At the gallery's size,
352 × 176 cells (the paper's Fig. 2, 62k cells, N = 15 neighbourhoods, caps 40/25/12 over three
levels), the bridge fills with the exemplar's cells; at the reduced size of CI
(``TORCHFEM_EXAMPLE_SMALL=1``: 48 × 24, N = 5) the grid is too coarse to hold them.

Run ``python docs/examples/plot_appearance_bridge.py``; ``TORCHFEM_EXAMPLE_OUT=DIR`` picks the
output folder (default ``out/appearance_bridge``), one result directory per exemplar (result
files, panel.png, the laser-cut shape.svg and shape.dxf).
"""

import os
from dataclasses import replace
from pathlib import Path

import matplotlib.pyplot as plt

import fabrication
from designs import appearance

SMALL = os.environ.get("TORCHFEM_EXAMPLE_SMALL") == "1"
OUT = Path(os.environ.get("TORCHFEM_EXAMPLE_OUT", "out/appearance_bridge"))
EXEMPLARS = ("cells", "sponge")  # built-in (also grid, web) or the paths of images

if SMALL:  # 48 x 24 cells, N = 5 neighbourhoods, short iteration caps
    size = dict(nelx=48, nely=24, exemplar_size=64, exemplar_feature=10)
    settings = appearance.Settings(
        alpha=1.2, delta=2, iterations=[12, 6, 3], copt_iterations=[30, 15, 8], progress=False
    )
else:  # 352 x 176 cells, N = 15, caps 40/25/12 (the paper's 77 iterations)
    size = dict(nelx=352, nely=176, exemplar_size=200, exemplar_feature=24)
    settings = appearance.Settings(
        alpha=1.2, iterations=[40, 25, 12], copt_iterations=[60, 30, 15], progress=False
    )

# %%
# C_opt, the plain SIMP optimum on every level, is the same for both exemplars: computed once.

problem = appearance.builtin("bridge", **size)
reference = appearance.compliance_reference(problem, settings)
results = {}
for kind in EXEMPLARS:
    res = appearance.run(
        replace(problem, exemplar=kind), settings, reference=reference, out=OUT / kind
    )
    results[kind] = res
    print(
        f"{kind}: C/C_opt = {res.compliance_ratio:.4f}, "
        f"A/A_opt = {res.appearance_energy / res.appearance_energy_c_opt:.3f}, "
        f"V = {res.volume_fraction:.3f}, {res.timings['total_s']:.1f} s"
    )

# %%
# What the numbers measure. C/C_opt is the compliance of the optimized density field over
# C_opt's. A is the paper's eq. (2) of that same field (its grey levels as they are, before any
# thresholding) against its nearest exemplar neighbourhoods, with the occurrence term off;
# A_opt is the same measure of the C_opt shape, so A/A_opt < 1 means the design looks more like
# the exemplar than the plain optimum does.
#
# The pictures show each design as it would be fabricated: thresholded at 0.5, only the
# components anchored to a support or the load kept (``fabrication.cut_paths``, the outline in
# [cells/shape.svg](plot_appearance_bridge/cells/shape.svg) and
# [sponge/shape.svg](plot_appearance_bridge/sponge/shape.svg)). At this size a few small cells
# float free of the structure; the cut drops them, and the titles count them.

fig, axes = plt.subplots(
    len(results), 2, figsize=(10, 3.0 * len(results)), width_ratios=[1, 2], layout="constrained"
)
for (kind, res), (left, right) in zip(results.items(), axes, strict=True):
    cut = fabrication.cut_paths(res.density, res.anchors)
    left.imshow(res.exemplar.T, origin="lower", cmap="Greys", vmin=0, vmax=1)
    left.set_title(f"exemplar {kind!r}", fontsize=9)
    right.imshow(cut.solid.T, origin="lower", cmap="Greys", vmin=0, vmax=1)
    right.set_title(
        f"as cut: C/C_opt = {res.compliance_ratio:.3f}, "
        f"A/A_opt = {res.appearance_energy / res.appearance_energy_c_opt:.2f}, "
        f"{cut.components.removed} loose piece(s) dropped",
        fontsize=9,
    )
for ax in axes.ravel():
    ax.set_axis_off()

# %%
# The C_opt shape both are compared with, thresholded the same way:

density_c_opt = next(iter(results.values())).density_c_opt
plt.figure(figsize=(6.6, 3.5), layout="constrained")
plt.imshow((density_c_opt > 0.5).T, origin="lower", cmap="Greys", vmin=0, vmax=1)
plt.title(f"C_opt shape (plain SIMP, V = {density_c_opt.mean():.2f})", fontsize=9)
plt.axis("off")
