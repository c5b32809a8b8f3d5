"""
# Make it stand: a leaning egg, hollowed

A leaning egg (an ellipsoid with a flat base, sheared sideways) topples when printed solid: its
centre of mass lies outside its base. ``designs.mass`` hollows it (Musialski et al. 2016, §6.2,
after Prévost et al. 2013): the outer surface stays, the inner wall moves (an offset of the
outer surface by a field of manifold harmonics), until the centre of mass is over the base
and low. Writes the result directory with shape.stl (both surfaces of the hollow solid, mm).

Run ``python docs/examples/plot_make_it_stand.py`` (``TORCHFEM_EXAMPLE_SMALL=1``: a coarser
surface and 24 harmonics); ``TORCHFEM_EXAMPLE_OUT=DIR`` picks the output folder (default
``out/make_it_stand``).
"""

import os
from pathlib import Path

import matplotlib.pyplot as plt
import torch
import trimesh

from designs.mass import Problem, Settings, leaning_shape, run

torch.set_default_dtype(torch.float64)
SMALL = os.environ.get("TORCHFEM_EXAMPLE_SMALL") == "1"
OUT = Path(os.environ.get("TORCHFEM_EXAMPLE_OUT", "out/make_it_stand"))

# %%
# The egg is 60 mm tall and 30 mm across, sheared by half its height; solid, its centre of
# mass is outside its flat base.

shape = leaning_shape(lean=0.5, subdivisions=2 if SMALL else 3)
problem = Problem("stand", shape, n_harmonics=24 if SMALL else 72)
result = run(problem, Settings(progress=False), out=OUT)
s = result.summary()
print(
    f"support margin {s['support_margin']:.2f} mm (> 0: over the base), centre "
    f"{s['height_of_center']:.1f} mm high, wall {s['wall_min']:.2f}-{s['wall_max']:.2f} mm, "
    f"{s['time_s']:.1f} s"
)

# %%
# The section through the x–z plane: the outer surface (fixed), the inner wall (designed), the
# solid egg's centre of mass (×) and the hollowed one's (●), over the base (thick line).

V, F = result.surfaces()
segments = trimesh.intersections.mesh_plane(trimesh.Trimesh(V, F), [0, 1, 0], [0, 0, 0])
solid_center = shape.center_mass
base = result.support[:, 0]
fig, ax = plt.subplots(figsize=(5, 6), layout="constrained")
for a, b in segments:
    ax.plot([a[0], b[0]], [a[2], b[2]], color="0.2", lw=1)
ax.plot([base.min(), base.max()], [0, 0], color="tab:green", lw=4, label="base")
ax.plot(*solid_center[[0, 2]], "x", color="tab:red", ms=10, mew=2, label="solid: topples")
ax.plot(*result.center[[0, 2]], "o", color="tab:blue", ms=8, label="hollowed: stands")
ax.set_aspect("equal")
ax.set_xlabel("x (mm)")
ax.set_ylabel("z (mm)")
ax.legend(loc="upper left", fontsize=8)
ax.set_title(f"support margin {s['support_margin']:.1f} mm", fontsize=10)
print(f"solid centre of mass at x = {solid_center[0]:.1f} mm, base up to x = {base.max():.1f} mm")
