"""Sparse assembly on free dofs: the pattern is computed once per mesh and boundary condition,
every call only scatters new element values into it.
"""

from __future__ import annotations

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
        local = index[cell_dofs]  # (m, kd) reduced dof or -1
        kd = local.shape[1]
        r = local[:, :, None].expand(-1, kd, kd).reshape(-1)
        c = local[:, None, :].expand(-1, kd, kd).reshape(-1)
        keep = (r >= 0) & (c >= 0)
        self._all_kept = bool(keep.all())
        self._keep = None if self._all_kept else keep
        key = r[keep] * n + c[keep]
        unique, slot = torch.unique(key, return_inverse=True)  # sorted: CSR order
        del key
        rows, cols = unique // n, unique % n
        crow = torch.zeros(n + 1, dtype=torch.long, device=device)
        crow[1:] = torch.cumsum(torch.bincount(rows, minlength=n), 0)
        small = len(unique) < 2**31
        self._slot = slot.to(torch.int32) if small else slot
        self.pattern = SparsePattern(crow, cols, rows, n)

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
