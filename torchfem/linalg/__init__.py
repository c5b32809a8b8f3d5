"""Sparse linear algebra with autograd: solves and generalized eigenproblems."""

from .backends import (
    Solver,
    SolverDiagnostics,
    available_backends,
    factorize,
    pcg,
    register_backend,
)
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
from .solve import SolveResult, solve, solve_ex

__all__ = [
    "ClusterCutWarning",
    "ClusterGradientError",
    "Eigenpairs",
    "GridMultigrid",
    "PardisoCholesky",
    "SparsePattern",
    "SolveResult",
    "Solver",
    "SolverDiagnostics",
    "available_backends",
    "cluster_means",
    "eigenvalue_clusters",
    "eigsh",
    "factorize",
    "pcg",
    "register_backend",
    "solve",
    "solve_ex",
]
