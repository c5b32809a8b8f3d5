"""
# The MBB beam in a training loop

The MBB beam of the 88-line code in the PyTorch training-loop style: a tensor of densities, a
filter, the FE layer, a loss and ``optimizer.step()``. With top88's settings it takes 94
iterations to c = 203.1925, as the 88-line code does. For 3D use ``Grid((nelx, nely, nelz))``
and 3-component boxes and forces; for a GPU pass ``device="cuda"`` to the Grid and the densities.

Run ``python docs/examples/plot_mbb.py`` (``TORCHFEM_EXAMPLE_SMALL=1`` for a 30 × 10 beam).
"""

import os

import matplotlib.pyplot as plt
import torch

from torchfem import Elasticity, Grid, Isotropic
from torchfem.filters import SensitivityFilter
from torchfem.interpolation import simp
from torchfem.optim import OC

# %%
# The half beam (it is symmetric about its left edge), a load on the top left corner, 50 %
# material, and top88's sensitivity filter and optimality-criteria update.

nelx, nely = (30, 10) if os.environ.get("TORCHFEM_EXAMPLE_SMALL") else (60, 20)
device = "cpu"

grid = Grid((nelx, nely), device=device)
model = Elasticity(grid, Isotropic(E=1.0, nu=0.3))
model.fix(box=([0, 0], [0, nely]), dofs="x")  # symmetry line of the half beam
model.fix(box=([nelx, 0], [nelx, 0]), dofs="y")  # roller under the far corner
model.add_force(box=([0, nely], [0, nely]), force=[0.0, -1.0])

x = torch.full((grid.n_cells,), 0.5, dtype=torch.float64, device=device, requires_grad=True)
sensitivity_filter = SensitivityFilter(grid, r_min=1.5)
optimizer = OC([x], lower=0.0, upper=1.0, move=0.2)


def closure():
    compliance = model.solve(simp(sensitivity_filter(x), penal=3.0)).compliance()
    return compliance, x.sum() - 0.5 * grid.n_cells  # volume constraint g <= 0


# %%
# The loop: one solve and one gradient per step, until no density moves by more than 0.01.

iteration, change = 0, 1.0
while change > 0.01:  # top88's stopping rule
    compliance = optimizer.step(closure)
    iteration, change = iteration + 1, optimizer.last["change"]
print(f"iterations: {iteration}, compliance: {float(compliance):.4f}")

# %%
# The densities (cells in C order over (x, y), so they reshape to the grid), mirrored to the
# whole beam.

beam = x.detach().cpu().reshape(nelx, nely)
plt.figure(figsize=(8, 8 * nely / (2 * nelx) + 0.2), layout="constrained")
plt.imshow(torch.cat([beam.flip(0), beam]).T, origin="lower", cmap="gray_r", vmin=0, vmax=1)
plt.axis("off")
