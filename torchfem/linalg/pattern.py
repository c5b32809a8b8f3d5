"""CSR sparsity pattern of a square matrix, shared by assembly and the solver backends."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import torch


@dataclass(frozen=True, eq=False)
class SparsePattern:
    """Structure of an n × n CSR matrix: ``crow`` (n+1,), ``col`` (nnz,), ``row`` (nnz,)."""

    crow: torch.Tensor
    col: torch.Tensor
    row: torch.Tensor
    n: int

    @property
    def nnz(self) -> int:
        return len(self.col)

    def torch(self, values: torch.Tensor) -> torch.Tensor:
        """A torch sparse CSR tensor with these values (works on CPU and CUDA)."""
        with warnings.catch_warnings():  # "CSR support is in beta": we rely only on A @ x
            warnings.simplefilter("ignore", UserWarning)
            return torch.sparse_csr_tensor(
                self.crow, self.col, values, (self.n, self.n), check_invariants=False
            )

    def scipy(self, values: torch.Tensor):
        """A scipy.sparse CSR matrix (CPU, float64) with these values."""
        import scipy.sparse as sp

        return sp.csr_matrix(
            (values.detach().cpu().double().numpy(), self._col_np, self._crow_np),
            shape=(self.n, self.n),
        )

    def diagonal(self, values: torch.Tensor) -> torch.Tensor:
        """The matrix diagonal (n,)."""
        return values[self.diagonal_slots]

    @cached_property
    def diagonal_slots(self) -> torch.Tensor:
        pos = torch.nonzero(self.row == self.col).reshape(-1)
        if len(pos) != self.n:
            raise ValueError("pattern has structurally zero diagonal entries")
        return pos

    @cached_property
    def upper_triangle(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The upper triangle (diagonal included) as numpy CSR ``(indptr, indices, slots)``:
        ``indptr`` (n + 1,) and ``indices`` (nnz_upper,) with sorted columns per row, and
        ``slots`` (nnz_upper,) the position of each of its entries among this pattern's values,
        so that ``values[slots]`` are the upper triangle's values. Symmetric solvers that read
        one triangle (PARDISO, CHOLMOD) take these."""
        row = self.row.cpu().numpy()
        col = self.col.cpu().numpy()
        keep = col >= row
        # the columns of a CSR row are sorted; sort anyway (stably) so any valid pattern works
        order = np.lexsort((col[keep], row[keep]))
        slots = np.nonzero(keep)[0][order]
        indptr = np.zeros(self.n + 1, dtype=np.int64)
        indptr[1:] = np.cumsum(np.bincount(row[keep], minlength=self.n))
        return indptr, col[slots], slots

    @cached_property
    def _crow_np(self) -> np.ndarray:
        return self.crow.cpu().numpy().astype(np.int32 if self.nnz < 2**31 else np.int64)

    @cached_property
    def _col_np(self) -> np.ndarray:
        return self.col.cpu().numpy().astype(np.int32 if self.nnz < 2**31 else np.int64)
