"""Backward passes that are differentiable once only.

A backward that runs NumPy, SciPy or MKL (a sparse factorization, ARPACK), or whose torch graph
does not describe its own derivative (a multigrid hierarchy built from detached values, a
heuristic sensitivity filter), gives wrong second derivatives if autograd is allowed to record
it. :func:`once_differentiable` runs such a backward without recording and, when the caller
asked for a graph of the gradient (``create_graph=True``, as ``torch.autograd.functional.hessian``
does), makes every gradient it returns raise on the next differentiation.

It is stricter than :func:`torch.autograd.function.once_differentiable`, which guards the
gradients only when an incoming gradient requires grad: for a compliance ``fᵀu`` the incoming
gradient is the constant ``f``, and torch's version would let ``hessian(c + r, s)`` silently
return the Hessian of ``r`` alone.
"""

from __future__ import annotations

import functools

import torch

__all__ = ["once_differentiable"]


class _NoSecondOrder(torch.autograd.Function):
    """Identity on the gradients of a once-differentiable backward; raises if differentiated."""

    @staticmethod
    def forward(ctx, name: str, *grads):
        ctx.name = name
        return tuple(g.view_as(g) for g in grads)

    @staticmethod
    def backward(ctx, *_):
        raise RuntimeError(
            f"{ctx.name} is differentiable once only: its backward is not recorded, so second "
            "derivatives (create_graph=True, torch.autograd.functional.hessian) are not "
            "available through it"
        )


def once_differentiable(backward):
    """Decorator for the ``backward`` staticmethod of a :class:`torch.autograd.Function`.

    The backward runs under :func:`torch.no_grad`; with ``create_graph=True`` its tensor results
    are routed through a node that raises :class:`RuntimeError` when they are differentiated.

    Example
    -------
    >>> import torch
    >>> class Cube(torch.autograd.Function):
    ...     @staticmethod
    ...     def forward(ctx, x):
    ...         ctx.save_for_backward(x)
    ...         return x**3
    ...     @staticmethod
    ...     @once_differentiable
    ...     def backward(ctx, g):
    ...         (x,) = ctx.saved_tensors
    ...         return 3 * x**2 * g
    >>> x = torch.tensor(2.0, requires_grad=True)
    >>> (g,) = torch.autograd.grad(Cube.apply(x), x, create_graph=True)
    >>> float(g.detach())
    12.0
    >>> try:
    ...     g.backward()
    ... except RuntimeError as e:
    ...     print(str(e).split(":")[0])
    Cube is differentiable once only
    """
    name = backward.__qualname__.removesuffix(".backward")

    @functools.wraps(backward)
    def wrapper(ctx, *grad_outputs):
        with torch.no_grad():
            grads = backward(ctx, *grad_outputs)
        if not torch.is_grad_enabled():  # backward runs with grad mode on iff create_graph=True
            return grads
        single = not isinstance(grads, tuple)
        items = list((grads,) if single else grads)
        slots = [i for i, g in enumerate(items) if isinstance(g, torch.Tensor)]
        if slots:
            leaves = [items[i].detach().requires_grad_() for i in slots]
            for i, g in zip(slots, _NoSecondOrder.apply(name, *leaves), strict=True):
                items[i] = g
        return items[0] if single else tuple(items)

    return wrapper
