"""The method of moving asymptotes (Svanberg 1987) as a ``torch.optim`` optimizer, and the parts
it shares with GCMMA (:mod:`torchfem.optim.gcmma`): asymptotes, the convex separable
approximation, move limits, state, and the KKT residual.

MMA solves ``min f0(x)`` s.t. ``g_i(x) <= 0`` (i = 1..m), ``lower <= x <= upper``, through
Svanberg's standard form with artificial variables ``y`` (cost ``c y + d y² / 2``) and ``z``
(cost ``a0 z``, with ``a = 0``), so an infeasible start still has a feasible subproblem. Each
step builds the approximation around ``x`` and solves it with
:func:`~torchfem.optim.subproblem.subsolv`. The formulas follow Svanberg's MATLAB
``mmasub``/``asymp``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..errors import TorchFEMError
from ._base import ConstrainedOptimizer
from .subproblem import subsolv

__all__ = ["MMA", "kkt_residual"]


def _asymptotes(k, x, xold1, xold2, low, upp, xmin, xmax, asyinit, asyincr, asydecr):
    """Svanberg's asymptote update (``mmasub`` / ``asymp``); ``k`` counts steps from 1."""
    span = torch.clamp(xmax - xmin, min=1e-5)
    if k <= 2 or low is None:
        return x - asyinit * span, x + asyinit * span
    zzz = (x - xold1) * (xold1 - xold2)
    factor = torch.ones_like(x)
    factor = torch.where(zzz > 0, asyincr, factor)
    factor = torch.where(zzz < 0, asydecr, factor)
    low = x - factor * (xold1 - low)
    upp = x + factor * (upp - xold1)
    low = torch.minimum(torch.maximum(low, x - 10 * span), x - 0.01 * span)
    upp = torch.maximum(torch.minimum(upp, x + 10 * span), x + 0.01 * span)
    return low, upp


def _approximation(x, low, upp, xmin, xmax, df0, dg, raa0, raa):
    """p0, q0 (n,) and P, Q (m, n) of the convex separable approximation."""
    span_inv = 1 / torch.clamp(xmax - xmin, min=1e-5)
    ux2, xl2 = (upp - x) ** 2, (x - low) ** 2
    p0, q0 = torch.clamp(df0, min=0), torch.clamp(-df0, min=0)
    pq0 = 0.001 * (p0 + q0) + raa0 * span_inv
    p0, q0 = (p0 + pq0) * ux2, (q0 + pq0) * xl2
    P, Q = torch.clamp(dg, min=0), torch.clamp(-dg, min=0)
    PQ = 0.001 * (P + Q) + raa[:, None] * span_inv
    P, Q = (P + PQ) * ux2, (Q + PQ) * xl2
    return p0, q0, P, Q


def kkt_residual(x, lower, upper, df0, g, dg, lam):
    """Norm of the KKT residual of ``min f0 s.t. g <= 0, lower <= x <= upper`` at ``x`` with
    constraint multipliers ``lam`` (m,): projected stationarity of the Lagrangian, complementarity
    ``lam_i g_i``, primal feasibility ``max(0, g)`` and dual feasibility ``max(0, −lam)``.
    """
    grad = df0 + dg.T @ lam
    proj = torch.clamp(x - grad, min=lower, max=upper) - x  # zero iff bound-constrained stationary
    parts = [proj, lam * g, torch.clamp(g, min=0), torch.clamp(-lam, min=0)]
    return float(torch.linalg.vector_norm(torch.cat(parts)))


@dataclass
class _Start:
    """Where an outer step starts: the point ``x`` (n,) and its bounds, the objective ``f0``,
    constraints ``g`` (m,) and their gradients there, the step count ``k`` (from 1), the
    previous point ``xold1``, this step's asymptotes and the subproblem's bounds [alfa, beta]."""

    x: torch.Tensor
    xmin: torch.Tensor
    xmax: torch.Tensor
    f0: torch.Tensor
    g: torch.Tensor
    df0: torch.Tensor
    dg: torch.Tensor
    k: int
    xold1: torch.Tensor
    low: torch.Tensor
    upp: torch.Tensor
    alfa: torch.Tensor
    beta: torch.Tensor


