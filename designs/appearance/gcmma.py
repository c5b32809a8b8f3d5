"""GCMMA whose inner iterations check a cheap objective before the costly constraints.

In the appearance phase the objective (the appearance energy, one ``fold`` per matching) costs
almost nothing, while the compliance constraint costs one FE solve. Measured on the bridge
(96x48, sponge exemplar, caps 20/10/5): of the inner iterations :class:`torchfem.optim.GCMMA`
spends, about 90 % are caused by the objective's approximation alone not being conservative
(``f_app < f`` by 0.1–5 % of ``f``) while the compliance and volume approximations are; each of
them still pays a solve. :class:`LazyGCMMA` evaluates the objective first and raises only its
curvature ``raa0`` (Svanberg's ``raaupdate`` for the objective row) until its approximation is
conservative, and only then evaluates the constraints. The acceptance test is the same as
GCMMA's (every approximation conservative at the accepted point, or ``max_inner`` reached), so
the method keeps its global convergence; what changes is that ``raa`` of the constraints is not
raised in the inner iterations that the objective alone already rejected, which GCMMA's
update would not have changed either, the constraints being conservative there.
"""

from __future__ import annotations

import torch

from torchfem.errors import TorchFEMError
from torchfem.optim import GCMMA
from torchfem.optim.mma import _approximation, _asymptotes, subsolv

__all__ = ["LazyGCMMA"]


class LazyGCMMA(GCMMA):
    """:class:`torchfem.optim.GCMMA` with an optional objective-only closure for the inner loop.

    ``step(closure, objective=None)``: ``closure`` returns ``(objective, constraints)`` as for
    GCMMA; ``objective``, when given, returns the same objective value alone (without
    gradients) and is called first at every inner candidate. ``last`` gains ``evaluations``:
    how many times ``closure`` ran without gradients (the FE solves of the inner loop);
    ``inner`` counts every re-solved subproblem. Rejections by the objective alone and by the
    full check each have a budget of ``max_inner``.

    Parameters
    ----------
    params, lower, upper, move, **options : as :class:`torchfem.optim.GCMMA`.
    raa_memory : each step starts its curvatures at ``max(formula, raa_memory · final value of
        the previous step)``, the outer update of Svanberg (2002, §4:
        ``ρ^{(k+1,0)} = max(0.1 ρ^{(k,ν)}, ρ_min)``); 0 keeps the 2007 ``gcmmasub`` start from
        the gradients alone. The carried values are not part of ``state_dict()``.
    """

    def __init__(self, params, lower=0.0, upper=1.0, move=1.0, *, raa_memory=0.0, **options):
        super().__init__(params, lower, upper, move, **options)
        if not 0 <= raa_memory <= 1:
            raise TorchFEMError(f"raa_memory must be in [0, 1], got {raa_memory}")
        self.raa_memory = float(raa_memory)
        self._raa_prev = None

    @torch.no_grad()
    def step(self, closure, objective=None):
        if closure is None:
            raise TorchFEMError("LazyGCMMA.step needs a closure returning (objective, constraints)")
        f0, g, df0, dg = self._evaluate(closure)
        x = self._flat()
        xmin, xmax = self._bounds()
        h = self._hyper()
        n, m = len(x), len(g)
        k, xold1, xold2, low, upp = self._history(x)
        low, upp = _asymptotes(
            k, x, xold1, xold2, low, upp, xmin, xmax, h["asyinit"], h["asyincr"], h["asydecr"]
        )
        span = torch.clamp(xmax - xmin, min=1e-5)
        raa0 = max(self.raa0eps, 0.1 / n * float(df0.abs() @ span))
        raa = torch.clamp(0.1 / n * (dg.abs() @ span), min=self.raaeps)
        if self.raa_memory > 0 and self._raa_prev is not None and len(self._raa_prev[1]) == m:
            raa0 = max(raa0, self.raa_memory * self._raa_prev[0])
            raa = torch.maximum(raa, self.raa_memory * self._raa_prev[1])
        alfa, beta = self._move_limits(x, low, upp, xmin, xmax, h["move"])
        a0, a, c, d = self._constants(m, x)

        def solve_sub(raa0, raa):
            p0, q0, P, Q = _approximation(x, low, upp, xmin, xmax, df0, dg, raa0, raa)
            uxinv, xlinv = 1 / (upp - x), 1 / (x - low)
            r0 = f0 - p0 @ uxinv - q0 @ xlinv
            r = g - P @ uxinv - Q @ xlinv
            xn, y, z, lam = subsolv(low, upp, alfa, beta, p0, q0, P, Q, a0, a, -r, c, d)
            uxinv, xlinv = 1 / (upp - xn), 1 / (xn - low)
            return xn, lam, r0 + p0 @ uxinv + q0 @ xlinv, r + P @ uxinv + Q @ xlinv

        def raacof(xnew):
            xxux = (xnew - x) / (upp - xnew)
            xxxl = (xnew - x) / (xnew - low)
            return max(float((xxux * xxxl) @ ((upp - low) / span)), 1e-12)

        xnew, lam, f0app, gapp = solve_sub(raa0, raa)
        # inner iterations: ``cheap`` rejected by the objective alone, ``full`` after evaluating
        # the constraints; each kind has its own budget of max_inner, so that rejections by the
        # objective never use up the updates the constraints' curvatures need
        cheap = full = evaluations = 0
        lazy = objective is not None
        while True:
            self._set(xnew)
            if lazy and cheap < self.max_inner:
                f0new = torch.as_tensor(objective()).detach().reshape(())
                if bool(f0new > f0app + self.epsimin):  # rejected without the constraints
                    cheap += 1
                    raa0 = min(1.1 * (raa0 + float(f0new - f0app) / raacof(xnew)), 10 * raa0)
                    xnew, lam, f0app, gapp = solve_sub(raa0, raa)
                    continue
            f0new, gnew, _, _ = self._evaluate(closure, grad=False)
            evaluations += 1
            conservative = bool(f0app + self.epsimin >= f0new) and bool(
                (gapp + self.epsimin >= gnew).all()
            )
            if conservative or full >= self.max_inner:
                break
            full += 1
            if not bool((gapp + self.epsimin >= gnew).all()):
                # the constraints need their curvature raised too: from here on every
                # candidate is checked in full, as GCMMA does (design-dependent loads, e.g.
                # self-weight, made the objective-first order fail to converge in max_inner)
                lazy = False
            # raaupdate: raise the curvature of each non-conservative approximation
            cof = raacof(xnew)
            if f0new > f0app + 0.5 * self.epsimin:
                raa0 = min(1.1 * (raa0 + float(f0new - f0app) / cof), 10 * raa0)
            zzz = torch.minimum(1.1 * (raa + (gnew - gapp) / cof), 10 * raa)
            raa = torch.where(gnew - (gapp + 0.5 * self.epsimin) > 0, zzz, raa)
            xnew, lam, f0app, gapp = solve_sub(raa0, raa)
        self._raa_prev = (raa0, raa)
        self._set(x)
        self._record(
            x, xnew, f0, g, df0, dg, lam, k, xold1, low, upp,
            inner=cheap + full, conservative=conservative, evaluations=evaluations,
        )  # fmt: skip
        return f0
