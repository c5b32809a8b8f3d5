"""Sparse linear algebra with autograd: solves and generalized eigenproblems."""

from .backends import (
    Solver,
    SolverDiagnostics,
    available_backends,
    backend_names,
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
from .memory import MemoryEstimate, available_memory, estimate_memory
from .multigrid import GridMultigrid  # registers the 'multigrid' backend
from .pardiso import PardisoCholesky
from .pattern import SparsePattern
from .solve import SolveResult, solve, solve_ex

__all__ = [
    "ClusterCutWarning",
    "ClusterGradientError",
    "Eigenpairs",
    "GridMultigrid",
    "MemoryEstimate",
    "PardisoCholesky",
    "SparsePattern",
    "SolveResult",
    "Solver",
    "SolverDiagnostics",
    "available_backends",
    "available_memory",
    "backend_names",
    "cluster_means",
    "eigenvalue_clusters",
    "eigsh",
    "estimate_memory",
    "factorize",
    "pcg",
    "register_backend",
    "solve",
    "solve_ex",
]
