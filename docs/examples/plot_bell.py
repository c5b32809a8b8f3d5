"""
# A tuned handbell

A bronze handbell tuned by its wall thickness, with locked mode pairs (Musialski et al. 2016,
§5.1, §6.1).

The outer surface (a procedural surface of revolution, 100 mm across the mouth) stays fixed; the
inner surface is the outer one offset inwards by a wall field of 16 manifold harmonics, and the
solid between is meshed with quadratic wedges. A round bell's modes come in degenerate pairs;
each of the first two pairs is locked to one tone, D6 (1174.66 Hz) and F♯7 (2959.96 Hz). Writes
the result directory (bell.stl in mm, the spectrum plot and 3 s of struck sound) and a picture
of the bell's section and wall.

    python docs/examples/plot_bell.py

``TORCHFEM_EXAMPLE_SMALL=1``: a coarse bell for tests (12 vertices per ring, 5 rings, 8 harmonics);
``TORCHFEM_EXAMPLE_OUT=DIR``: the output folder (default ``out/bell``).
"""

import json
import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import torch

from designs.frequency import Problem, Settings, run

torch.set_default_dtype(torch.float64)
SMALL = os.environ.get("TORCHFEM_EXAMPLE_SMALL") == "1"
OUT = Path(os.environ.get("TORCHFEM_EXAMPLE_OUT", "out/bell"))

# %%
# The bell's outer surface stays; the wall under it is tuned (a few seconds per evaluation on
# the full mesh, most steps in the 16-harmonic subspace).

size = dict(n_around=12, n_profile=5, n_harmonics=8) if SMALL else {}
problem = Problem(shape="bell", **size)  # D6 and F#7, each a locked pair, bronze, 3 mm wall
result = run(problem, Settings(progress=False), out=OUT)
bell, alpha = result.model, result.alpha
s = result.summary()
print(
    "achieved "
    + ", ".join(f"{f:.2f}" for f in result.achieved)
    + f" Hz (max error {s['max_rel_error']:.2e}, {s['time_s']:.1f} s, "
    f"{s['n_full_evaluations']} full + {s['n_subspace_evaluations']} subspace evaluations)"
)

# %%
# The section through the x-z plane (x >= 0) and the wall thickness along the profile
x_out = bell.points
x_in = bell.inner(alpha).detach().numpy()
wall = result.thickness
ring = np.flatnonzero((np.abs(x_out[:, 1]) < 1e-12) & (x_out[:, 0] >= -1e-12))
ring = ring[np.argsort(-x_out[ring, 2])]
fig = plt.figure(figsize=(8, 3.6))
ax, bx = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1, 1.3]})
for x, label, colour in ((x_out, "outer (fixed)", "0.3"), (x_in, "inner (tuned)", "tab:orange")):
    ax.plot(1000 * x[ring, 0], 1000 * x[ring, 2], "o-", ms=3, color=colour, label=label)
ax.set_aspect("equal")
ax.set_xlabel("r (mm)")
ax.set_ylabel("z (mm)")
ax.legend(fontsize=8)
ax.set_title("section")
arc = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(x_out[ring], axis=0), axis=1))])
bx.plot(1000 * arc, 1000 * wall[ring], "o-", ms=3, color="tab:orange", label="tuned")
bx.axhline(1000 * result.problem.thickness, color="0.5", ls="--", lw=1, label="initial")
bx.set_xlabel("arc length from the crown (mm)")
bx.set_ylabel("wall (mm)")
bx.legend(fontsize=8)
bx.set_title("wall thickness along the profile")
fig.tight_layout()
fig.savefig(OUT / "section.png", dpi=120)
(OUT / "bell.json").write_text(json.dumps(s, indent=2))
print(f"wrote {OUT}/section.png, " + ", ".join(sorted(result.files)))

# %%
# The spectrum with its targets, and the bell struck (3 s, [bell.stl](plot_bell/bell.stl) is
# the part to cast or print):
#
# <audio controls src="sound.wav"></audio>

image = plt.imread(OUT / "spectrum.png")
plt.figure(figsize=(image.shape[1] / 100, image.shape[0] / 100)).figimage(image)
