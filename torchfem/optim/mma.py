"""The method of moving asymptotes (Svanberg 1987) and its globally convergent variant GCMMA
(Svanberg 2002), as ``torch.optim`` optimizers.

Both solve ``min f0(x)`` s.t. ``g_i(x) <= 0`` (i = 1..m), ``lower <= x <= upper``, through
Svanberg's standard form with artificial variables ``y`` (cost ``c y + d y² / 2``) and ``z``
(cost ``a0 z``, with ``a = 0``), so an infeasible start still has a feasible subproblem.
Each step builds the convex separable approximation around ``x`` and solves it with the
primal–dual interior-point method of Svanberg's ``subsolv`` (his 2007 MMA/GCMMA notes): every
operation is vectorized over the n variables; only (m+1)×(m+1) systems are factored (or n×n when
m >= n). The formulas follow his MATLAB ``mmasub``/``gcmmasub``/``asymp``/``concheck``/
``raaupdate``.
"""

from __future__ import annotations

import torch

from ..errors import TorchFEMError
from ._base import ConstrainedOptimizer

__all__ = ["GCMMA", "MMA", "kkt_residual", "subsolv"]


def subsolv(low, upp, alfa, beta, p0, q0, P, Q, a0, a, b, c, d, epsimin=1e-7):
    """Solve the MMA subproblem by a primal–dual Newton method (Svanberg's ``subsolv``).

    minimize   Σ_j (p0_j/(u_j−x_j) + q0_j/(x_j−l_j)) + a0 z + Σ_i (c_i y_i + d_i y_i²/2)
    subject to Σ_j (P_ij/(u_j−x_j) + Q_ij/(x_j−l_j)) − a_i z − y_i <= b_i,
               alfa <= x <= beta, y >= 0, z >= 0.

    Parameters
    ----------
    low, upp, alfa, beta, p0, q0 : (n,).  P, Q : (m, n).  a, b, c, d : (m,).  a0 : float.

    Returns
    -------
    x (n,), y (m,), z (scalar tensor), lam (m,): the constraints' multipliers.
    """
    n, m = len(low), len(b)
    dt = dict(dtype=low.dtype, device=low.device)
    een, eem = torch.ones(n, **dt), torch.ones(m, **dt)
    epsi = 1.0
    x = 0.5 * (alfa + beta)
    y, z, lam = eem.clone(), torch.ones((), **dt), eem.clone()
    xsi = torch.clamp(een / (x - alfa), min=1.0)
    eta = torch.clamp(een / (beta - x), min=1.0)
    mu = torch.clamp(0.5 * c, min=1.0)
    zet, s = torch.ones((), **dt), eem.clone()

    def residual(x, y, z, lam, xsi, eta, mu, zet, s, epsi):
        ux1, xl1 = upp - x, x - low
        plam, qlam = p0 + P.T @ lam, q0 + Q.T @ lam
        gvec = P @ (1 / ux1) + Q @ (1 / xl1)
        dpsidx = plam / ux1**2 - qlam / xl1**2
        return torch.cat(
            [
                dpsidx - xsi + eta,
                c + d * y - mu - lam,
                (a0 - zet - a @ lam).reshape(1),
                gvec - a * z - y + s - b,
                xsi * (x - alfa) - epsi,
                eta * (beta - x) - epsi,
                mu * y - epsi,
                (zet * z - epsi).reshape(1),
                lam * s - epsi,
            ]
        )

    while epsi > epsimin:
        res = residual(x, y, z, lam, xsi, eta, mu, zet, s, epsi)
        resnorm, resmax = torch.linalg.vector_norm(res), res.abs().max()
        it = 0
        while resmax > 0.9 * epsi and it < 200:
            it += 1
            ux1, xl1 = upp - x, x - low
            ux2, xl2 = ux1 * ux1, xl1 * xl1
            plam, qlam = p0 + P.T @ lam, q0 + Q.T @ lam
            gvec = P @ (1 / ux1) + Q @ (1 / xl1)
            GG = P / ux2 - Q / xl2  # (m, n)
            dpsidx = plam / ux2 - qlam / xl2
            delx = dpsidx - epsi / (x - alfa) + epsi / (beta - x)
            dely = c + d * y - lam - epsi / y
            delz = a0 - a @ lam - epsi / z
            dellam = gvec - a * z - y - b + epsi / lam
            diagx = 2 * (plam / (ux2 * ux1) + qlam / (xl2 * xl1)) + xsi / (x - alfa)
            diagx = diagx + eta / (beta - x)
            diagy = d + mu / y
            diaglamyi = s / lam + 1 / diagy
            if m < n:
                blam = dellam + dely / diagy - GG @ (delx / diagx)
                Alam = torch.diag(diaglamyi) + (GG / diagx) @ GG.T
                AA = torch.zeros(m + 1, m + 1, **dt)
                AA[:m, :m], AA[:m, m], AA[m, :m], AA[m, m] = Alam, a, a, -zet / z
                sol = torch.linalg.solve(AA, torch.cat([blam, delz.reshape(1)]))
                dlam, dz = sol[:m], sol[m]
                dx = -delx / diagx - (GG.T @ dlam) / diagx
            else:
                dellamyi = dellam + dely / diagy
                Axx = torch.diag(diagx) + (GG.T / diaglamyi) @ GG
                azz = zet / z + a @ (a / diaglamyi)
                axz = -GG.T @ (a / diaglamyi)
                bx = delx + GG.T @ (dellamyi / diaglamyi)
                bz = delz - a @ (dellamyi / diaglamyi)
                AA = torch.zeros(n + 1, n + 1, **dt)
                AA[:n, :n], AA[:n, n], AA[n, :n], AA[n, n] = Axx, axz, axz, azz
                sol = torch.linalg.solve(AA, -torch.cat([bx, bz.reshape(1)]))
                dx, dz = sol[:n], sol[n]
                dlam = (GG @ dx) / diaglamyi - dz * (a / diaglamyi) + dellamyi / diaglamyi
            dy = -dely / diagy + dlam / diagy
            dxsi = -xsi + epsi / (x - alfa) - (xsi * dx) / (x - alfa)
            deta = -eta + epsi / (beta - x) + (eta * dx) / (beta - x)
            dmu = -mu + epsi / y - (mu * dy) / y
            dzet = -zet + epsi / z - zet * dz / z
            ds = -s + epsi / lam - (s * dlam) / lam
            xx = torch.cat([y, z.reshape(1), lam, xsi, eta, mu, zet.reshape(1), s])
            dxx = torch.cat([dy, dz.reshape(1), dlam, dxsi, deta, dmu, dzet.reshape(1), ds])
            stmxx = (-1.01 * dxx / xx).max()
            stmalfa = (-1.01 * dx / (x - alfa)).max()
            stmbeta = (1.01 * dx / (beta - x)).max()
            steg = 1.0 / float(torch.clamp(torch.stack([stmxx, stmalfa, stmbeta]).max(), min=1.0))
            old = (x, y, z, lam, xsi, eta, mu, zet, s)
            step = (dx, dy, dz, dlam, dxsi, deta, dmu, dzet, ds)
            itto, resinew = 0, 2 * resnorm
            while resinew > resnorm and itto < 50:
                itto += 1
                x, y, z, lam, xsi, eta, mu, zet, s = (
                    v + steg * dv for v, dv in zip(old, step, strict=True)
                )
                res = residual(x, y, z, lam, xsi, eta, mu, zet, s, epsi)
                resinew = torch.linalg.vector_norm(res)
                steg /= 2
            resnorm, resmax = resinew, res.abs().max()
        epsi *= 0.1
    return x, y, z, lam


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


