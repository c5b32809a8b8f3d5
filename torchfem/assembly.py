"""Sparse assembly on free dofs: the pattern is computed once per mesh and boundary condition,
every call only scatters new element values into it.
"""

from __future__ import annotations

import warnings

import torch

from .linalg.pattern import SparsePattern


class Assembler:
    """Scatter element matrices (n_cells, kd, kd) into the CSR values of K restricted to free dofs.

    Parameters
    ----------
    cell_dofs : (n_cells, kd) global dof indices per cell.
    free : (n_dofs,) bool mask of unconstrained dofs.
    """

    def __init__(self, cell_dofs: torch.Tensor, free: torch.Tensor):
        device = cell_dofs.device
        self.free = free
        self.free_dofs = torch.nonzero(free).reshape(-1)
        n = len(self.free_dofs)
        index = torch.full(free.shape, -1, dtype=torch.long, device=device)
        index[self.free_dofs] = torch.arange(n, device=device)
        block = _block_size(cell_dofs)
        if block > 1:
            crow, cols, rows, slot, keep = _blocked_pattern(cell_dofs, index, block)
        else:
            crow, cols, rows, slot, keep = _scalar_pattern(cell_dofs, index)
        self._all_kept = bool(keep.all())
        self._keep = None if self._all_kept else keep
        self._slot = slot.to(torch.int32) if len(cols) < 2**31 else slot
        self.pattern = SparsePattern(crow, cols, rows, n)
        self._shared = None  # (Ke0, its scale map, calls) for scaled_values

    #: Largest scale map (entries) that :meth:`scaled_values` builds: 16M entries, 256 MiB
    #: (2D grids to ~250k cells, 3D to ~28k hexes); larger meshes keep the scatter.
    SCALE_MAP_ENTRIES = 2**24

    @property
    def n_free(self) -> int:
        return self.pattern.n

    def values(self, element_matrices: torch.Tensor) -> torch.Tensor:
        """CSR values (nnz,) of the reduced matrix from (n_cells, kd, kd) element matrices."""
        src = element_matrices.reshape(-1)
        if not self._all_kept:
            src = src[self._keep]
        out = src.new_zeros(self.pattern.nnz)
        return out.index_add(0, self._slot, src)

    def scaled_values(
        self, Ke0: torch.Tensor, scale: torch.Tensor, *, scale_map: str = "auto"
    ) -> torch.Tensor:
        """CSR values (nnz,) of ``Σ_e scale_e Ke0`` for one element matrix ``Ke0`` (kd, kd)
        shared by every cell (a :class:`~torchfem.Grid`), differentiable in ``scale`` (n_cells,).

        The values are linear in ``scale``, so they can come from a sparse map (nnz, n_cells)
        built once: one sparse mat-vec instead of expanding and scattering n_cells·kd² entries.
        The map costs several scatters to build. ``scale_map`` says when to build it:
        ``"auto"`` from the second call with the same ``Ke0`` (a one-off solve keeps the
        scatter), ``"always"`` from the first (a design loop: every iteration then sums in the
        same order, so a resumed run repeats an uninterrupted one exactly), ``"never"``.
        """
        if scale_map not in ("auto", "always", "never"):
            raise ValueError(f"scale_map must be 'auto', 'always' or 'never', not {scale_map!r}")
        n, kd = scale.shape[0], Ke0.shape[-1]
        entries = n * kd * kd if self._all_kept else int(self._keep.sum())
        if Ke0.requires_grad or entries > self.SCALE_MAP_ENTRIES or scale_map == "never":
            return self.values(Ke0.expand(n, kd, kd) * scale[:, None, None])
        if self._shared is None or self._shared[0] is not Ke0:
            self._shared = (Ke0, None, 0)
        Ke0_, fmap, calls = self._shared
        if fmap is None:
            if calls == 0 and scale_map == "auto":  # a one-off solve does not pay for the map
                self._shared = (Ke0, None, 1)
                return self.values(Ke0.expand(n, kd, kd) * scale[:, None, None])
            fmap = self._scale_map(Ke0, n)
            self._shared = (Ke0, fmap, 2)
        return _ScaledValues.apply(scale, fmap, Ke0, self)

    def _scale_map(self, Ke0: torch.Tensor, n: int) -> torch.Tensor:
        kd2 = Ke0.numel()
        cell = torch.arange(n, device=Ke0.device).repeat_interleave(kd2)
        weight = Ke0.detach().reshape(-1).repeat(n)
        if not self._all_kept:
            cell, weight = cell[self._keep], weight[self._keep]
        # CSR straight from the slots: a cell's entries land in distinct slots, so sorting them
        # by slot (stable: cells ascending within a row) is the whole build
        slot = self._slot
        order = torch.argsort(slot, stable=True)  # int32 slots sort faster than int64
        nnz = self.pattern.nnz
        crow = torch.zeros(nnz + 1, dtype=torch.long, device=Ke0.device)
        crow[1:] = torch.cumsum(torch.bincount(slot, minlength=nnz), 0)
        with warnings.catch_warnings():  # torch flags sparse CSR as beta
            warnings.simplefilter("ignore", UserWarning)
            return torch.sparse_csr_tensor(
                crow, cell[order], weight[order], (nnz, n), check_invariants=False
            )

    def _scatter_back(self, g: torch.Tensor, Ke0: torch.Tensor) -> torch.Tensor:
        """∂/∂scale of ``gᵀ values``: per cell ``Σ_ij g[slot(e,i,j)] Ke0_ij``."""
        full = g[self._slot.long()]
        if not self._all_kept:
            full = g.new_zeros(self._keep.shape[0]).masked_scatter(self._keep, full)
        return full.reshape(-1, Ke0.numel()) @ Ke0.detach().reshape(-1)

    def reduce(self, vector: torch.Tensor) -> torch.Tensor:
        """Restrict full-dof vectors (..., n_dofs) to free dofs (..., n_free)."""
        return vector[..., self.free_dofs]

    def expand(self, reduced: torch.Tensor, fill: torch.Tensor | None = None) -> torch.Tensor:
        """Full-dof vectors (..., n_dofs) from free-dof ones, fixed dofs from ``fill`` or zero."""
        shape = (*reduced.shape[:-1], self.free.shape[0])
        full = reduced.new_zeros(shape) if fill is None else fill.to(reduced).expand(shape).clone()
        return (
            full.index_copy(-1, self.free_dofs, reduced)
            if reduced.dim() == 1
            else full.index_copy(full.dim() - 1, self.free_dofs, reduced)
        )


