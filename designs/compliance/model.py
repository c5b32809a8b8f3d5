"""The design domain of a compliance :class:`Problem`: its grid, supports and loads (boxes or
masks), passive regions, symmetry, interpolation, filters, self-weight and volume bounds, built
into one :class:`designs.domain.DesignDomain`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from torchfem import Elasticity, Grid, Isotropic
from torchfem.errors import TorchFEMError
from torchfem.filters import Heaviside

from ..domain import DesignDomain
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


def _elasticity(p: Problem, grid: Grid, backend: str) -> Elasticity:
    """The FE model (material E = 1: the interpolation scales it) with supports and loads."""
    el = Elasticity(grid, Isotropic(E=1.0, nu=p.nu), backend=backend)
    for s in p.supports:
        el.fix(_nodes(s, grid, "supports"), dofs=s.dofs)
    for ld in p.loads:
        sel = _nodes(ld, grid, "loads")
        f = torch.as_tensor(ld.force, dtype=grid.dtype, device=grid.device)
        el.add_force(sel, force=f / len(sel) if ld.total else f, case=ld.case)
    return el


def _fixed(p: Problem, grid: Grid) -> torch.Tensor:
    """Density of every cell of a passive region (a later region wins), NaN elsewhere."""
    fixed = torch.full((grid.n_cells,), float("nan"), dtype=grid.dtype, device=grid.device)
    for region in p.passive:
        fixed[_cells(region, grid)] = float(region.value)
    return fixed


class ComplianceModel(DesignDomain):
    """The design domain of a compliance problem (see :class:`designs.domain.DesignDomain`
    for the functions of a design).

    Parameters
    ----------
    problem : the problem.
    device, dtype : where the tensors live (float64 by default).
    backend : linear solver backend for :meth:`torchfem.Elasticity.solve`.

    Attributes
    ----------
    problem, grid : the problem and its grid (``mesh``).
    n_cases : load cases.
    """

    def __init__(self, problem: Problem, *, device=None, dtype=torch.float64, backend="auto"):
        p = problem
        grid = Grid(p.shape, cell_size=p.cell_size, dtype=dtype, device=device)
        projection = (
            Heaviside(1.0, beta_max=p.beta_max, every=p.beta_every) if p.heaviside else None
        )
        super().__init__(
            _elasticity(p, grid, backend),
            fixed=_fixed(p, grid),
            symmetry=p.symmetry,
            interpolation=p.interpolation,
            penal=p.penal,
            E0=p.E0,
            E_min=p.E_min,
            ramp_q=p.ramp_q,
            pedersen_mu=p.pedersen_mu,
            filter=p.filter,
            rmin=p.rmin,
            projection=projection,
            self_weight=p.self_weight,
            volfrac=p.volfrac,
            vmin=p.vmin,
            case_weights=p.case_weights,
        )
        self.problem = p
        self.grid = grid
        self.n_cases = len(self.external)
