"""The MMA subproblem: Svanberg's convex separable approximation, solved through its dual in
the m multipliers (projected Newton) or by Svanberg's primal–dual interior-point ``subsolv``.

Both methods are vectorized over the n variables: the dual method factors one (m, m) system per
iteration, the primal–dual method an (m+1)×(m+1) one per Newton step (n×n when m >= n). The
formulas follow Svanberg's MATLAB ``subsolv`` (his 2007 MMA/GCMMA notes).
"""

from __future__ import annotations

import torch

__all__ = ["dual_subsolv", "primal_dual_subsolv", "subsolv"]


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
    low, upp, alfa, beta, p0, q0, P, Q, b, c, d : as :func:`subsolv` (without ``a0`` and
        ``a``: here ``a = 0``).
    tol : stop when the projected gradient (the constraint violation and complementarity) of
        each constraint is below ``tol · (1 + |b_i| + Σ_j (P_ij/(u_j−x_j) + Q_ij/(x_j−l_j)))``,
        relative to the terms it sums.
    max_iter : iteration cap.
    lam0 : start (default all ones; negative entries are clipped to 0).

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
        step = _dual_newton_step(lam, x, grad, aux, P, Q, alfa, beta, c, d)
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


def _dual_newton_step(lam, x, grad, aux, P, Q, alfa, beta, c, d):
    """The projected Newton direction of :func:`dual_subsolv` at ``lam``: the Newton step of W
    on the multipliers not pinned at 0 (zero on the pinned ones)."""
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
    eye = torch.eye(Ha.shape[0], dtype=lam.dtype, device=lam.device)
    step[act] = torch.linalg.solve(Ha + ridge * eye, grad[act])
    return step


def primal_dual_subsolv(low, upp, alfa, beta, p0, q0, P, Q, a0, a, b, c, d, epsimin=1e-7):
    """Svanberg's primal–dual interior-point ``subsolv`` for the problem of :func:`subsolv`.

    A port of Svanberg's MATLAB ``subsolv`` kept as one function, step for step as his, so
    that it can be read against the reference (hence longer than the package's other functions).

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
