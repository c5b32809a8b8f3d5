"""
# A two-scale beam that bends into an S

A beam clamped on the left and pulled on the right should bend into an S (Zhu et al. 2017,
Fig. 10). Every macro cell holds the properties ``p = [ρ, E, ν, G]`` of a cubic microstructure
and must stay inside the shipped 2D cubic gamut, ``Φ(p) ≤ 0``; the loop moves them so the top
and bottom edges follow the S. The cells then map back to the database's microstructures
(boundary-mismatch tiling) and the full-resolution model becomes a printable STL.

Run ``python docs/examples/plot_twoscale_beam.py`` (``TORCHFEM_EXAMPLE_SMALL=1`` for 16 × 4
cells); ``TORCHFEM_EXAMPLE_OUT=DIR`` picks the folder of ``beam.stl``.
"""

import os
from pathlib import Path

import matplotlib.pyplot as plt
import torch

from designs.twoscale import Settings, TwoScaleModel, beam_s, map_back, resolve_gamut
from torchfem.optim import GCMMA

# %%
# The problem (targets on the edges' y displacements, the paper's mass term), the gamut and
# its database, and GCMMA on the normalized properties of every cell.

small = os.environ.get("TORCHFEM_EXAMPLE_SMALL") == "1"
out = Path(os.environ.get("TORCHFEM_EXAMPLE_OUT", "out/twoscale_beam"))
problem = beam_s(16, 4) if small else beam_s(64, 16)
gamut, database = resolve_gamut(problem)  # "2d-cubic"
model = TwoScaleModel(problem, gamut)
x = model.initial().requires_grad_(True)
optimizer = GCMMA([x], lower=0.0, upper=1.0, move=0.1)
scales = {}


def closure():
    state = model.evaluate(x)  # properties on the gamut, displacements, target error
    scales.setdefault("compliance", float(state["compliance"].detach()))
    scales.setdefault("target_error", float(state["target_error"].detach()))
    return model.objective(state, scales), []


for _ in range(12 if small else 60):
    optimizer.step(closure)

# %%
# The properties moved onto the gamut, the deformation they give, and the microstructures.

with torch.no_grad():
    p = model.feasible(model.retract(model.properties(x))[0])
    u = model.displacements(p).reshape(*model.grid.node_shape, 2)
    error = float(model.target_error(u.reshape(-1)))
cells = map_back(p, problem.shape, gamut, database, Settings(depth=8, voxel_size=0.25))
out.mkdir(parents=True, exist_ok=True)
report = cells.write_stl(out / "beam.stl", "stiff.stl")
print(f"target error {error:.3f}, max phi {float(model.phi(p).max()):.2e}")
print(f"mismatch {cells.mismatch_before} -> {cells.mismatch_after} voxels, "
      f"{cells.voxel_count} voxels, watertight {report['watertight']}, "
      f"{report['bodies']} body, {report['loose_voxels']} loose voxels left out")  # fmt: skip

# %%
# The top edge's target and its displacement, and the beam's microstructure (black: solid).

fig, (top, micro) = plt.subplots(2, 1, figsize=(9, 5.5), layout="constrained")
target = model.target.reshape(*model.grid.node_shape, 2)[:, -1, 1]
top.plot(target, "k.", label="target")
top.plot(u[:, -1, 1], label="optimized")
top.set(xlabel="node along x", ylabel="u_y of the top edge")
top.legend()
micro.imshow(~cells.voxels.T, origin="lower", cmap="gray", interpolation="nearest")
micro.set_axis_off()
plt.show()
