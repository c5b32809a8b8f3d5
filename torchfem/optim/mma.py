"""The method of moving asymptotes (Svanberg 1987) and its globally convergent variant GCMMA
(Svanberg 2002), as ``torch.optim`` optimizers.

Both solve ``min f0(x)`` s.t. ``g_i(x) <= 0`` (i = 1..m), ``lower <= x <= upper``, through
Svanberg's standard form with artificial variables ``y`` (cost ``c y + d y² / 2``) and ``z``
(cost ``a0 z``, with ``a = 0``), so an infeasible start still has a feasible subproblem.
Each step builds the convex separable approximation around ``x`` and solves it (:func:`subsolv`)
through its dual in the m multipliers, or with the primal–dual interior-point method of
Svanberg's ``subsolv`` (his 2007 MMA/GCMMA notes) when the dual does not apply: every operation
is vectorized over the n variables; only m×m or (m+1)×(m+1) systems are factored (or n×n when
m >= n in the primal–dual method). The formulas follow his MATLAB ``mmasub``/``gcmmasub``/
``asymp``/``concheck``/``raaupdate``.
"""

from __future__ import annotations

import torch

from ..errors import TorchFEMError
from ._base import ConstrainedOptimizer

__all__ = ["GCMMA", "MMA", "dual_subsolv", "kkt_residual", "primal_dual_subsolv", "subsolv"]


def subsolv(low, upp, alfa, beta, p0, q0, P, Q, a0, a, b, c, d, epsimin=1e-7, lam0=None):
    """Solve the MMA subproblem (Svanberg's standard form).

    minimize   Σ_j (p0_j/(u_j−x_j) + q0_j/(x_j−l_j)) + a0 z + Σ_i (c_i y_i + d_i y_i²/2)
    subject to Σ_j (P_ij/(u_j−x_j) + Q_ij/(x_j−l_j)) − a_i z − y_i <= b_i,
               alfa <= x <= beta, y >= 0, z >= 0.

    Parameters
    ----------
    low, upp, alfa, beta, p0, q0 : (n,).  P, Q : (m, n).  a, b, c, d : (m,).  a0 : float.
    epsimin : final barrier parameter of the primal–dual method.
    lam0 : (m,) optional start of the dual iteration, e.g. the previous subproblem's
        multipliers (the GCMMA inner loop re-solves with only the curvatures changed).

    Returns
    -------
    x (n,), y (m,), z (scalar tensor), lam (m,): the constraints' multipliers.

    Notes
    -----
    With ``a = 0`` (the optimizers' default: no ``z`` term in the constraints) the subproblem is
    solved through its dual, :func:`dual_subsolv`: a concave maximization over the m
    multipliers whose primal ``x(λ)`` is closed-form, by projected Newton — about ten
    iterations of some forty O(n) vector operations each, against some thirty barrier Newton
    steps of about ninety for the primal–dual method, and exact complementarity at the bounds
    (the barrier leaves ``x`` at a distance ~``epsimin / ξ`` from an active bound, which is not
    small when the gradients are, e.g. objectives normalized by n). Otherwise, or if the dual
    iteration does not converge, Svanberg's primal–dual interior-point method
    (:func:`primal_dual_subsolv`) is used.
    """
    if bool((a == 0).all()):
        x, y, z, lam, converged = dual_subsolv(
            low, upp, alfa, beta, p0, q0, P, Q, b, c, d, lam0=lam0
        )
        if converged:
            return x, y, z, lam
    return primal_dual_subsolv(low, upp, alfa, beta, p0, q0, P, Q, a0, a, b, c, d, epsimin)


