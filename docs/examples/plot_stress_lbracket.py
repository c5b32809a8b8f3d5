"""
# A stress-constrained L-bracket

A stress-constrained L-bracket in a loop of one's own (PolyStress, Giraldo-Londoño & Paulino
2021): the least volume with every cell's von Mises stress under σ_lim = 100 MPa.

The design domain (grid, supports, load, the polynomial filter and the threshold projection)
comes from the built-in problem; the loop is the method: an augmented Lagrangian of one
polynomial vanishing constraint per cell, five MMA iterations per multiplier update, β + 1
every five updates. ``designs.stress.run`` adds the convergence test, the thresholded check,
checkpoints and pictures.

Run ``python docs/examples/plot_stress_lbracket.py`` (``TORCHFEM_EXAMPLE_SMALL=1`` for 40 × 40).
"""

import os

import matplotlib.pyplot as plt
import torch

from designs.stress import StressModel, lbracket
from torchfem.optim import MMA
from torchfem.stress import AugmentedLagrangian, polynomial_vanishing

# %%
# The domain and its stressed cells, MMA on the densities, one multiplier per cell.

small = bool(os.environ.get("TORCHFEM_EXAMPLE_SMALL"))
model = StressModel(lbracket(40 if small else 100))
x = torch.full((model.n_vars,), 0.5, dtype=torch.float64, requires_grad=True)
optimizer = MMA([x], lower=0.0, upper=1.0, move=0.15, asyinit=0.2)
penalty = AugmentedLagrangian(int(model.stressed.sum()))  # one constraint per cell
last = {}


def closure():
    state = model.analyse(x)  # densities, stiffness, displacements (differentiable)
    ratio, eta = model.stress_ratios(state)  # solid von Mises / σ_lim, relaxation E(ρ)/E0
    last["g"], last["peak"] = polynomial_vanishing(ratio, eta), float((eta * ratio).max())
    return model.volume_fraction(x) + penalty(last["g"]), []


# %%
# The loop.

for step in range(1, 61 if small else 151):
    for _ in range(5):
        optimizer.step(closure)
    penalty.update(last["g"])
    if step % 5 == 0:
        model.projection.beta = min(model.projection.beta + 1, 10)
volume = float(model.volume_fraction(x.detach()))
print(f"volume fraction {volume:.3f}, max relaxed von Mises {100 * last['peak']:.1f} MPa")

# %%
# The design (black: solid; the cut-out corner, outside the domain, tinted) and each cell's
# relaxed von Mises stress, which the loop holds under 100 MPa.

state = model.analyse(x.detach())
ratio, eta = model.stress_ratios(state)
stress = torch.full((model.grid.n_cells,), float("nan"), dtype=torch.float64)
stress[model.stressed] = 100 * eta * ratio
density = torch.where(model.inside, state["x_phys"], float("nan"))
fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4.4), layout="constrained")
for ax, field, cmap in ((left, density, "gray_r"), (right, stress, "viridis")):
    image = ax.imshow(field.reshape(model.grid.shape).T, origin="lower", cmap=cmap)
    image.cmap.set_bad("#dbe4ee")
    ax.set_axis_off()
image.set_clim(0, 100)
fig.colorbar(image, ax=right, label="relaxed von Mises stress (MPa)")
