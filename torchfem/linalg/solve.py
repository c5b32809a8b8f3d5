"""Differentiable sparse solve ``x = K⁻¹ b`` for symmetric K given by CSR values on a pattern."""

from __future__ import annotations

from typing import NamedTuple

import torch

from .autograd import once_differentiable
from .backends import Solver, SolverDiagnostics, factorize
from .pattern import SparsePattern


class SolveResult(NamedTuple):
    """Result of :func:`solve_ex`: ``x`` (as from :func:`solve`) and the forward solve's
    :class:`~torchfem.linalg.SolverDiagnostics`."""

    x: torch.Tensor
    diagnostics: SolverDiagnostics


class _SparseSolve(torch.autograd.Function):
    """Forward factorizes (or prepares the iterative solver) once; backward solves the adjoint
    K λ = ∂L/∂x with the same solver (K is symmetric) and returns

    ∂L/∂K_ij = −λ_i x_j on the pattern's nonzeros, ∂L/∂b = λ.

    When the adjoint right-hand side equals the forward one (compliance, L = bᵀx), λ = x and no
    second solve is needed. First-order only: the adjoint runs outside autograd.
    """

    @staticmethod
    def forward(ctx, values, b, pattern, backend, context, x0):
        solver = factorize(pattern, values, backend, **context)
        x = solver.solve(b, x0=x0)
        ctx.solver, ctx.pattern = solver, pattern
        ctx.save_for_backward(x, b)
        return x, solver.diagnostics()

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_x, _):
        x, b = ctx.saved_tensors
        pattern: SparsePattern = ctx.pattern
        solver: Solver = ctx.solver
        lam = x if torch.equal(grad_x, b) else solver.solve(grad_x)
        grad_values = grad_b = None
        if ctx.needs_input_grad[0]:
            if x.dim() == 1:
                grad_values = -lam[pattern.row] * x[pattern.col]
            else:
                grad_values = -(lam[pattern.row] * x[pattern.col]).sum(-1)
        if ctx.needs_input_grad[1]:
            grad_b = lam
        return grad_values, grad_b, None, None, None, None


def solve(
    pattern: SparsePattern,
    values: torch.Tensor,
    b: torch.Tensor,
    backend: str = "auto",
    *,
    x0: torch.Tensor | None = None,
    **context,
) -> torch.Tensor:
    """Solve K x = b for a symmetric positive definite sparse K, differentiably.

    Parameters
    ----------
    pattern : CSR structure of K (n × n).
    values : (nnz,) CSR values; K must be symmetric at the evaluation point.
    b : (n,) or (n, k) right-hand sides (k load cases solved together).
    backend : ``"auto"`` or a name from :func:`torchfem.linalg.available_backends`.
    x0 : optional start for iterative backends (``pcg``, ``amg``, ``multigrid``), same shape as
        ``b``, e.g. the previous design iteration's solution; direct backends ignore it. The
        adjoint solve starts from zero.
    context : optional structure for backends (``near_nullspace``, ``multigrid`` …).

    Returns
    -------
    x : same shape as ``b``. Gradients flow to ``values`` and ``b``.
    """
    return solve_ex(pattern, values, b, backend, x0=x0, **context).x


def solve_ex(
    pattern: SparsePattern,
    values: torch.Tensor,
    b: torch.Tensor,
    backend: str = "auto",
    *,
    x0: torch.Tensor | None = None,
    **context,
) -> SolveResult:
    """:func:`solve` that also returns how the solve went (as ``torch.linalg.solve_ex`` does).

    Returns
    -------
    SolveResult
        ``x`` (differentiable, as from :func:`solve`) and ``diagnostics``: the backend that ran
        (``"auto"`` resolved), CG iterations and the final relative residual (None for direct
        backends).

    Examples
    --------
    >>> import torch
    >>> from torchfem.linalg import SparsePattern, solve_ex
    >>> crow, col = torch.tensor([0, 2, 4]), torch.tensor([0, 1, 0, 1])
    >>> pattern = SparsePattern(crow, col, torch.tensor([0, 0, 1, 1]), 2)
    >>> K = torch.tensor([2.0, -1.0, -1.0, 2.0], dtype=torch.float64)
    >>> result = solve_ex(pattern, K, torch.tensor([1.0, 0.0], dtype=torch.float64), "pcg")
    >>> result.x.tolist(), result.diagnostics.iterations, result.diagnostics.residual < 1e-10
    ([0.6666666666666666, 0.3333333333333333], 2, True)
    """
    if b.shape[0] != pattern.n:
        raise ValueError(f"right-hand side has {b.shape[0]} rows, matrix has {pattern.n}")
    if x0 is not None:
        x0 = x0.detach().to(values.dtype)
        if x0.shape != b.shape:
            raise ValueError(f"x0 has shape {tuple(x0.shape)}, b has {tuple(b.shape)}")
    x, diagnostics = _SparseSolve.apply(values, b.to(values.dtype), pattern, backend, context, x0)
    return SolveResult(x, diagnostics)