def dual_subsolv(low, upp, alfa, beta, p0, q0, P, Q, b, c, d, tol=1e-10, max_iter=50, lam0=None):
    """The MMA subproblem with ``a = 0`` solved by projected Newton on its dual.

    For multipliers λ >= 0 the Lagrangian separates: each ``x_j`` minimizes
    ``p_j(λ)/(u_j−x_j) + q_j(λ)/(x_j−l_j)`` on [alfa_j, beta_j] (``p(λ) = p0 + Pᵀλ``,
    ``q(λ) = q0 + Qᵀλ``), i.e. ``x_j = l_j + (u_j−l_j) √q_j / (√p_j + √q_j)`` clipped;
    ``y_i = max(0, (λ_i − c_i)/d_i)``; ``z = 0``. The dual function W(λ) is concave and C¹ with
    gradient ``g(x(λ)) − y − b`` (the constraint residuals) and, where x is free, Hessian
    ``−Σ_j GG_j GG_jᵀ / ψ''_j − diag(1[λ > c]/d)``. Each iteration is one (m, m) solve and O(n)
    vector operations; steps are projected on λ >= 0 and backtracked (Armijo).

    Parameters
    ----------
    as :func:`subsolv` (without ``a0``, ``a``: ``a = 0``); ``tol``: stop when the projected
    gradient (the constraint violation and complementarity) of each constraint is below
    ``tol · (1 + |b_i| + Σ_j (P_ij/(u_j−x_j) + Q_ij/(x_j−l_j)))``, relative to the terms it sums;
    ``max_iter``: iteration cap; ``lam0``: start (default all ones; negative entries are
    clipped to 0).

    Returns
    -------
    x (n,), y (m,), z (0-d, zero), lam (m,), converged (bool).
    """
    m = len(b)
    dt = dict(dtype=low.dtype, device=low.device)
    PT, QT = P.T, Q.T
    span = upp - low

    def primal(lam):
        plam, qlam = torch.addmv(p0, PT, lam), torch.addmv(q0, QT, lam)
        sp, sq = plam.sqrt(), qlam.sqrt()
        t = torch.nan_to_num(sq / (sp + sq), nan=0.5)  # p = q = 0: any x is optimal
        x = torch.clamp(torch.addcmul(low, t, span), min=alfa, max=beta)
        uxinv, xlinv = (upp - x).reciprocal(), (x - low).reciprocal()
        y = torch.clamp((lam - c) / d, min=0)
        W = plam @ uxinv + qlam @ xlinv - lam @ b - 0.5 * (d * y * y).sum()
        gsum = P @ uxinv + Q @ xlinv  # (m,) sums of positive terms
        grad = gsum - y - b
        # the projected gradient: constraint violation / complementarity, 0 where λ = 0 holds
        pg = torch.where((lam <= 0) & (grad < 0), torch.zeros_like(grad), grad)
        # its size relative to the terms it sums (a floor set by round-off)
        err = float((pg.abs() / (1 + gsum + b.abs())).max()) if m else 0.0
        return x, y, W, grad, err, (plam, qlam, uxinv, xlinv)

    lam = torch.ones(m, **dt) if lam0 is None else lam0.to(**dt).clamp(min=0)
    x, y, W, grad, err, aux = primal(lam)
    converged = False
    for _ in range(max_iter):
        if err <= tol:
            converged = True
            break
        pinned = (lam <= 0) & (grad < 0)  # at the bound λ = 0 and pushed below it
        plam, qlam, uxinv, xlinv = aux
        ux2inv, xl2inv = uxinv * uxinv, xlinv * xlinv
        GG = P * ux2inv - Q * xl2inv  # (m, n): ∂g/∂x
        curv = 2 * (plam * ux2inv * uxinv + qlam * xl2inv * xlinv)  # ψ''(x) > 0
        free = (x > alfa) & (x < beta)
        wgt = torch.where(free, curv.reciprocal(), torch.zeros_like(curv))
        H = (GG * wgt) @ GG.T + torch.diag((lam > c).to(lam.dtype) / d)  # −∇²W, (m, m)
        act = ~pinned
        Ha = H[act][:, act]
        # a tiny ridge: where every x_j is clipped, W is locally linear and H singular
        ridge = 1e-12 * float(Ha.diagonal().abs().max().clamp_min(1e-300))
        step = torch.zeros_like(lam)
        eye = torch.eye(Ha.shape[0], **dt)
        step[act] = torch.linalg.solve(Ha + ridge * eye, grad[act])
        t = 1.0
        for _ in range(40):
            lam_new = torch.clamp(lam + t * step, min=0)
            out = primal(lam_new)
            # Armijo ascent on W, or (near the solution, where the increase of W is below its
            # round-off) a halved projected gradient
            if float(out[2]) >= float(W) + 1e-4 * float(grad @ (lam_new - lam)):
                break
            if out[4] <= 0.5 * err:
                break
            t *= 0.5
        else:
            break  # no progress along the Newton path: leave it to the primal–dual method
        lam, (x, y, W, grad, err, aux) = lam_new, out
    return x, y, torch.zeros((), **dt), lam, converged