class _MMABase(ConstrainedOptimizer):
    def __init__(self, params, defaults, a0, a, c, d, epsimin):
        super().__init__(params, defaults)
        self.a0, self.a, self.c, self.d = a0, a, c, d
        self.epsimin = epsimin
        self.last: dict = {}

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

    def _hyper(self):
        return {k: self._group_vector(k) for k in ("move", "asyinit", "asyincr", "asydecr")}

    def _record(self, x, xnew, f0, g, df0, dg, lam, k, xold1, low, upp, **extra):
        self._set(xnew)
        self._store(xold1=x, xold2=xold1, low=low, upp=upp, step=k)
        lo, hi = self._bounds()
        self.last = {
            "change": float((xnew - x).abs().max()),
            "multipliers": lam,
            "constraints": g,
            "kkt": kkt_residual(x, lo, hi, df0, g, dg, lam),
            **extra,
        }


class MMA(_MMABase):
    """Method of moving asymptotes (Svanberg 1987; 2007 ``mmasub``).

    Parameters
    ----------
    params : tensors or param groups. Groups may set ``lower``, ``upper`` (scalars or tensors of
        the parameter's shape), ``move`` (fraction of ``upper − lower``, default 0.5),
        ``asyinit`` (0.5), ``asyincr`` (1.2), ``asydecr`` (0.7).
    a0, a, c, d : constants of Svanberg's standard form (defaults 1, 0, 1000, 1: the artificial
        ``y_i`` make an infeasible subproblem solvable at a high price).
    epsimin : final barrier parameter of the interior-point subproblem solver.

    Notes
    -----
    ``step(closure)``: the closure returns ``(objective, constraints)`` (constraints a tensor of
    shape (m,), a list of scalars, or a scalar; ``g <= 0`` is feasible), differentiated by
    autograd. Scale them to order 1–100 for best results (Svanberg's advice). Per-parameter state
    (``step``, ``xold1``, ``xold2``, ``low``, ``upp``) is in ``state_dict()``, so a run resumes
    exactly. After a step, ``last`` holds ``change``, ``multipliers`` and ``kkt`` (the KKT
    residual at the point the step started from).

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
        asyinit=0.5,
        asyincr=1.2,
        asydecr=0.7,
        albefa=0.1,
        raa0=1e-5,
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
        super().__init__(params, defaults, a0, a, c, d, epsimin)
        self.albefa, self.raa0 = albefa, raa0

    @torch.no_grad()
    def step(self, closure):
        if closure is None:
            raise TorchFEMError("MMA.step needs a closure returning (objective, constraints)")
        f0, g, df0, dg = self._evaluate(closure)
        x = self._flat()
        xmin, xmax = self._bounds()
        h = self._hyper()
        k, xold1, xold2, low, upp = self._history(x)
        low, upp = _asymptotes(
            k, x, xold1, xold2, low, upp, xmin, xmax, h["asyinit"], h["asyincr"], h["asydecr"]
        )
        span = xmax - xmin
        alfa = torch.maximum(
            torch.maximum(low + self.albefa * (x - low), x - h["move"] * span), xmin
        )
        beta = torch.minimum(
            torch.minimum(upp - self.albefa * (upp - x), x + h["move"] * span), xmax
        )
        m = len(g)
        raa = torch.full((m,), self.raa0, dtype=x.dtype, device=x.device)
        p0, q0, P, Q = _approximation(x, low, upp, xmin, xmax, df0, dg, self.raa0, raa)
        b = P @ (1 / (upp - x)) + Q @ (1 / (x - low)) - g
        a0, a, c, d = self._constants(m, x)
        xnew, y, z, lam = subsolv(low, upp, alfa, beta, p0, q0, P, Q, a0, a, b, c, d, self.epsimin)
        self._record(x, xnew, f0, g, df0, dg, lam, k, xold1, low, upp)
        return f0


class GCMMA(_MMABase):
    """Globally convergent MMA (Svanberg 2002, "A class of globally convergent optimization
    methods based on conservative convex separable approximations"; 2007 ``gcmmasub``).

    Each outer step builds the approximation with ``raa0``/``raa`` from ``asymp`` and solves it;
    while the approximation is not conservative at the candidate (``f_app + epsimin < f`` for the
    objective or a constraint) it raises ``raa`` (``raaupdate``) and re-solves, at most
    ``max_inner`` times. Each inner iteration evaluates the closure once without gradients.

    Parameters
    ----------
    params : as :class:`MMA`; ``move`` (default 1.0, no limit beyond the asymptotes) is an extra
        move limit as a fraction of ``upper − lower``.
    raa0eps, raaeps : lower bounds on the curvature parameters (1e-6).
    max_inner : inner iterations per step (15).

    Notes
    -----
    ``last`` holds ``inner`` (inner iterations used) and ``conservative`` besides MMA's entries.
    """

    def __init__(
        self,
        params,
        lower=0.0,
        upper=1.0,
        move=1.0,
        *,
        asyinit=0.5,
        asyincr=1.2,
        asydecr=0.7,
        albefa=0.1,
        raa0eps=1e-6,
        raaeps=1e-6,
        max_inner=15,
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
        super().__init__(params, defaults, a0, a, c, d, epsimin)
        self.albefa, self.raa0eps, self.raaeps, self.max_inner = albefa, raa0eps, raaeps, max_inner

    @torch.no_grad()
    def step(self, closure):
        if closure is None:
            raise TorchFEMError("GCMMA.step needs a closure returning (objective, constraints)")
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
        alfa = torch.maximum(
            torch.maximum(low + self.albefa * (x - low), x - h["move"] * (xmax - xmin)), xmin
        )
        beta = torch.minimum(
            torch.minimum(upp - self.albefa * (upp - x), x + h["move"] * (xmax - xmin)), xmax
        )
        a0, a, c, d = self._constants(m, x)

        def solve_sub(raa0, raa):
            p0, q0, P, Q = _approximation(x, low, upp, xmin, xmax, df0, dg, raa0, raa)
            uxinv, xlinv = 1 / (upp - x), 1 / (x - low)
            r0 = f0 - p0 @ uxinv - q0 @ xlinv
            r = g - P @ uxinv - Q @ xlinv
            xn, y, z, lam = subsolv(low, upp, alfa, beta, p0, q0, P, Q, a0, a, -r, c, d)
            uxinv, xlinv = 1 / (upp - xn), 1 / (xn - low)
            return xn, lam, r0 + p0 @ uxinv + q0 @ xlinv, r + P @ uxinv + Q @ xlinv

        xnew, lam, f0app, gapp = solve_sub(raa0, raa)
        inner = 0
        while True:
            self._set(xnew)
            f0new, gnew, _, _ = self._evaluate(closure, grad=False)
            conservative = bool(f0app + self.epsimin >= f0new) and bool(
                (gapp + self.epsimin >= gnew).all()
            )
            if conservative or inner >= self.max_inner:
                break
            inner += 1
            # raaupdate: raise the curvature of each non-conservative approximation
            xxux = (xnew - x) / (upp - xnew)
            xxxl = (xnew - x) / (xnew - low)
            raacof = max(float((xxux * xxxl) @ ((upp - low) / span)), 1e-12)
            if f0new > f0app + 0.5 * self.epsimin:
                raa0 = min(1.1 * (raa0 + float(f0new - f0app) / raacof), 10 * raa0)
            zzz = torch.minimum(1.1 * (raa + (gnew - gapp) / raacof), 10 * raa)
            raa = torch.where(gnew - (gapp + 0.5 * self.epsimin) > 0, zzz, raa)
            xnew, lam, f0app, gapp = solve_sub(raa0, raa)
        self._set(x)
        self._record(
            x, xnew, f0, g, df0, dg, lam, k, xold1, low, upp, inner=inner, conservative=conservative
        )
        return f0
