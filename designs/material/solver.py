"""A PARDISO backend that keeps the symbolic analysis (fill-reducing ordering) of a sparsity
pattern and redoes only the numeric factorization when the values change.

Material design factorizes K(E) = Σ_e E_e K_e hundreds of times on one pattern; METIS ordering is
~40 % of a 40k-dof factorization, and it depends on the pattern only. Registered with
:func:`torchfem.linalg.register_backend` as ``"pardiso-reuse"``.
"""

from __future__ import annotations

import weakref

import numpy as np
import scipy.sparse as sp
import torch

from torchfem.errors import UnderConstrainedError
from torchfem.linalg import register_backend
from torchfem.linalg.backends import Solver

NAME = "pardiso-reuse"

# one PARDISO handle per pattern; the pattern object owns the entry's lifetime
_HANDLES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


class _Handle:
    """A PARDISO instance analysed once for one pattern. ``generation`` counts numeric
    factorizations, so a :class:`Solver` whose factor was replaced refactors before solving."""

    def __init__(self):
        from pypardiso import PyPardisoSolver

        from torchfem.linalg.backends import _locate_mkl

        _locate_mkl()
        self.ps = PyPardisoSolver(mtype=2)
        self.ps.set_iparm(1, 1)
        self.ps.set_iparm(2, 3)  # parallel nested dissection (METIS)
        self.analysed = False
        self.generation = 0
        self.factorizations = 0
        weakref.finalize(self, self.ps.free_memory, True)

    def _call(self, phase: int, A, b):
        self.ps.set_phase(phase)
        return self.ps._call_pardiso(A, b)

    def factor(self, A) -> int:
        zero = np.zeros((A.shape[0], 1))
        try:
            if not self.analysed:
                self._call(11, A, zero)
                self.analysed = True
            self._call(22, A, zero)
        except Exception as exc:  # pypardiso raises on non-positive pivots
            raise UnderConstrainedError(f"PARDISO factorization failed: {exc}") from None
        self.generation += 1
        self.factorizations += 1
        return self.generation

    def solve(self, A, b: np.ndarray, generation: int) -> np.ndarray:
        if generation != self.generation:  # another matrix was factored meanwhile
            self.factor(A)
            generation = self.generation
        return self._call(33, A, np.asfortranarray(b))


def factorization_count(pattern) -> int:
    """How many numeric factorizations this backend did on ``pattern``."""
    h = _HANDLES.get(pattern)
    return 0 if h is None else h.factorizations


@register_backend(NAME, requires="pypardiso")
def _pardiso_reuse(pattern, values, **context) -> Solver:
    handle = _HANDLES.get(pattern)
    if handle is None:
        handle = _HANDLES[pattern] = _Handle()
    A = sp.triu(pattern.scipy(values), format="csr")
    A.sort_indices()
    state = {"generation": handle.factor(A)}

    def apply(b: torch.Tensor) -> torch.Tensor:
        bn = b.detach().cpu().double().numpy()
        x = handle.solve(A, bn.reshape(bn.shape[0], -1), state["generation"])
        state["generation"] = handle.generation
        x = torch.from_numpy(np.ascontiguousarray(x)).to(dtype=b.dtype, device=b.device)
        return x.reshape(b.shape)

    return Solver(apply, NAME)
