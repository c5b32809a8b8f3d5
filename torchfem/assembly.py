"""Sparse assembly on free dofs: the pattern is computed once per mesh and boundary condition,
every call only scatters new element values into it.
"""

from __future__ import annotations

import warnings
from functools import cached_property

import torch

from .errors import TorchFEMError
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
        self.cell_dofs = cell_dofs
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
        self._shared = None  # (Ke, its scale map, calls) for scaled_values

    #: Largest scale map (entries) that :meth:`scaled_values` builds: 16M entries, 256 MiB
    #: (2D grids to ~250k cells, 3D to ~28k hexes); larger meshes keep the scatter.
    SCALE_MAP_ENTRIES = 2**24

    @property
    def n_free(self) -> int:
        return self.pattern.n

    @property
    def n_cells(self) -> int:
        return self.cell_dofs.shape[0]

    def values(self, element_matrices: torch.Tensor) -> torch.Tensor:
        """CSR values (nnz,) of the reduced matrix from (n_cells, kd, kd) element matrices."""
        src = element_matrices.reshape(-1)
        if not self._all_kept:
            src = src[self._keep]
        out = src.new_zeros(self.pattern.nnz)
        return out.index_add(0, self._slot, src)

    def scaled_values(
        self, Ke: torch.Tensor, scale: torch.Tensor, *, scale_map: str = "auto"
    ) -> torch.Tensor:
        """CSR values (nnz,) of ``K(s) = Σ_e s_e K_e``, differentiable in ``scale`` (n_cells,).

        Parameters
        ----------
        Ke : fixed element matrices: (kd, kd) or (1, kd, kd) shared by every cell (a
            :class:`~torchfem.Grid`), or (n_cells, kd, kd), one per cell (any mesh).
        scale : (n_cells,) per-cell factors s.
        scale_map : when to assemble through the linear map of :meth:`scale_map`: ``"auto"``
            from the second call with the same ``Ke`` (a one-off solve keeps the scatter),
            ``"always"`` from the first (a design loop: every iteration then sums in the same
            order, so a resumed run repeats an uninterrupted one exactly), ``"never"``.

        Notes
        -----
        The values are linear in ``s``, so they can come from a sparse map P (nnz, n_cells)
        built once: one sparse mat-vec ``P s`` instead of expanding and scattering
        n_cells·kd² entries. The map is kept for the last ``Ke`` passed (by identity: pass the
        same tensor every call) and its gradient is a gather (:meth:`scale_gradient`). It is
        not built when ``Ke`` requires grad or the map would exceed :attr:`SCALE_MAP_ENTRIES`
        entries; the scatter gives the same values to round-off.

        Examples
        --------
        >>> import torch
        >>> from torchfem import Elasticity, Mesh, Grid
        >>> g = Grid((2, 1))
        >>> mesh = Mesh(g.nodes * torch.tensor([1.0, 2.0], dtype=g.dtype), g.cells, "quad")
        >>> model = Elasticity(mesh).fix(box=([0, 0], [0, 2]))
        >>> Ke, asm = model.element_stiffness(), model.assembler
        >>> s = torch.tensor([1.0, 0.5], dtype=g.dtype)
        >>> v = asm.scaled_values(Ke, s, scale_map="always")
        >>> bool(torch.allclose(v, asm.values(Ke * s[:, None, None])))
        True
        """
        if scale_map not in ("auto", "always", "never"):
            raise TorchFEMError(f"scale_map must be 'auto', 'always' or 'never', not {scale_map!r}")
        Ke = self._check_matrices(Ke)
        n, kd = self.n_cells, Ke.shape[-1]
        if scale.shape != (n,):
            raise TorchFEMError(f"scale must have shape ({n},), got {tuple(scale.shape)}")
        entries = n * kd * kd if self._all_kept else int(self._keep.sum())
        if Ke.requires_grad or entries > self.SCALE_MAP_ENTRIES or scale_map == "never":
            return self.values(Ke.expand(n, kd, kd) * scale[:, None, None])
        if self._shared is None or self._shared[0] is not Ke:
            self._shared = (Ke, None, 0)
        _, fmap, calls = self._shared
        if fmap is None:
            if calls == 0 and scale_map == "auto":  # a one-off solve does not pay for the map
                self._shared = (Ke, None, 1)
                return self.values(Ke.expand(n, kd, kd) * scale[:, None, None])
            fmap = self.scale_map(Ke)
            self._shared = (Ke, fmap, 2)
        return _ScaledValues.apply(scale, fmap, Ke, self)

    def _check_matrices(self, Ke: torch.Tensor) -> torch.Tensor:
        kd = self.cell_dofs.shape[1]
        if Ke.shape not in ((kd, kd), (1, kd, kd), (self.n_cells, kd, kd)):
            raise TorchFEMError(
                f"element matrices must have shape ({kd}, {kd}), (1, {kd}, {kd}) or "
                f"({self.n_cells}, {kd}, {kd}), got {tuple(Ke.shape)}"
            )
        return Ke

    def scale_map(self, Ke: torch.Tensor) -> torch.Tensor:
        """The sparse CSR map P (nnz, n_cells) with ``P @ s`` the values of ``Σ_e s_e K_e``.

        ``Ke`` as in :meth:`scaled_values` (its values are copied, detached). Column ``e`` of P
        holds cell e's entries of ``K_e`` at their CSR slots (fixed dofs dropped); a row sums
        over the cells sharing that slot, in ascending cell order.
        """
        Ke = self._check_matrices(Ke).detach()
        n, kd2 = self.n_cells, Ke.shape[-1] ** 2
        cell = torch.arange(n, device=Ke.device).repeat_interleave(kd2)
        weight = Ke.reshape(-1).repeat(n) if Ke.numel() == kd2 else Ke.reshape(-1)
        if not self._all_kept:
            cell, weight = cell[self._keep], weight[self._keep]
        # CSR straight from the slots: a cell's entries land in distinct slots, so sorting them
        # by slot (stable: cells ascending within a row) is the whole build
        slot = self._slot
        order = torch.argsort(slot, stable=True)  # int32 slots sort faster than int64
        nnz = self.pattern.nnz
        crow = torch.zeros(nnz + 1, dtype=torch.long, device=Ke.device)
        crow[1:] = torch.cumsum(torch.bincount(slot, minlength=nnz), 0)
        with warnings.catch_warnings():  # torch flags sparse CSR as beta
            warnings.simplefilter("ignore", UserWarning)
            return torch.sparse_csr_tensor(
                crow, cell[order], weight[order], (nnz, n), check_invariants=False
            )

    def scale_gradient(self, g: torch.Tensor, Ke: torch.Tensor) -> torch.Tensor:
        """∂(gᵀ v)/∂s (n_cells,) for the values ``v`` of ``Σ_e s_e K_e`` and a gradient ``g``
        (nnz,) on them: per cell ``Σ_ij g[slot(e, i, j)] (K_e)_ij``, a gather (no transposed
        map)."""
        Ke = self._check_matrices(Ke).detach()
        full = g[self._slot.long()]
        if not self._all_kept:
            full = g.new_zeros(self._keep.shape[0]).masked_scatter(self._keep, full)
        full = full.reshape(self.n_cells, -1)
        kd2 = full.shape[1]
        if Ke.numel() == kd2:
            return full @ Ke.reshape(-1)
        return (full * Ke.reshape(self.n_cells, kd2)).sum(1)

    def _scatter_back(self, g: torch.Tensor, Ke: torch.Tensor) -> torch.Tensor:
        return self.scale_gradient(g, Ke)

    def cell_bilinear(self, Ke: torch.Tensor, lam: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """``Σ_k λ_{k,e}ᵀ K_e u_{k,e}`` per cell (n_cells,) for free-dof vectors ``lam``, ``u``
        of shape (n_free,) or (n_free, n_cases); fixed dofs read zero.

        This is ``∂(λᵀ K(s) u)/∂s``, the adjoint gradient of a solve with ``K(s) = Σ_e s_e K_e``
        (minus it, for ``u = K⁻¹ b`` and the adjoint ``λ``), gathered per cell without forming
        the products on the pattern.
        """
        Ke = self._check_matrices(Ke).detach()
        if lam.shape != u.shape or lam.shape[0] != self.n_free:
            raise TorchFEMError(
                f"lam and u must both have {self.n_free} rows (free dofs), "
                f"got {tuple(lam.shape)} and {tuple(u.shape)}"
            )
        local = self._cell_free_dofs
        pad = u.new_zeros(1, *u.shape[1:])
        ue = torch.cat([u, pad])[local]  # (n_cells, kd[, k])
        le = torch.cat([lam, pad])[local]
        if u.dim() == 1:
            ue, le = ue[..., None], le[..., None]
        Ku = (Ke if Ke.dim() == 3 else Ke[None]) @ ue  # (n_cells, kd, k)
        return (le * Ku).sum((1, 2))

    @cached_property
    def _cell_free_dofs(self) -> torch.Tensor:
        """(n_cells, kd) free-dof index of every cell entry, ``n_free`` for a fixed dof."""
        index = torch.full(self.free.shape, self.n_free, dtype=torch.long, device=self.free.device)
        index[self.free_dofs] = torch.arange(self.n_free, device=self.free.device)
        return index[self.cell_dofs]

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
        ctx.assembler = assembler
        ctx.save_for_backward(Ke0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            return torch.mv(fmap, scale)  # the CSR mat-vec kernel, not a sparse-dense matmul

    @staticmethod
    def backward(ctx, g):  # linear torch code: second derivatives through it are exact
        (Ke0,) = ctx.saved_tensors
        return ctx.assembler._scatter_back(g, Ke0), None, None, None
