"""Sparse linear algebra with autograd: solves and generalized eigenproblems."""

from .backends import Solver, available_backends, factorize, pcg, register_backend
from .eigen import Eigenpairs, cluster_means, eigenvalue_clusters, eigsh
from .multigrid import GridMultigrid  # registers the 'multigrid' backend
from .pattern import SparsePattern
from .solve import solve

__all__ = [
    "Eigenpairs",
    "GridMultigrid",
    "SparsePattern",
    "Solver",
    "available_backends",
    "cluster_means",
    "eigenvalue_clusters",
    "eigsh",
    "factorize",
    "pcg",
    "register_backend",
    "solve",
]
