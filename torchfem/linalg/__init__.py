"""Sparse linear algebra with autograd: solves and generalized eigenproblems."""

from .backends import Solver, available_backends, factorize, pcg, register_backend
from .eigen import (
    ClusterCutWarning,
    ClusterGradientError,
    Eigenpairs,
    cluster_means,
    eigenvalue_clusters,
    eigsh,
)
from .multigrid import GridMultigrid  # registers the 'multigrid' backend
from .pardiso import PardisoCholesky
from .pattern import SparsePattern
from .solve import solve

__all__ = [
    "ClusterCutWarning",
    "ClusterGradientError",
    "Eigenpairs",
    "GridMultigrid",
    "PardisoCholesky",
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
