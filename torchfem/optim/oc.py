"""Optimality criteria (OC) update for one volume-type constraint, as in top88/top3d."""

from __future__ import annotations

import torch

from ..errors import TorchFEMError
from ._base import ConstrainedOptimizer


def oc_update(x, dc, g, dv, lower, upper, move, *, l1=0.0, l2=1e9, tol=1e-3):
    """One OC step (Andreassen et al. 2011, top88 lines 63–70).

    Bisection on the Lagrange multiplier ``lmid`` of the constraint until
    ``(l2 − l1) / (l1 + l2) <= tol``, with the heuristic fixed-point update
    ``x_new = clamp(x sqrt(−dc / dv / lmid), max(lower, x − move), min(upper, x + move))``.

    The constraint is taken as linear, ``g(x_new) = g + dvᵀ (x_new − x)``: exact for a volume
    constraint, also through a density filter (top88 evaluates ``sum(H x_new / Hs)``, the same
    number to round-off). Positive ``dc`` (possible with self-weight) is treated as zero.

    Parameters
    ----------
    x, dc, dv, lower, upper, move : (n,) tensors; ``dv > 0``.
    g : constraint value at ``x`` (scalar, g <= 0 feasible).

    Returns
    -------
    x_new : (n,), and the final multiplier ``lmid`` (float).
    """
    if not bool((dv > 0).all()):
        raise TorchFEMError("OC needs a constraint whose gradient is positive in every variable")
    ratio = torch.clamp(-dc, min=0) / dv
    if not bool((ratio > 0).any()):
        raise TorchFEMError(
            "OC found no descent direction: the objective's gradient is zero or positive in "
            "every variable (an interpolation that underflows, e.g. a huge penalization, does "
            "this)"
        )
    lo = torch.maximum(lower, x - move)
    hi = torch.minimum(upper, x + move)
    g0 = float(g) - float(dv @ x)
    lmid = 0.5 * (l1 + l2)
    # written without a division: when every step is bound by the move limit the constraint
    # decides nothing and the bracket shrinks to 0, where the relative gap is undefined
    while l2 - l1 > tol * (l1 + l2) and l2 > _TINY:
        lmid = 0.5 * (l2 + l1)
        xnew = torch.maximum(lo, torch.minimum(hi, x * torch.sqrt(ratio / lmid)))
        if g0 + float(dv @ xnew) > 0:
            l1 = lmid
        else:
            l2 = lmid
    return xnew, lmid


_TINY = 1e-300  # a multiplier below this moves no variable that the move limit lets move


class OC(ConstrainedOptimizer):
    """Optimality criteria optimizer for ``min f(x)`` s.t. one constraint ``g(x) <= 0``.

    Parameters
    ----------
    params : tensors or param groups; groups may set ``lower``, ``upper`` (scalars or tensors of
        the parameter's shape) and ``move``.
    lower, upper : bounds (default 0 and 1).
    move : move limit per step (top88: 0.2).
    l1, l2, tol : bisection bracket and relative tolerance (top88: 0, 1e9, 1e-3).

    Notes
    -----
    ``step(closure)``: the closure returns ``(objective, constraint)`` as tensors computed from
    the parameters; both are differentiated by autograd. The step returns the objective at the
    point it started from; ``last`` holds ``change`` (max |Δx|) and ``multiplier``.

    Examples
    --------
    >>> x = torch.full((4,), 0.5, dtype=torch.float64, requires_grad=True)
    >>> w = torch.tensor([1.0, 2.0, 3.0, 4.0], dtype=torch.float64)
    >>> opt = OC([x], lower=0.01, upper=1.0, move=0.2)
    >>> for _ in range(50):
    ...     _ = opt.step(lambda: ((w / x).sum(), x.sum() - 2.0))
    >>> round(float(x.detach().sum()), 3)
    2.0
    """

    def __init__(self, params, lower=0.0, upper=1.0, move=0.2, *, l1=0.0, l2=1e9, tol=1e-3):
        if move <= 0:
            raise TorchFEMError(f"move must be positive, got {move}")
        super().__init__(params, dict(lower=lower, upper=upper, move=move))
        self.l1, self.l2, self.tol = float(l1), float(l2), float(tol)
        self.last: dict = {}

    @torch.no_grad()
    def step(self, closure):
        if closure is None:
            raise TorchFEMError("OC.step needs a closure returning (objective, constraint)")
        f0, g, df0, dg = self._evaluate(closure)
        if g.numel() != 1:
            raise TorchFEMError(f"OC handles exactly one constraint, got {g.numel()} (use MMA)")
        x = self._flat()
        lo, hi = self._group_vector("lower"), self._group_vector("upper")
        xnew, lmid = oc_update(
            x,
            df0,
            g[0],
            dg[0],
            lo,
            hi,
            self._group_vector("move"),
            l1=self.l1,
            l2=self.l2,
            tol=self.tol,
        )
        self._set(xnew)
        steps = [self.state[p].get("step", 0) for p in self._params()]
        self._store(step=max(steps) + 1)
        self.last = {
            "change": float((xnew - x).abs().max()),
            "multiplier": lmid,
            "constraints": g,
        }
        return f0
