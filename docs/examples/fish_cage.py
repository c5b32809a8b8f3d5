"""A fish-shaped metallophone bar tuned by deforming its outline with a cage (Musialski et al.
2016, Fig. 10, 12).

The fish is cut from 8 mm aluminium plate; a cage of nine control points around it (15 design
parameters after fixing rigid motion) bends its outline until the first three modes sound
1200, 2900 and 3300 Hz. The thickness stays constant, so the bar is still laser-cut from plate,
but the silhouette moves (compare with the thickness parameterization, which keeps it). Writes
the result directory (bar.stl in mm, the spectrum plot, the struck sound) and a picture of the
rest and tuned outlines with their cages.

    python docs/examples/fish_cage.py

``TORCHFEM_EXAMPLE_SMALL=1``: triangle edges of 20 mm instead of 10 mm (for tests);
``TORCHFEM_EXAMPLE_OUT=DIR``: the output folder (default ``out/fish_cage``).
"""

import json
import os
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure

from designs.frequency import Problem, Settings, run

torch.set_default_dtype(torch.float64)
SMALL = os.environ.get("TORCHFEM_EXAMPLE_SMALL") == "1"
OUT = Path(os.environ.get("TORCHFEM_EXAMPLE_OUT", "out/fish_cage"))

problem = Problem(
    shape="fish",
    length=0.2,
    thickness=0.008,
    modes="all",  # every elastic mode in order, as in the paper's fish
    param="cage",
    cage_points=9,
    targets=[1200.0, 2900.0, 3300.0],
    mesh_size=0.02 if SMALL else 0.01,
)
result = run(problem, Settings(progress=False), out=OUT)
bar, alpha = result.model, result.alpha
s = result.summary()
print(
    "achieved "
    + ", ".join(f"{f:.1f}" for f in result.achieved)
    + f" Hz (max error {s['max_rel_error']:.2%}, {s['time_s']:.1f} s, "
    f"{s['n_full_evaluations']} full + {s['n_subspace_evaluations']} subspace evaluations)"
)

# the rest and the tuned bar with their cages, in millimetres
fig = Figure(figsize=(7, 4))
ax = fig.subplots()
for pts, cage, colour, label in (
    (bar.points, bar.cage.numpy(), "0.6", "input"),
    (
        bar.outline_points(alpha).detach().numpy(),
        bar.deformed_cage(alpha).detach().numpy(),
        "tab:orange",
        "tuned",
    ),
):
    ax.triplot(*(1000 * pts.T), bar.triangles, color=colour, lw=0.4)
    c = 1000 * np.vstack([cage, cage[:1]])
    ax.plot(c[:, 0], c[:, 1], "o--", color=colour, lw=1, ms=4, label=f"{label} cage")
ax.set_aspect("equal")
ax.set_xlabel("x (mm)")
ax.set_ylabel("y (mm)")
ax.legend(loc="upper right", fontsize=8)
ax.set_title(
    "fish bar in a 9-point cage: " + ", ".join(f"{f:.0f}" for f in result.achieved) + " Hz"
)
fig.tight_layout()
fig.savefig(OUT / "cage.png", dpi=120)
(OUT / "fish_cage.json").write_text(json.dumps(s, indent=2))
print(f"wrote {OUT}/cage.png, " + ", ".join(sorted(result.files)))
