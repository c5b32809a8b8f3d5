"""The levels of a grid multigrid: the fine operator and its exact Galerkin coarsenings.

A coarse cell's operator is ``Σ_children P_cᵀ K_child P_c`` with the fixed local prolongations
``P_c`` of :func:`~.structured.local_prolongations`; with the free-dof mask ``D`` folded into the
children's matrices this is ``P̃ᵀ K P̃`` for the masked prolongation ``P̃ = D P``. The coarsest
level is factored densely (Cholesky).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch

from ...errors import TorchFEMError, UnderConstrainedError
from .structured import (
    coarse_shape,
    gather,
    group_children,
    local_prolongations,
    parent_child,
    scatter,
)

__all__ = ["GridLevel"]

#: cells (times right-hand sides) per slab of :meth:`GridLevel.apply`
CHUNK_CELLS = 32768


@dataclass
class GridLevel:
    """One level: ``shape`` cells, element matrices either shared (``Ke`` (kd, kd) times
    ``scale`` (n_cells,)) or per cell (``cells`` (n_cells, kd, kd)); ``active`` (*node_shape,
    dim) marks dofs that are not identity rows."""

    shape: tuple[int, ...]
    dim: int
    offsets: list
    active: torch.Tensor
    Ke: torch.Tensor | None = None
    scale: torch.Tensor | None = None
    cells: torch.Tensor | None = None
    diag: torch.Tensor | None = None
    inv_diag: torch.Tensor | None = None
    bounds: tuple[float, float] = (0.0, 0.0)
    factors: tuple[int, ...] | None = None  # coarsening towards the next level
    chol: torch.Tensor | None = None  # coarsest level only
    extra: dict = field(default_factory=dict)

    @property
    def node_shape(self) -> tuple[int, ...]:
        return tuple(n + 1 for n in self.shape)

    @property
    def n_dofs(self) -> int:
        return math.prod(self.node_shape) * self.dim

    def element_apply(self, ue: torch.Tensor, cells: slice = slice(None)) -> torch.Tensor:
        """K_e u_e for the cells ``cells`` (all by default): (m, kd, k) -> (m, kd, k)."""
        if self.cells is not None:
            return torch.bmm(self.cells[cells], ue)
        m, kd, k = ue.shape
        ye = (ue.transpose(1, 2).reshape(m * k, kd) @ self.Ke).reshape(m, k, kd)
        return (ye * self.scale[cells, None, None]).transpose(1, 2)

    def apply(self, u: torch.Tensor) -> torch.Tensor:
        """A u for node arrays (*node_shape, dim, k), identity on inactive dofs.

        On the CPU, cells go in slabs along the first axis of about ``CHUNK_CELLS`` cells, so
        each slab's gathered dofs and element products stay in the cache: on the whole grid
        they are (n_cells, kd, k) temporaries streamed through memory several times per
        product, and a float32 product at 100³ cells took 3× the time per cell of one at
        80×40×40 (125 against 41 ns; docs/performance.md, "Multigrid scaling to 10⁶ cells").
        On a GPU the whole grid is one batch."""
        a = self.active[..., None]
        ua = u * a
        per_slab = math.prod(self.shape[1:]) * u.shape[-1]
        step = max(1, CHUNK_CELLS // per_slab)
        if step >= self.shape[0] or u.device.type != "cpu":
            ue = gather(ua, self.shape, self.offsets)
            y = scatter(self.element_apply(ue), self.shape, self.offsets, self.dim)
            return torch.where(a, y, u)
        y = torch.zeros_like(u)
        cells_per_slab = math.prod(self.shape[1:])
        for i0 in range(0, self.shape[0], step):
            i1 = min(i0 + step, self.shape[0])
            sub = (i1 - i0, *self.shape[1:])
            ue = gather(ua[i0 : i1 + 1], sub, self.offsets)
            ye = self.element_apply(ue, slice(i0 * cells_per_slab, i1 * cells_per_slab))
            scatter(ye, sub, self.offsets, self.dim, out=y[i0 : i1 + 1])
        return torch.where(a, y, u)

    def element_diagonal(self) -> torch.Tensor:
        """Diagonals of the element matrices (n_cells, kd)."""
        if self.cells is not None:
            return torch.diagonal(self.cells, dim1=1, dim2=2)
        return self.scale[:, None] * torch.diagonal(self.Ke)[None, :]

    def to(self, dtype) -> GridLevel:
        conv = {
            k: (getattr(self, k).to(dtype) if getattr(self, k) is not None else None)
            for k in ("Ke", "scale", "cells", "diag", "inv_diag", "chol")
        }
        return GridLevel(
            self.shape,
            self.dim,
            self.offsets,
            self.active,
            bounds=self.bounds,
            factors=self.factors,
            **conv,
        )


def fine_level(shape, offsets, free, *, Ke=None, scale=None, cell_matrices=None) -> GridLevel:
    """The fine level from a shared ``Ke`` with per-cell ``scale``, or from ``cell_matrices``;
    ``free`` (*node_shape, dim) marks the unconstrained dofs. Values are detached."""
    if (Ke is None) == (cell_matrices is None):
        raise TorchFEMError("give Ke with scale, or cell_matrices")
    fine = GridLevel(shape, len(shape), offsets, free)
    if Ke is not None:
        if scale is None:
            raise TorchFEMError("Ke needs a per-cell scale")
        fine.Ke, fine.scale = Ke.detach(), scale.detach().to(Ke.dtype)
    else:
        fine.cells = cell_matrices.detach()
    finish_level(fine)
    return fine


def build_levels(fine: GridLevel, element, dtype, coarse_size: int) -> list[GridLevel]:
    """Coarsen ``fine`` by 2 along every axis with more than one cell until a level has at most
    ``coarse_size`` dofs (or nothing is left to coarsen), and factor the coarsest."""
    levels = [fine]
    while levels[-1].n_dofs > coarse_size:
        factors = tuple(2 if n > 1 else 1 for n in levels[-1].shape)
        if all(f == 1 for f in factors):
            break
        levels[-1].factors = factors
        levels.append(coarsen(levels[-1], factors, element, dtype))
    factor_coarsest(levels[-1], dtype)
    return levels


def finish_level(lvl: GridLevel) -> None:
    """The level's diagonal, and ``active`` narrowed to the dofs whose diagonal is positive
    (the others, fixed or touching only void cells, become identity rows)."""
    de = lvl.element_diagonal()[..., None]  # (m, kd, 1)
    diag = scatter(de, lvl.shape, lvl.offsets, lvl.dim)[..., 0]
    active = lvl.active & (diag > 0)
    lvl.active = active
    lvl.diag = torch.where(active, diag, torch.ones_like(diag))
    lvl.inv_diag = 1.0 / lvl.diag


def coarsen(lvl: GridLevel, factors, element, dtype) -> GridLevel:
    """The Galerkin coarse level ``P̃ᵀ K P̃`` of ``lvl``, element by element."""
    P = local_prolongations(element, factors).to(dtype).to(lvl.active.device)
    nch = P.shape[0]
    kd = P.shape[1]
    mask = gather(lvl.active[..., None].to(dtype), lvl.shape, lvl.offsets)[..., 0]
    if lvl.Ke is not None:
        # shared matrix: Kc = Σ_c s_child(c) Pcᵀ K0 Pc, then fix the cells touching masks
        M = (P.transpose(1, 2) @ lvl.Ke @ P).reshape(nch, kd * kd)
        s = group_children(lvl.scale[:, None], lvl.shape, factors)[..., 0]  # (mc, nch)
        Kc = (s @ M).reshape(-1, kd, kd)
        partial = torch.nonzero((mask < 1).any(1)).reshape(-1)
        if len(partial):
            Dm = mask[partial]
            Kb = lvl.scale[partial, None, None] * (
                Dm[:, :, None] * lvl.Ke * Dm[:, None, :] - lvl.Ke
            )
            parent, child = parent_child(partial, lvl.shape, factors)
            Pb = P[child]
            Kc.index_add_(0, parent, Pb.transpose(1, 2) @ Kb @ Pb)
    else:
        Kc = _galerkin_cells(lvl.cells, mask, lvl.shape, factors, P)
    # symmetrize against round-off so the coarse solves stay symmetric
    Kc = _symmetrized(Kc)
    shape = coarse_shape(lvl.shape, factors)
    coarse_active = torch.ones(*(n + 1 for n in shape), lvl.dim, dtype=torch.bool, device=Kc.device)
    new = GridLevel(shape, lvl.dim, lvl.offsets, coarse_active, cells=Kc)
    finish_level(new)
    return new


def _galerkin_cells(cells, mask, shape, factors, P) -> torch.Tensor:
    """``Σ_c P_cᵀ (D K_child D) P_c`` per coarse cell (n_coarse, kd, kd) from per-cell matrices
    ``cells`` (n_cells, kd, kd) and their free-dof masks ``mask`` (n_cells, kd).

    Slabs of coarse cells along the first axis, each about ``CHUNK_CELLS // 16`` of them: the
    children's matrices of a whole level are (n_coarse, n_children, kd, kd), several of them
    alive at once, which made this the peak of the setup's memory at 10⁶ cells. The sum over
    children is one product with the stacked ``[P_1ᵀ … P_nᵀ]`` (kd, n_children · kd)."""
    nch, kd = P.shape[0], P.shape[1]
    Pt = P.transpose(1, 2).permute(1, 0, 2).reshape(kd, nch * kd)  # [P_1ᵀ … P_nᵀ]
    coarse = coarse_shape(shape, factors)
    fine_per_row = math.prod(shape[1:])
    step = max(1, (CHUNK_CELLS // 16) // math.prod(coarse[1:]))
    out = cells.new_empty(math.prod(coarse), kd, kd)
    per_coarse_row = math.prod(coarse[1:])
    for j0 in range(0, coarse[0], step):
        j1 = min(j0 + step, coarse[0])
        i0, i1 = j0 * factors[0], min(j1 * factors[0], shape[0])
        rows = slice(i0 * fine_per_row, i1 * fine_per_row)
        m = mask[rows]
        Kf = cells[rows] * (m[:, :, None] * m[:, None, :])
        Kch = group_children(Kf, (i1 - i0, *shape[1:]), factors)  # (mc, nch, kd, kd)
        Y = (Kch @ P).reshape(-1, nch * kd, kd)
        out[j0 * per_coarse_row : j1 * per_coarse_row] = Pt @ Y
    return out


def _symmetrized(K: torch.Tensor) -> torch.Tensor:
    """``(K + Kᵀ) / 2`` for (m, kd, kd), in place, in chunks (no second full-size copy)."""
    step = max(1, CHUNK_CELLS // 8)
    for i in range(0, K.shape[0], step):
        blk = K[i : i + step]
        blk.copy_(0.5 * (blk + blk.transpose(1, 2)))
    return K


def factor_coarsest(lvl: GridLevel, dtype) -> None:
    """Assemble the level densely (identity rows on inactive dofs) and store its Cholesky
    factor in ``lvl.chol``; raises UnderConstrainedError if it is not positive definite."""
    n = lvl.n_dofs
    ids = torch.arange(n, device=lvl.active.device).reshape(*lvl.node_shape, lvl.dim, 1)
    dofs = gather(ids, lvl.shape, lvl.offsets)[..., 0]  # (m, kd)
    Ke = lvl.cells if lvl.cells is not None else lvl.scale[:, None, None] * lvl.Ke
    mask = gather(lvl.active[..., None], lvl.shape, lvl.offsets)[..., 0]
    Ke = Ke * (mask[:, :, None] & mask[:, None, :])
    A = Ke.new_zeros(n, n)
    kd = dofs.shape[1]
    A.index_put_(
        (
            dofs[:, :, None].expand(-1, -1, kd).reshape(-1),
            dofs[:, None, :].expand(-1, kd, -1).reshape(-1),
        ),
        Ke.reshape(-1),
        accumulate=True,
    )
    inactive = ~lvl.active.reshape(-1)
    A[inactive, inactive] = 1.0
    L, err = torch.linalg.cholesky_ex(A.double())
    if int(err) != 0:
        raise UnderConstrainedError(
            "multigrid: the coarsest operator is not positive definite; the structure may "
            "be under-constrained"
        )
    lvl.chol = L.to(dtype)
