"""The weighted-sum failure of Martínez et al. 2015, Fig. 5: the linear blend A + λ C/C_opt
needs λ tuned per exemplar, the constrained form (C <= α C_opt) does not.

For two exemplars, optimize the bridge with the blend at several λ and with the constraint at
α = 1.2, and draw one panel: each row an exemplar, each column a λ (then the constrained result),
with C/C_opt under each shape. Run ``python docs/examples/appearance_weighted_sum.py``
(``TORCHFEM_EXAMPLE_SMALL=1``: a 32×16 bridge, two levels); it writes
``appearance_weighted_sum.png`` to ``TORCHFEM_EXAMPLE_OUT`` (default ``out``).
"""

import os
from dataclasses import replace
from pathlib import Path

from matplotlib.figure import Figure

from designs import appearance

SMALL = os.environ.get("TORCHFEM_EXAMPLE_SMALL") == "1"
OUT = Path(os.environ.get("TORCHFEM_EXAMPLE_OUT", "out"))

if SMALL:
    problem = appearance.builtin(
        "bridge", nelx=32, nely=16, volfrac=0.3, exemplar_size=40, exemplar_feature=8
    )
    settings = appearance.Settings(
        delta=2, levels=2, iterations=[8, 4], copt_iterations=[20, 10], progress=False
    )
else:
    problem = appearance.builtin(
        "bridge", nelx=96, nely=48, volfrac=0.3, exemplar_size=120, exemplar_feature=16
    )
    settings = appearance.Settings(
        delta=4, iterations=[20, 10, 5], copt_iterations=[60, 30, 15], progress=False
    )
lambdas = (0.01, 0.1, 1.0, 10.0)
reference = appearance.compliance_reference(problem, settings)
rows = []
for kind in ("cells", "sponge"):
    with_exemplar = replace(problem, exemplar=kind)
    row = []
    for lam in lambdas:
        res = appearance.run(
            with_exemplar, replace(settings, weighted_sum=lam), reference=reference
        )
        row.append((f"A + {lam:g} C/C_opt", res))
    res = appearance.run(with_exemplar, replace(settings, alpha=1.2), reference=reference)
    row.append(("ours, α = 1.2", res))
    rows.append((res.exemplar, row))
    print(kind, [f"{t}: x{r.compliance_ratio:.2f}" for t, r in row])

fig = Figure(figsize=(2.2 * (len(lambdas) + 2), 1.5 * len(rows)), layout="constrained")
axes = fig.subplots(len(rows), len(lambdas) + 2, squeeze=False)
for (exemplar, row), ax_row in zip(rows, axes, strict=True):
    ax_row[0].imshow(exemplar.T, origin="lower", cmap="Greys", vmin=0, vmax=1)
    ax_row[0].set_title("exemplar", fontsize=7)
    for ax, (title, res) in zip(ax_row[1:], row, strict=True):
        ax.imshow(res.density.T, origin="lower", cmap="Greys", vmin=0, vmax=1)
        ax.set_title(f"{title}\n×{res.compliance_ratio:.2f}", fontsize=7)
for ax in axes.ravel():
    ax.set_xticks([])
    ax.set_yticks([])
OUT.mkdir(parents=True, exist_ok=True)
fig.savefig(OUT / "appearance_weighted_sum.png", dpi=110)
print("wrote", OUT / "appearance_weighted_sum.png")
