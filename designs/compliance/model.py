"""From a :class:`Problem` to torch functions: design map (passive cells, symmetry), filters,
interpolation, loads (with self-weight), and the objective and volume constraints.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from torchfem import Elasticity, Grid, Isotropic
from torchfem.errors import TorchFEMError
from torchfem.filters import DensityFilter, Heaviside, SensitivityFilter
from torchfem.interpolation import pedersen, ramp, simp

from .problem import Problem


def _mask(value, grid: Grid, what: str) -> tuple[str, torch.Tensor]:
    """Load a boolean mask; returns ("cells" | "nodes", flat bool tensor)."""
    if isinstance(value, str | Path):
        path = Path(value)
        if not path.is_file():
            raise FileNotFoundError(f"mask file {str(path)!r} of {what} does not exist")
        try:
            arr = np.load(path, allow_pickle=False)
        except ValueError as exc:
            raise TorchFEMError(f"mask file {str(path)!r} is not a .npy array: {exc}") from None
    else:
        arr = np.asarray(value)
    arr = arr.astype(bool)
    if arr.shape == tuple(grid.shape):
        kind = "cells"
    elif arr.shape == tuple(grid.node_shape):
        kind = "nodes"
    else:
        raise TorchFEMError(
            f"mask of {what} has shape {arr.shape}; need the cell shape {tuple(grid.shape)} "
            f"or the node shape {tuple(grid.node_shape)}"
        )
    return kind, torch.as_tensor(arr.reshape(-1), device=grid.device)


def _nodes(entry, grid: Grid, what: str) -> torch.Tensor:
    if (entry.box is None) == (entry.mask is None):
        raise TorchFEMError(f"each of {what} needs exactly one of box or mask")
    if entry.box is not None:
        sel = grid.select_nodes(box=entry.box)
    else:
        kind, m = _mask(entry.mask, grid, what)
        sel = torch.nonzero(m).reshape(-1) if kind == "nodes" else torch.unique(grid.cells[m])
    if len(sel) == 0:
        raise TorchFEMError(f"a region of {what} selects no nodes (box {entry.box})")
    return sel


def _cells(entry, grid: Grid) -> torch.Tensor:
    if (entry.box is None) == (entry.mask is None):
        raise TorchFEMError("each passive region needs exactly one of box or mask")
    if entry.box is not None:
        return grid.select_cells(box=entry.box)
    kind, m = _mask(entry.mask, grid, "passive")
    if kind != "cells":
        raise TorchFEMError("a passive region's mask must have the cell shape")
    return torch.nonzero(m).reshape(-1)


def mirror_orbits(shape, axes) -> torch.Tensor:
    """For each cell (C order), the index of its representative under the mirror planes through
    the domain's centre normal to ``axes`` (0, 1, 2): the image with the smallest coordinates."""
    idx = torch.meshgrid(*[torch.arange(n) for n in shape], indexing="ij")
    rep = [
        torch.minimum(i, n - 1 - i) if a in axes else i
        for a, (i, n) in enumerate(zip(idx, shape, strict=True))
    ]
    flat = torch.zeros_like(rep[0])
    for i, n in zip(rep, shape, strict=True):
        flat = flat * n + i
    return flat.reshape(-1)


