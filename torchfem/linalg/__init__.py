"""Sparse linear algebra with autograd: solves and generalized eigenproblems."""

from .backends import Solver, available_backends, factorize, pcg, register_backend
from .pattern import SparsePattern
from .solve import solve

__all__ = [
    "SparsePattern",
    "Solver",
    "available_backends",
    "factorize",
    "pcg",
    "register_backend",
    "solve",
]
