"""The scenarios of Martínez et al. 2015 (Figs. 7, 10, 11, 12), each with two exemplars.

Bridge (symmetric, Fig. 10), shelf (Fig. 11), phone stand (Fig. 12) and an arch carrying only
its own weight (Fig. 7, Pedersen's interpolation, v_min = 20 %), each optimized at α = 1.2 for
the ``cells`` and the ``grid`` exemplar; one panel: a row per scenario with the C_opt shape and
the two results, C/C_opt and the appearance energy relative to the C_opt shape's under each.
Run ``python docs/examples/appearance_scenarios.py`` (``TORCHFEM_EXAMPLE_SMALL=1``: halved
grids, two levels); it writes ``appearance_scenarios.png`` to ``TORCHFEM_EXAMPLE_OUT``
(default ``out``).
"""

import os
from dataclasses import replace
from pathlib import Path

from matplotlib.figure import Figure

from designs import appearance

SMALL = os.environ.get("TORCHFEM_EXAMPLE_SMALL") == "1"
OUT = Path(os.environ.get("TORCHFEM_EXAMPLE_OUT", "out"))

# (problem, finest grid): sizes divisible by 4 (8 along x for the mirrored bridge)
SCENARIOS = {
    "bridge_symmetric": (64, 32),
    "shelf": (40, 60),
    "phone_stand": (48, 48),
    "arch_selfweight": (64, 32),
}
if SMALL:
    SCENARIOS = {name: (nx // 2, ny // 2) for name, (nx, ny) in SCENARIOS.items()}
    settings = appearance.Settings(
        delta=2, levels=2, iterations=[6, 3], copt_iterations=[20, 10], progress=False
    )
    size, feature = 40, 8
else:
    settings = appearance.Settings(
        delta=3, iterations=[12, 6, 4], copt_iterations=[60, 30, 15], progress=False
    )
    size, feature = 64, 10

rows = []
for name, (nx, ny) in SCENARIOS.items():
    problem = appearance.builtin(
        name, nelx=nx, nely=ny, exemplar_size=size, exemplar_feature=feature
    )
    reference = appearance.compliance_reference(problem, settings)
    results = {
        kind: appearance.run(replace(problem, exemplar=kind), settings, reference=reference)
        for kind in ("cells", "grid")
    }
    rows.append((name, reference, results))
    print(name, {k: f"C/C_opt {r.compliance_ratio:.3f}" for k, r in results.items()})

fig = Figure(figsize=(7.5, 2.0 * len(rows)), layout="constrained")
axes = fig.subplots(len(rows), 3, squeeze=False)


def show(ax, field, title):
    ax.imshow(field.T, origin="lower", cmap="Greys", vmin=0, vmax=1)
    ax.set_title(title, fontsize=7)
    ax.set_xticks([])
    ax.set_yticks([])


for (name, reference, results), ax_row in zip(rows, axes, strict=True):
    show(ax_row[0], reference.density, f"{name}: C_opt shape")
    for ax, (kind, res) in zip(ax_row[1:], results.items(), strict=True):
        rel = res.appearance_energy / res.appearance_energy_c_opt
        show(ax, res.density, f"{kind}: C/C_opt {res.compliance_ratio:.2f}, A/A_opt {rel:.2f}")
OUT.mkdir(parents=True, exist_ok=True)
fig.savefig(OUT / "appearance_scenarios.png", dpi=110)
print("wrote", OUT / "appearance_scenarios.png")
