"""A stress-constrained L-bracket in a loop of one's own (PolyStress, Giraldo-Londoño & Paulino
2021): the least volume with every cell's von Mises stress under σ_lim = 100 MPa.

The design domain (grid, supports, load, the polynomial filter and the threshold projection)
comes from the built-in problem; the loop is the method: an augmented Lagrangian of one
polynomial vanishing constraint per cell, five MMA iterations per multiplier update, β + 1
every five updates. ``designs.stress.run`` adds the convergence test, the thresholded check,
checkpoints and pictures.

Run ``python docs/examples/stress_lbracket.py`` (``TORCHFEM_EXAMPLE_SMALL=1`` for 40 × 40).
"""

import os

import torch

from designs.stress import StressModel, lbracket
from torchfem.optim import MMA
from torchfem.stress import AugmentedLagrangian, polynomial_vanishing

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


for step in range(1, 61 if small else 151):
    for _ in range(5):
        optimizer.step(closure)
    penalty.update(last["g"])
    if step % 5 == 0:
        model.projection.beta = min(model.projection.beta + 1, 10)
volume = float(model.volume_fraction(x.detach()))
print(f"volume fraction {volume:.3f}, max relaxed von Mises {100 * last['peak']:.1f} MPa")