def _block_size(cell_dofs: torch.Tensor) -> int:
    """Dofs per node if ``cell_dofs`` is node-interleaved (node · d + axis), else 1."""
    m, kd = cell_dofs.shape
    for d in (3, 2):
        if kd % d:
            continue
        blocks = cell_dofs.reshape(m, kd // d, d)
        first = blocks[..., :1]
        ar = torch.arange(d, device=cell_dofs.device)
        if bool((first % d == 0).all()) and bool((blocks == first + ar).all()):
            return d
    return 1


def _scalar_pattern(cell_dofs, index):
    """Pattern from all (row, col) dof pairs of every cell (sorts m · kd² keys)."""
    n = int((index >= 0).sum())
    local = index[cell_dofs]  # (m, kd) reduced dof or -1
    kd = local.shape[1]
    r = local[:, :, None].expand(-1, kd, kd).reshape(-1)
    c = local[:, None, :].expand(-1, kd, kd).reshape(-1)
    keep = (r >= 0) & (c >= 0)
    key = r[keep] * n + c[keep]
    del r, c
    unique, slot = torch.unique(key, return_inverse=True)  # sorted: CSR order
    del key
    rows, cols = unique // n, unique % n
    crow = torch.zeros(n + 1, dtype=torch.long, device=cell_dofs.device)
    crow[1:] = torch.cumsum(torch.bincount(rows, minlength=n), 0)
    return crow, cols, rows, slot, keep


def _blocked_pattern(cell_dofs, index, d):
    """Pattern from node pairs (d² fewer keys to sort than dof pairs), expanded to d × d blocks
    of dofs and restricted to free dofs; element entries map to CSR slots arithmetically."""
    device = cell_dofs.device
    m, kd = cell_dofs.shape
    k = kd // d
    nodes = cell_dofs[:, ::d] // d  # (m, k)
    n_nodes = index.shape[0] // d
    a = nodes[:, :, None].expand(-1, k, k).reshape(-1)
    b = nodes[:, None, :].expand(-1, k, k).reshape(-1)
    pair, pair_slot = torch.unique(a * n_nodes + b, return_inverse=True)
    del b
    prow, pcol = pair // n_nodes, pair % n_nodes
    deg = torch.bincount(prow, minlength=n_nodes)
    nptr = torch.zeros(n_nodes + 1, dtype=torch.long, device=device)
    nptr[1:] = torch.cumsum(deg, 0)
    # full-dof CSR: row i·d + p holds, for each neighbour j (sorted), columns j·d + q
    ar = torch.arange(d, device=device)
    full_rows = (prow[:, None, None] * d + ar[None, :, None]).expand(-1, d, d)
    full_cols = (pcol[:, None, None] * d + ar[None, None, :]).expand(-1, d, d)
    pos = (torch.arange(len(pair), device=device) - nptr[prow])[:, None, None]
    full_slot = (
        d * d * nptr[prow][:, None, None]
        + ar[None, :, None] * (deg[prow][:, None, None] * d)
        + pos * d
        + ar[None, None, :]
    )
    n_full = int(d * d * len(pair))
    rows_f = torch.empty(n_full, dtype=torch.long, device=device)
    cols_f = torch.empty(n_full, dtype=torch.long, device=device)
    rows_f[full_slot.reshape(-1)] = full_rows.reshape(-1)
    cols_f[full_slot.reshape(-1)] = full_cols.reshape(-1)
    keep_f = (index[rows_f] >= 0) & (index[cols_f] >= 0)
    reduced = torch.cumsum(keep_f, 0) - 1  # slot among kept entries, same order
    rows, cols = index[rows_f[keep_f]], index[cols_f[keep_f]]
    n = int((index >= 0).sum())
    crow = torch.zeros(n + 1, dtype=torch.long, device=device)
    crow[1:] = torch.cumsum(torch.bincount(rows, minlength=n), 0)
    # each element entry (a·d + p, b·d + q) -> full slot -> reduced slot
    pr = prow[pair_slot]  # (m·k·k,) row node of each element node pair
    base = (d * d * nptr[pr] + (pair_slot - nptr[pr]) * d).reshape(m, k, 1, k, 1)
    stride = (deg[pr] * d).reshape(m, k, 1, k, 1)
    del pr
    p_ = ar.reshape(1, 1, d, 1, 1)
    q_ = ar.reshape(1, 1, 1, 1, d)
    elem_full = torch.addcmul(base + q_, stride, p_).reshape(-1)
    if bool(keep_f.all()):
        return crow, cols, rows, elem_full, torch.ones(1, dtype=torch.bool, device=device)
    keep = keep_f[elem_full]
    slot = reduced[elem_full[keep]]
    return crow, cols, rows, slot, keep


class _ScaledValues(torch.autograd.Function):
    """values = map @ scale, with the gradient gathered back per cell (no transposed map)."""

    @staticmethod
    def forward(ctx, scale, fmap, Ke0, assembler):
        ctx.Ke0, ctx.assembler = Ke0, assembler
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            return (fmap @ scale.unsqueeze(1)).squeeze(1)

    @staticmethod
    def backward(ctx, g):
        return ctx.assembler._scatter_back(g, ctx.Ke0), None, None, None
