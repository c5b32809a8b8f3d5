"""Backward passes that are differentiable once only.

A backward that runs NumPy, SciPy or MKL (a sparse factorization, ARPACK), or whose torch graph
does not describe its own derivative (a multigrid hierarchy built from detached values, a
heuristic sensitivity filter), gives wrong second derivatives if autograd is allowed to record
it. :func:`once_differentiable` runs such a backward without recording and, when the caller
asked for a graph of the gradient (``create_graph=True``, as ``torch.autograd.functional.hessian``
does), makes every gradient it returns raise on the next differentiation.

It is stricter than :func:`torch.autograd.function.once_differentiable`, whose guard hangs on
fresh leaves: ``torch.autograd.grad(g, x)`` and ``torch.autograd.functional.hessian`` never reach
it, so ``hessian(c + r, s)`` of a compliance c plus a regularizer r silently returns the Hessian
of r alone. It also guards when the incoming gradient is constant (the load ``f`` of ``fᵀu``).
"""

from __future__ import annotations

import functools

import torch

__all__ = ["once_differentiable"]


class _NoSecondOrder(torch.autograd.Function):
    """Identity on the gradients of a once-differentiable backward, joined in the graph to that
    backward's saved tensors and incoming gradients (its ``anchors``), so that any later
    differentiation towards the original inputs runs this node, which raises."""

    @staticmethod
    def forward(ctx, name: str, n_grads: int, *tensors):
        ctx.name = name
        return tuple(g.view_as(g) for g in tensors[:n_grads])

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
    That node hangs on the Function's saved tensors (its inputs and outputs, saved with
    ``ctx.save_for_backward``) and on the incoming gradients, so it lies on every path from the
    gradient back to the inputs and ``torch.autograd.grad(g, x)`` runs it too (torch's own
    decorator attaches fresh leaves, which ``autograd.grad`` never reaches).

    Examples
    --------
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
        anchors = [
            t
            for t in (*ctx.saved_tensors, *grad_outputs)
            if isinstance(t, torch.Tensor) and t.requires_grad
        ]
        if not anchors:  # nothing upstream needs a gradient: no second derivative to refuse
            return grads
        single = not isinstance(grads, tuple)
        items = list((grads,) if single else grads)
        slots = [i for i, g in enumerate(items) if isinstance(g, torch.Tensor)]
        guarded = _NoSecondOrder.apply(name, len(slots), *(items[i] for i in slots), *anchors)
        for i, g in zip(slots, guarded, strict=True):
            items[i] = g
        return items[0] if single else tuple(items)

    return wrapper
