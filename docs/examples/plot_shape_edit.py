"""
# Editing a bottle opener until it survives

A printed PLA bottle opener breaks at its neck when the cap pushes on the ring (Xie et al.,
paper 004, Fig. 6). The part is meshed with quadratic tets and cut into domains (handle, neck,
head, and blending slabs between them); each edit of a domain updates only the stiffness
entries it touches, so the stress comes back quickly. We thicken the neck by hand, look, undo,
let the SQP find the least scaling that brings the peak under 55 MPa, and write the STL.

Run ``python docs/examples/plot_shape_edit.py`` (``TORCHFEM_EXAMPLE_SMALL=1`` for a coarse
mesh); ``TORCHFEM_EXAMPLE_OUT=DIR`` picks the folder of ``opener.stl``.
"""

import os
from pathlib import Path

from designs.shapeedit import ShapeEditor, builtin, optimize_scaling, stress_png

# %%
# The built-in opener: clamped at the handle's end, 60 N on the far half of the ring's hole,
# PLA with its self-weight. The domains come from two plane cuts across the neck's ends.

small = os.environ.get("TORCHFEM_EXAMPLE_SMALL") == "1"
out = Path(os.environ.get("TORCHFEM_EXAMPLE_OUT", "out/shape_edit"))
out.mkdir(parents=True, exist_ok=True)
setup = builtin("opener", edge_length=0.003 if small else 0.002)
editor = ShapeEditor(setup.model, setup.domains)
print(setup.model.mesh, "|", setup.domains.summary())
original = editor.analyse()
print(f"original: max von Mises {original.max_von_mises / 1e6:.1f} MPa")

# %%
# An edit by hand: the neck 1.25 times thicker (its axis 2 is z). Only the neck and its two
# blending slabs are re-evaluated; the solve starts from the last factorization.

editor.scale("neck", [1.0, 1.0, 1.25])
thicker = editor.analyse()
print(f"neck x1.25 thick: {thicker.max_von_mises / 1e6:.1f} MPa "
      f"({thicker.solver}, {1e3 * sum(thicker.seconds.values()):.0f} ms)")  # fmt: skip
editor.undo()

# %%
# The optimizer: the least change of the vertex positions with every monitored vertex under
# 55 MPa. The result is checked by a fresh assembly and solve of the edited mesh.

result = optimize_scaling(editor, 55e6)
fresh = editor.check()
print(f"SQP: {result.iterations} iterations, domains {result.domains_optimized}, "
      f"{len(result.constrained_vertices)} constrained vertices")  # fmt: skip
print(f"after: {fresh.max_von_mises / 1e6:.1f} MPa (fresh solve)")
for name in result.domains_optimized:
    print(f"  {name}: scale {editor.state.scales[setup.domains.index(name)].tolist()}")
stress_png(out / "stress.png", setup.model.mesh, editor.edited_mesh(), original, fresh)

import matplotlib.pyplot as plt  # noqa: E402

plt.figure(figsize=(11, 4.6))
plt.imshow(plt.imread(out / "stress.png"))
plt.axis("off")

# %%
# The edited surface, ready for the slicer.

import trimesh  # noqa: E402

from torchfem.tetmesh import surface_of  # noqa: E402

vertices, faces = surface_of(editor.edited_mesh())
trimesh.Trimesh(vertices, faces).export(out / "opener.stl")
print("wrote", out / "opener.stl")
