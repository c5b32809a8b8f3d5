"""The globally convergent method of moving asymptotes (Svanberg 2002) as a ``torch.optim``
optimizer: MMA's approximation with curvatures raised in inner iterations until it is
conservative at the candidate. The formulas follow Svanberg's MATLAB ``gcmmasub``/
``concheck``/``raaupdate`` (2007).
"""

from __future__ import annotations

import torch

from ..errors import TorchFEMError
from .mma import _approximation, _MMABase, _Start
from .subproblem import subsolv

__all__ = ["GCMMA"]


class GCMMA(_MMABase):
    """Globally convergent MMA (Svanberg 2002, "A class of globally convergent optimization
    methods based on conservative convex separable approximations"; 2007 ``gcmmasub``).

    Each outer step builds the approximation with ``raa0``/``raa`` from ``asymp`` and solves it;
    while the approximation is not conservative at the candidate (``f_app + epsimin < f`` for the
    objective or a constraint) it raises ``raa`` (``raaupdate``) and re-solves, at most
    ``max_inner`` times. Each inner iteration evaluates the closure once without gradients.

    ``step(closure, objective=None)``: where the objective is cheap and the constraints are not
    (the appearance energy against a compliance solve), pass ``objective``, a closure returning
    the objective value alone. Each candidate is then checked against it first, and a candidate
    it rejects only raises ``raa0`` and is re-solved without calling ``closure``; the acceptance
    test is unchanged (every approximation conservative at the accepted point, or the budget
    spent), so the method keeps its global convergence. Rejections by the objective have their
    own budget of ``max_inner``; after the first candidate whose constraints are not
    conservative every candidate is checked in full, as without ``objective`` (design-dependent
    loads such as self-weight made the objective-first order fail to converge otherwise).

    Parameters
    ----------
    params : as :class:`MMA`; ``move`` (default 1.0, no limit beyond the asymptotes) is an extra
        move limit as a fraction of ``upper − lower``.
    **options : as :class:`MMA` (``asyinit``, ``asyincr``, ``asydecr``, ``albefa``, ``a0``,
        ``a``, ``c``, ``d``, ``epsimin``).
    raa0eps, raaeps : lower bounds on the curvature parameters (1e-6).
    max_inner : inner iterations per step (15).
    raa_memory : each step starts its curvatures at ``max(formula, raa_memory · final value of
        the previous step)``, the outer update of Svanberg (2002, §4:
        ``ρ^{(k+1,0)} = max(0.1 ρ^{(k,ν)}, ρ_min)``); 0 (default) keeps the 2007 ``gcmmasub``
        start from the gradients alone. The carried values are not part of ``state_dict()``.

    Notes
    -----
    ``last`` holds ``inner`` (inner iterations used), ``conservative`` and ``evaluations``
    (calls of ``closure`` without gradients) besides MMA's entries.
    """

    def __init__(
        self,
        params,
        lower=0.0,
        upper=1.0,
        move=1.0,
        *,
        raa0eps=1e-6,
        raaeps=1e-6,
        max_inner=15,
        raa_memory=0.0,
        **options,
    ):
        super().__init__(params, lower, upper, move, **options)
        if not 0 <= raa_memory <= 1:
            raise TorchFEMError(f"raa_memory must be in [0, 1], got {raa_memory}")
        self.raa0eps, self.raaeps, self.max_inner = raa0eps, raaeps, max_inner
        self.raa_memory = float(raa_memory)

    @torch.no_grad()
    def step(self, closure, objective=None):
        if closure is None:
            raise TorchFEMError("GCMMA.step needs a closure returning (objective, constraints)")
        s = self._start(closure)
        x, low, upp, f0, g = s.x, s.low, s.upp, s.f0, s.g
        m = len(g)
        span = torch.clamp(s.xmax - s.xmin, min=1e-5)
        raa0, raa = self._initial_curvatures(s, span)
        a0, a, c, d = self._constants(m, x)

        def solve_sub(raa0, raa, lam0):
            p0, q0, P, Q = _approximation(x, low, upp, s.xmin, s.xmax, s.df0, s.dg, raa0, raa)
            uxinv, xlinv = 1 / (upp - x), 1 / (x - low)
            r0 = f0 - p0 @ uxinv - q0 @ xlinv
            r = g - P @ uxinv - Q @ xlinv
            xn, y, z, lam = subsolv(
                low, upp, s.alfa, s.beta, p0, q0, P, Q, a0, a, -r, c, d, self.epsimin, lam0
            )
            uxinv, xlinv = 1 / (upp - xn), 1 / (xn - low)
            return xn, lam, r0 + p0 @ uxinv + q0 @ xlinv, r + P @ uxinv + Q @ xlinv

        def raacof(xnew):
            xxux = (xnew - x) / (upp - xnew)
            xxxl = (xnew - x) / (xnew - low)
            return max(float((xxux * xxxl) @ ((upp - low) / span)), 1e-12)

        xnew, lam, f0app, gapp = solve_sub(raa0, raa, self._lam0(m))
        cheap = full = evaluations = 0  # inner iterations rejected by the objective / in full
        lazy = objective is not None
        while True:
            self._set(xnew)
            if lazy and cheap < self.max_inner:
                f0new = torch.as_tensor(objective()).detach().reshape(())
                if bool(f0new > f0app + self.epsimin):  # rejected without the constraints
                    cheap += 1
                    raa0 = min(1.1 * (raa0 + float(f0new - f0app) / raacof(xnew)), 10 * raa0)
                    xnew, lam, f0app, gapp = solve_sub(raa0, raa, lam)
                    continue
            f0new, gnew, _, _ = self._evaluate(closure, grad=False)
            evaluations += 1
            constraints_ok = bool((gapp + self.epsimin >= gnew).all())
            conservative = bool(f0app + self.epsimin >= f0new) and constraints_ok
            if conservative or full >= self.max_inner:
                break
            full += 1
            lazy = lazy and constraints_ok
            # raaupdate: raise the curvature of each non-conservative approximation
            cof = raacof(xnew)
            if f0new > f0app + 0.5 * self.epsimin:
                raa0 = min(1.1 * (raa0 + float(f0new - f0app) / cof), 10 * raa0)
            zzz = torch.minimum(1.1 * (raa + (gnew - gapp) / cof), 10 * raa)
            raa = torch.where(gnew - (gapp + 0.5 * self.epsimin) > 0, zzz, raa)
            xnew, lam, f0app, gapp = solve_sub(raa0, raa, lam)
        # the last step's curvatures live in the optimizer state, so state_dict() resumes them
        self.state[self._params()[0]]["raa"] = torch.cat([raa.new_tensor([raa0]), raa])
        self._set(x)
        self._record(
            s, xnew, lam, inner=cheap + full, conservative=conservative, evaluations=evaluations
        )
        return f0

    def _initial_curvatures(self, s: _Start, span) -> tuple[float, torch.Tensor]:
        """``raa0`` and ``raa`` (m,) of a step's first inner iteration: from the gradients at
        ``s`` (``gcmmasub``), raised to ``raa_memory`` times the previous step's final values."""
        n = len(s.x)
        raa0 = max(self.raa0eps, 0.1 / n * float(s.df0.abs() @ span))
        raa = torch.clamp(0.1 / n * (s.dg.abs() @ span), min=self.raaeps)
        prev = self.state[self._params()[0]].get("raa")
        if self.raa_memory > 0 and prev is not None and len(prev) == len(s.g) + 1:
            raa0 = max(raa0, self.raa_memory * float(prev[0]))
            raa = torch.maximum(raa, self.raa_memory * prev[1:].to(raa))
        return raa0, raa
