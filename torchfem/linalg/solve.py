"""Differentiable sparse solve ``x = K⁻¹ b`` for symmetric K given by CSR values on a pattern."""

from __future__ import annotations

import torch

from .backends import Solver, factorize
from .pattern import SparsePattern


class _SparseSolve(torch.autograd.Function):
    """Forward factorizes (or prepares the iterative solver) once; backward solves the adjoint
    K λ = ∂L/∂x with the same solver (K is symmetric) and returns

    ∂L/∂K_ij = −λ_i x_j on the pattern's nonzeros, ∂L/∂b = λ.

    When the adjoint right-hand side equals the forward one (compliance, L = bᵀx), λ = x and no
    second solve is needed.
    """

    @staticmethod
    def forward(ctx, values, b, pattern, backend, context, x0):
        solver = factorize(pattern, values, backend, **context)
        x = solver.solve(b, x0=x0)
        ctx.solver, ctx.pattern = solver, pattern
        ctx.save_for_backward(x, b)
        return x

    @staticmethod
    def backward(ctx, grad_x):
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
    if b.shape[0] != pattern.n:
        raise ValueError(f"right-hand side has {b.shape[0]} rows, matrix has {pattern.n}")
    if x0 is not None:
        x0 = x0.detach().to(values.dtype)
        if x0.shape != b.shape:
            raise ValueError(f"x0 has shape {tuple(x0.shape)}, b has {tuple(b.shape)}")
    return _SparseSolve.apply(values, b.to(values.dtype), pattern, backend, context, x0)