class ComplianceModel:
    """The differentiable pieces of a compliance problem.

    Parameters
    ----------
    problem : the problem.
    device, dtype : where the tensors live (float64 by default).
    backend : linear solver backend for :meth:`torchfem.Elasticity.solve`.

    Attributes
    ----------
    grid, elasticity : the FE model (material E = 1; the interpolation scales it).
    variables : (n_cells,) long, the design variable of each cell, −1 for fixed cells.
    fixed_value : (n_cells,) density of the fixed cells (NaN elsewhere).
    n_vars : number of design variables.
    """

    def __init__(self, problem: Problem, *, device=None, dtype=torch.float64, backend="auto"):
        self.problem = p = problem
        self.grid = grid = Grid(p.shape, cell_size=p.cell_size, dtype=dtype, device=device)
        self.elasticity = el = Elasticity(grid, Isotropic(E=1.0, nu=p.nu), backend=backend)
        el.scale_map = "always"  # every iteration assembles alike, so a resume is exact
        self.load_nodes = torch.zeros(grid.n_nodes, dtype=torch.bool, device=grid.device)
        for s in p.supports:
            sel = _nodes(s, grid, "supports")
            el.fix(sel, dofs=s.dofs)
            self.load_nodes[sel] = True
        for ld in p.loads:
            sel = _nodes(ld, grid, "loads")
            f = torch.as_tensor(ld.force, dtype=dtype, device=grid.device)
            el.add_force(sel, force=f / len(sel) if ld.total else f, case=ld.case)
            self.load_nodes[sel] = True
        n = grid.n_cells
        self.fixed_value = torch.full((n,), float("nan"), dtype=dtype, device=grid.device)
        self.passive_solid = torch.zeros(n, dtype=torch.bool, device=grid.device)
        self.passive_void = torch.zeros(n, dtype=torch.bool, device=grid.device)
        for region in p.passive:
            if not 0 <= region.value <= 1:
                raise TorchFEMError(
                    f"a passive region's value must be in [0, 1], got {region.value}"
                )
            cells = _cells(region, grid)
            self.fixed_value[cells] = float(region.value)
            if region.value == 1:
                self.passive_solid[cells] = True
            elif region.value == 0:
                self.passive_void[cells] = True
        self.fixed = ~torch.isnan(self.fixed_value)
        if bool(self.fixed.all()):
            raise TorchFEMError("every cell is passive: nothing to optimize")
        axes = ["xyz".index(a) for a in p.symmetry]
        orbit = mirror_orbits(p.shape, axes).to(grid.device)
        reps = torch.unique(orbit[~self.fixed])
        self.variables = torch.full((n,), -1, dtype=torch.long, device=grid.device)
        self.variables[~self.fixed] = torch.searchsorted(reps, orbit[~self.fixed])
        self.n_vars = len(reps)
        self.representatives = reps
        self.n_cases = len(el.forces) if p.loads else 1
        weights = p.case_weights or [1.0] * self.n_cases
        self.case_weights = torch.as_tensor(weights, dtype=dtype, device=grid.device)
        self.density_filter = self.sensitivity_filter = None
        if p.filter == "density":
            self.density_filter = DensityFilter(grid, p.rmin)
        elif p.filter == "sensitivity":
            self.sensitivity_filter = SensitivityFilter(grid, p.rmin)
        self.projection = (
            Heaviside(1.0, beta_max=p.beta_max, every=p.beta_every) if p.heaviside else None
        )
        self.cell_volume = float(np.prod(grid.cell_size))

    # ------------------------------------------------------------------ design fields
    def initial(self) -> torch.Tensor:
        """Uniform start at ``volfrac`` (top88), corrected for the fixed cells' volume."""
        n = self.grid.n_cells
        free = int((~self.fixed).sum())
        fixed_sum = float(self.fixed_value[self.fixed].sum()) if bool(self.fixed.any()) else 0.0
        v = (self.problem.volfrac * n - fixed_sum) / free
        if not 0 < v <= 1:
            raise TorchFEMError(
                f"volfrac {self.problem.volfrac} is impossible with the passive regions "
                f"(the free cells would need density {v:.3g})"
            )
        return torch.full((self.n_vars,), v, dtype=self.grid.dtype, device=self.grid.device)

    def full(self, x: torch.Tensor) -> torch.Tensor:
        """Densities of all cells (n_cells,) from the design variables (n_vars,)."""
        free = x[self.variables.clamp(min=0)]
        return torch.where(self.fixed, torch.nan_to_num(self.fixed_value), free)

    def physical(self, x: torch.Tensor):
        """``(x_phys, x_stiff)``: the physical densities (volume, self-weight) and the field the
        stiffness law sees (x_phys through the sensitivity-filter hook when that filter is on)."""
        xf = self.full(x)
        if self.density_filter is not None:
            xf = self.density_filter(xf)
            if self.projection is not None:
                xf = self.projection(xf)
            xf = torch.where(self.fixed, torch.nan_to_num(self.fixed_value), xf)
        xs = self.sensitivity_filter(xf) if self.sensitivity_filter is not None else xf
        return xf, xs

    def stiffness(self, x_stiff: torch.Tensor) -> torch.Tensor:
        p = self.problem
        if p.interpolation == "simp":
            return simp(x_stiff, p.penal, E0=p.E0, E_min=p.E_min)
        if p.interpolation == "ramp":
            return ramp(x_stiff, p.ramp_q, E0=p.E0, E_min=p.E_min)
        return pedersen(x_stiff, p.penal, p.pedersen_mu, E0=p.E0, E_min=p.E_min)

    def forces(self, x_phys: torch.Tensor) -> torch.Tensor:
        """Loads (n_cases, n_dofs): the external ones plus self-weight from ``x_phys``
        (paper 001 §5.1: −g x_e m_e / k on each of the k nodes of cell e, along −y)."""
        grid = self.grid
        F = (
            self.elasticity.forces
            if self.problem.loads
            else torch.zeros(1, grid.n_dofs, dtype=grid.dtype, device=grid.device)
        )
        g = self.problem.self_weight
        if g == 0:
            return F
        k = grid.cells.shape[1]
        per_node = (-g * self.cell_volume / k) * x_phys
        fy = torch.zeros(grid.n_nodes, dtype=grid.dtype, device=grid.device).index_add(
            0, grid.cells.reshape(-1), per_node.repeat_interleave(k)
        )
        zero = torch.zeros_like(fy)
        weight = torch.stack([zero, fy, *[zero] * (grid.dim - 2)], dim=1)
        return F + weight.reshape(1, -1)

    def evaluate(self, x: torch.Tensor) -> dict:
        """Compliance (weighted sum over load cases), per-case compliances and volume fraction
        of the design ``x`` (n_vars,), all differentiable."""
        x_phys, x_stiff = self.physical(x)
        sol = self.elasticity.solve(self.stiffness(x_stiff), forces=self.forces(x_phys))
        per_case = (sol.f * sol.u).sum(dim=(1, 2))
        return {
            "compliance": (self.case_weights * per_case).sum(),
            "cases": per_case,
            "volume": x_phys.sum(),
            "x_phys": x_phys,
        }

    def anchors(self) -> torch.Tensor:
        """Cells with a node that carries a support or a load, (n_cells,) bool."""
        return self.load_nodes[self.grid.cells].any(dim=1)