def primal_dual_subsolv(low, upp, alfa, beta, p0, q0, P, Q, a0, a, b, c, d, epsimin=1e-7):
    """Svanberg's primal–dual interior-point ``subsolv`` for the problem of :func:`subsolv`.

    Returns
    -------
    x (n,), y (m,), z (scalar tensor), lam (m,).

    Notes
    -----
    When m < n (design problems: n up to millions, m a few) the Newton system is reduced to an
    (m+1)×(m+1) dense system in (Δλ, Δz); every other step is a handful of O(n) vector
    operations, and the quantities that depend on x only (1/(u−x), 1/(x−l), ∂ψ/∂x …) are
    computed once per iterate and shared by the residual, the line search and the next Newton
    step. The host reads three scalars per Newton step (the step length, the line-search test
    and the stopping test). When m >= n the (n+1)×(n+1) system in (Δx, Δz) is solved instead.
    """
    n, m = len(low), len(b)
    dt = dict(dtype=low.dtype, device=low.device)
    a = a.to(**dt)
    PT, QT = P.T, Q.T  # (n, m) views: ``PT @ lam`` is one gemv
    epsi = 1.0
    x = 0.5 * (alfa + beta)
    y, z, lam = torch.ones(m, **dt), torch.ones((), **dt), torch.ones(m, **dt)
    xsi = torch.clamp((x - alfa).reciprocal(), min=1.0)
    eta = torch.clamp((beta - x).reciprocal(), min=1.0)
    mu = torch.clamp(0.5 * c, min=1.0)
    zet, s = torch.ones((), **dt), torch.ones(m, **dt)

    def at(x, lam):
        """The x- and λ-dependent quantities shared by the residual and the Newton step."""
        uxinv, xlinv = (upp - x).reciprocal(), (x - low).reciprocal()
        ux2inv, xl2inv = uxinv * uxinv, xlinv * xlinv
        plam, qlam = torch.addmv(p0, PT, lam), torch.addmv(q0, QT, lam)
        return {
            "uxinv": uxinv,
            "xlinv": xlinv,
            "ux2inv": ux2inv,
            "xl2inv": xl2inv,
            "plam": plam,
            "qlam": qlam,
            "xa": x - alfa,
            "bx": beta - x,
            "gvec": P @ uxinv + Q @ xlinv,
            "dpsidx": plam * ux2inv - qlam * xl2inv,
        }

    def residual(w, y, z, lam, xsi, eta, mu, zet, s, epsi):
        """Norm and max-norm of the KKT residual of the barrier problem (0-d tensors)."""
        big = torch.stack([w["dpsidx"] - xsi + eta, xsi * w["xa"] - epsi, eta * w["bx"] - epsi])
        small = torch.cat(
            [
                c + d * y - mu - lam,
                (a0 - zet - a @ lam).reshape(1),
                w["gvec"] - a * z - y + s - b,
                mu * y - epsi,
                (zet * z - epsi).reshape(1),
                lam * s - epsi,
            ]
        )
        norm = torch.sqrt(big.square().sum() + small.square().sum())
        return norm, torch.maximum(big.abs().amax(), small.abs().amax())

    w = at(x, lam)
    while epsi > epsimin:
        resnorm, resmax = residual(w, y, z, lam, xsi, eta, mu, zet, s, epsi)
        it = 0
        while float(resmax) > 0.9 * epsi and it < 200:
            it += 1
            xainv, bxinv = w["xa"].reciprocal(), w["bx"].reciprocal()
            GG = P * w["ux2inv"] - Q * w["xl2inv"]  # (m, n)
            delx = w["dpsidx"] - epsi * xainv + epsi * bxinv
            dely = c + d * y - lam - epsi / y
            delz = a0 - a @ lam - epsi / z
            dellam = w["gvec"] - a * z - y - b + epsi / lam
            diagx = 2 * (
                w["plam"] * w["ux2inv"] * w["uxinv"] + w["qlam"] * w["xl2inv"] * w["xlinv"]
            )
            diagx = diagx + xsi * xainv + eta * bxinv
            diagy = d + mu / y
            diaglamyi = s / lam + 1 / diagy
            if m < n:
                dinv = diagx.reciprocal()
                GGd = GG * dinv  # (m, n)
                blam = dellam + dely / diagy - GGd @ delx
                Alam = torch.diag(diaglamyi) + GGd @ GG.T
                AA = torch.cat(
                    [
                        torch.cat([Alam, a[:, None]], dim=1),
                        torch.cat([a, (-zet / z).reshape(1)]).reshape(1, m + 1),
                    ]
                )
                sol = torch.linalg.solve(AA, torch.cat([blam, delz.reshape(1)]))
                dlam, dz = sol[:m], sol[m]
                dx = -(delx + torch.mv(GG.T, dlam)) * dinv
            else:
                dellamyi = dellam + dely / diagy
                Axx = torch.diag(diagx) + (GG.T / diaglamyi) @ GG
                azz = zet / z + a @ (a / diaglamyi)
                axz = -GG.T @ (a / diaglamyi)
                bxx = delx + GG.T @ (dellamyi / diaglamyi)
                bz = delz - a @ (dellamyi / diaglamyi)
                AA = torch.zeros(n + 1, n + 1, **dt)
                AA[:n, :n], AA[:n, n], AA[n, :n], AA[n, n] = Axx, axz, axz, azz
                sol = torch.linalg.solve(AA, -torch.cat([bxx, bz.reshape(1)]))
                dx, dz = sol[:n], sol[n]
                dlam = (GG @ dx) / diaglamyi - dz * (a / diaglamyi) + dellamyi / diaglamyi
            dy = -dely / diagy + dlam / diagy
            dxsi = (epsi - xsi * dx) * xainv - xsi
            deta = (epsi + eta * dx) * bxinv - eta
            dmu = -mu + epsi / y - (mu * dy) / y
            dzet = -zet + epsi / z - zet * dz / z
            ds = -s + epsi / lam - (s * dlam) / lam
            # step length: stay strictly inside every bound (a 1 % safety factor)
            small = torch.cat([y, z.reshape(1), lam, mu, zet.reshape(1), s])
            dsmall = torch.cat([dy, dz.reshape(1), dlam, dmu, dzet.reshape(1), ds])
            stm = torch.maximum(-dx * xainv, dx * bxinv)
            stm = torch.maximum(stm, torch.maximum(-dxsi / xsi, -deta / eta))
            stm = torch.maximum(stm.amax(), (-dsmall / small).amax())
            steg = 1.0 / max(1.01 * float(stm), 1.0)
            old = (x, y, z, lam, xsi, eta, mu, zet, s)
            step = (dx, dy, dz, dlam, dxsi, deta, dmu, dzet, ds)
            itto, resinew = 0, 2 * resnorm
            while itto < 50:
                itto += 1
                x, y, z, lam, xsi, eta, mu, zet, s = (
                    torch.add(v, dv, alpha=steg) for v, dv in zip(old, step, strict=True)
                )
                w = at(x, lam)
                resinew, resmax = residual(w, y, z, lam, xsi, eta, mu, zet, s, epsi)
                steg /= 2
                if not bool(resinew > resnorm):
                    break
            resnorm = resinew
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
    def __init__(
        self, params, lower, upper, move, asyinit, asyincr, asydecr, albefa, a0, a, c, d, epsimin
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

    def _record(self, x, xnew, f0, g, df0, dg, lam, k, xold1, low, upp, **extra):
        self._set(xnew)
        self._store(xold1=x, xold2=xold1, low=low, upp=upp, step=k, multipliers=lam.clone())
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
        super().__init__(
            params, lower, upper, move, asyinit, asyincr, asydecr, albefa, a0, a, c, d, epsimin
        )
        self.raa0 = raa0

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
        alfa, beta = self._move_limits(x, low, upp, xmin, xmax, h["move"])
        m = len(g)
        raa = torch.full((m,), self.raa0, dtype=x.dtype, device=x.device)
        p0, q0, P, Q = _approximation(x, low, upp, xmin, xmax, df0, dg, self.raa0, raa)
        b = P @ (1 / (upp - x)) + Q @ (1 / (x - low)) - g
        a0, a, c, d = self._constants(m, x)
        xnew, y, z, lam = subsolv(
            low, upp, alfa, beta, p0, q0, P, Q, a0, a, b, c, d, self.epsimin, self._lam0(m)
        )
        self._record(x, xnew, f0, g, df0, dg, lam, k, xold1, low, upp)
        return f0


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
        asyinit=0.5,
        asyincr=1.2,
        asydecr=0.7,
        albefa=0.1,
        raa0eps=1e-6,
        raaeps=1e-6,
        max_inner=15,
        raa_memory=0.0,
        a0=1.0,
        a=0.0,
        c=1000.0,
        d=1.0,
        epsimin=1e-7,
    ):
        super().__init__(
            params, lower, upper, move, asyinit, asyincr, asydecr, albefa, a0, a, c, d, epsimin
        )
        if not 0 <= raa_memory <= 1:
            raise TorchFEMError(f"raa_memory must be in [0, 1], got {raa_memory}")
        self.raa0eps, self.raaeps, self.max_inner = raa0eps, raaeps, max_inner
        self.raa_memory = float(raa_memory)
        self._raa_prev = None

    @torch.no_grad()
    def step(self, closure, objective=None):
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
        if self.raa_memory > 0 and self._raa_prev is not None and len(self._raa_prev[1]) == m:
            raa0 = max(raa0, self.raa_memory * self._raa_prev[0])
            raa = torch.maximum(raa, self.raa_memory * self._raa_prev[1])
        alfa, beta = self._move_limits(x, low, upp, xmin, xmax, h["move"])
        a0, a, c, d = self._constants(m, x)

        def solve_sub(raa0, raa, lam0):
            p0, q0, P, Q = _approximation(x, low, upp, xmin, xmax, df0, dg, raa0, raa)
            uxinv, xlinv = 1 / (upp - x), 1 / (x - low)
            r0 = f0 - p0 @ uxinv - q0 @ xlinv
            r = g - P @ uxinv - Q @ xlinv
            xn, y, z, lam = subsolv(
                low, upp, alfa, beta, p0, q0, P, Q, a0, a, -r, c, d, self.epsimin, lam0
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
        self._raa_prev = (raa0, raa)
        self._set(x)
        self._record(
            x, xnew, f0, g, df0, dg, lam, k, xold1, low, upp,
            inner=cheap + full, conservative=conservative, evaluations=evaluations,
        )  # fmt: skip
        return f0