class _MMABase(ConstrainedOptimizer):
    """What MMA and GCMMA share: the hyperparameters of the asymptotes and of Svanberg's
    standard form, the optimizer state, and the start and end of an outer step."""

    def __init__(
        self,
        params,
        lower,
        upper,
        move,
        *,
        asyinit=0.5,
        asyincr=1.2,
        asydecr=0.7,
        albefa=0.1,
        a0=1.0,
        a=0.0,
        c=1000.0,
        d=1.0,
        epsimin=1e-7,
    ):
        if not 0 < move:
            raise TorchFEMError(f"move must be positive, got {move}")
        defaults = dict(
            lower=lower, upper=upper, move=move, asyinit=asyinit, asyincr=asyincr, asydecr=asydecr
        )
        super().__init__(params, defaults)
        self.albefa = albefa
        self.a0, self.a, self.c, self.d = a0, a, c, d
        self.epsimin = epsimin
        self.last: dict = {}

    def _move_limits(self, x, low, upp, xmin, xmax, move):
        """The subproblem's bounds [alfa, beta]: inside the asymptotes by ``albefa``, within the
        move limit (a fraction of the variable range) and the variable bounds."""
        span = xmax - xmin
        alfa = torch.maximum(torch.maximum(low + self.albefa * (x - low), x - move * span), xmin)
        beta = torch.minimum(torch.minimum(upp - self.albefa * (upp - x), x + move * span), xmax)
        return alfa, beta

    def _constants(self, m, like):
        def vec(v):
            return torch.as_tensor(v, dtype=like.dtype, device=like.device).expand(m).clone()

        return float(self.a0), vec(self.a), vec(self.c), vec(self.d)

    def _history(self, x):
        k = max([self.state[p].get("step", 0) for p in self._params()]) + 1
        xold1, xold2 = self._state_vector("xold1"), self._state_vector("xold2")
        low, upp = self._state_vector("low"), self._state_vector("upp")
        if xold1 is None:
            xold1 = xold2 = x
        return k, xold1, xold2, low, upp

    def _lam0(self, m):
        """The previous step's multipliers as the start of this step's dual iteration (a
        warm start: the subproblems of consecutive steps differ little)."""
        lam = self.state[self._params()[0]].get("multipliers")
        return lam if isinstance(lam, torch.Tensor) and lam.shape == (m,) else None

    def _hyper(self):
        return {k: self._group_vector(k) for k in ("move", "asyinit", "asyincr", "asydecr")}

    def _start(self, closure) -> _Start:
        """Evaluate ``closure`` with gradients at the current point and place this step's
        asymptotes and move limits."""
        f0, g, df0, dg = self._evaluate(closure)
        x = self._flat()
        xmin, xmax = self._bounds()
        h = self._hyper()
        k, xold1, xold2, low, upp = self._history(x)
        low, upp = _asymptotes(
            k, x, xold1, xold2, low, upp, xmin, xmax, h["asyinit"], h["asyincr"], h["asydecr"]
        )
        alfa, beta = self._move_limits(x, low, upp, xmin, xmax, h["move"])
        return _Start(x, xmin, xmax, f0, g, df0, dg, k, xold1, low, upp, alfa, beta)

    def _record(self, s: _Start, xnew, lam, **extra):
        """Move to ``xnew``, store the state the next step needs and fill :attr:`last`."""
        self._set(xnew)
        self._store(
            xold1=s.x, xold2=s.xold1, low=s.low, upp=s.upp, step=s.k, multipliers=lam.clone()
        )
        lo, hi = self._bounds()
        self.last = {
            "change": float((xnew - s.x).abs().max()),
            "multipliers": lam,
            "constraints": s.g,
            "kkt": kkt_residual(s.x, lo, hi, s.df0, s.g, s.dg, lam),
            **extra,
        }


class MMA(_MMABase):
    """Method of moving asymptotes (Svanberg 1987; 2007 ``mmasub``).

    Parameters
    ----------
    params : tensors or param groups. Groups may set ``lower``, ``upper`` (scalars or tensors of
        the parameter's shape), ``move`` (fraction of ``upper − lower``, default 0.5),
        ``asyinit`` (0.5), ``asyincr`` (1.2), ``asydecr`` (0.7).
    **options : by keyword, the defaults of every group's ``asyinit``, ``asyincr``,
        ``asydecr``; ``a0``, ``a``, ``c``, ``d``, the constants of Svanberg's standard form
        (defaults 1, 0, 1000, 1: the artificial ``y_i`` make an infeasible subproblem solvable
        at a high price); ``epsimin``, the final barrier parameter of the interior-point
        subproblem solver (1e-7); ``albefa``, how far inside the asymptotes the subproblem's
        bounds stay (0.1: a tenth of the distance from ``x``).

    Notes
    -----
    ``step(closure)``: the closure returns ``(objective, constraints)`` (constraints a tensor of
    shape (m,), a list of scalars, or a scalar; ``g <= 0`` is feasible), differentiated by
    autograd. Scale them to order 1–100 for best results (Svanberg's advice). Per-parameter state
    (``step``, ``xold1``, ``xold2``, ``low``, ``upp``, and ``multipliers``, which start the next
    step's subproblem) is in ``state_dict()``, so a run resumes exactly. After a step, ``last``
    holds ``change``, ``multipliers`` and ``kkt`` (the KKT residual at the point the step
    started from).

    Examples
    --------
    >>> x = torch.tensor([2.0, 2.0], dtype=torch.float64, requires_grad=True)
    >>> opt = MMA([x], lower=0.0, upper=5.0)
    >>> for _ in range(30):
    ...     _ = opt.step(lambda: ((x - 3).square().sum(), x.sum() - 4))
    >>> [round(v, 4) for v in x.tolist()]
    [2.0, 2.0]
    """

    def __init__(
        self,
        params,
        lower=0.0,
        upper=1.0,
        move=0.5,
        *,
        raa0=1e-5,
        **options,
    ):
        super().__init__(params, lower, upper, move, **options)
        self.raa0 = raa0

    @torch.no_grad()
    def step(self, closure):
        if closure is None:
            raise TorchFEMError("MMA.step needs a closure returning (objective, constraints)")
        s = self._start(closure)
        x, low, upp = s.x, s.low, s.upp
        m = len(s.g)
        raa = torch.full((m,), self.raa0, dtype=x.dtype, device=x.device)
        p0, q0, P, Q = _approximation(x, low, upp, s.xmin, s.xmax, s.df0, s.dg, self.raa0, raa)
        b = P @ (1 / (upp - x)) + Q @ (1 / (x - low)) - s.g
        a0, a, c, d = self._constants(m, x)
        xnew, y, z, lam = subsolv(
            low, upp, s.alfa, s.beta, p0, q0, P, Q, a0, a, b, c, d, self.epsimin, self._lam0(m)
        )
        self._record(s, xnew, lam)
        return s.f0
