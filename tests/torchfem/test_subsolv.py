"""The MMA subproblem solvers: the dual projected Newton method against SLSQP, the primal–dual
interior-point method and the subproblem's KKT conditions."""

import numpy as np
import pytest
import torch
from scipy.optimize import minimize

from torchfem.optim.mma import _approximation
from torchfem.optim.subproblem import dual_subsolv, primal_dual_subsolv, subsolv


def subproblem(n, m=2, g=(0.002, -0.01), seed=0):
    """A topology-like subproblem: a compliance-like constraint (dg < 0), a volume constraint
    (dg > 0), gradients of size 1/n, asymptotes ±0.5 and move limits 0.3 around x."""
    gen = torch.Generator().manual_seed(seed)
    x = torch.rand(n, generator=gen, dtype=torch.float64) * 0.8 + 0.1
    low, upp = x - 0.5, x + 0.5
    alfa = torch.clamp(torch.maximum(low + 0.1 * (x - low), x - 0.3), min=0)
    beta = torch.clamp(torch.minimum(upp - 0.1 * (upp - x), x + 0.3), max=1)
    df0 = torch.randn(n, generator=gen, dtype=torch.float64) / n
    rows = [-3 * torch.rand(n, generator=gen, dtype=torch.float64) / n, torch.full((n,), 1 / n)]
    dg = torch.stack(rows[:m])
    zeros, ones = torch.zeros(n, dtype=torch.float64), torch.ones(n, dtype=torch.float64)
    raa = torch.full((m,), 1e-5, dtype=torch.float64)
    p0, q0, P, Q = _approximation(x, low, upp, zeros, ones, df0, dg, 1e-5, raa)
    b = P @ (1 / (upp - x)) + Q @ (1 / (x - low)) - torch.tensor(g[:m], dtype=torch.float64)
    c = torch.full((m,), 1000.0, dtype=torch.float64)
    return low, upp, alfa, beta, p0, q0, P, Q, b, c, torch.ones(m, dtype=torch.float64)


def objective(sp, x, y):
    low, upp, _, _, p0, q0, *_rest = sp
    c, d = sp[9], sp[10]
    return float(p0 @ (1 / (upp - x)) + q0 @ (1 / (x - low)) + (c * y + d * y * y / 2).sum())


def kkt(sp, x, y, lam):
    """Max violation of the subproblem's KKT conditions (with z = 0, a = 0)."""
    low, upp, alfa, beta, p0, q0, P, Q, b, c, d = sp
    g = P @ (1 / (upp - x)) + Q @ (1 / (x - low)) - y - b
    up, down = (p0 + P.T @ lam) / (upp - x) ** 2, (q0 + Q.T @ lam) / (x - low) ** 2
    grad, scale = up - down, float(up.abs().max())  # relative to the size of its terms
    proj = torch.clamp(x - grad / scale, min=alfa, max=beta) - x  # bound-projected stationarity
    ystat = torch.where(y > 0, c + d * y - lam, torch.clamp(lam - c, min=0))
    parts = [proj, torch.clamp(g, min=0), (lam * g).abs(), torch.clamp(-lam, min=0), ystat]
    return float(torch.cat(parts).abs().max())


def test_dual_matches_slsqp_on_a_small_subproblem():
    sp = subproblem(8)
    low, upp, alfa, beta, p0, q0, P, Q, b, c, d = sp
    x, y, z, lam, ok = dual_subsolv(*sp)
    assert ok and float(z) == 0.0 and bool((y == 0).all())

    def f(v):
        return float(p0.numpy() @ (1 / (upp.numpy() - v)) + q0.numpy() @ (1 / (v - low.numpy())))

    cons = {
        "type": "ineq",
        "fun": lambda v: (
            b.numpy() - (P.numpy() @ (1 / (upp.numpy() - v))) - Q.numpy() @ (1 / (v - low.numpy()))
        ),
    }
    ref = minimize(
        f, 0.5 * (alfa + beta).numpy(), method="SLSQP", constraints=[cons],
        bounds=list(zip(alfa.numpy(), beta.numpy(), strict=True)),
        options={"ftol": 1e-15, "maxiter": 500},
    )  # fmt: skip
    assert ref.success
    np.testing.assert_allclose(x.numpy(), ref.x, atol=1e-6)
    assert kkt(sp, x, y, lam) < 1e-8


@pytest.mark.parametrize("n", [50, 5000])
def test_dual_and_primal_dual_agree(n):
    sp = subproblem(n)
    low, upp, alfa, beta, p0, q0, P, Q, b, c, d = sp
    a = torch.zeros(2, dtype=torch.float64)
    xd, yd, _, lamd, ok = dual_subsolv(*sp)
    xp, yp, _, lamp = primal_dual_subsolv(low, upp, alfa, beta, p0, q0, P, Q, 1.0, a, b, c, d)
    assert ok
    # both solve the same convex problem; the dual is exact at active bounds, the barrier
    # method is within its final barrier parameter, so the dual's objective is not worse
    fd, fp = objective(sp, xd, yd), objective(sp, xp, yp)
    # measured at n = 5000 (the larger gap: gradients of size 1/n against epsimin = 1e-7):
    # objectives 3.8e-5 apart relative, multipliers 3.4e-3, mean |Δx| 2.9e-4
    assert fd <= fp + 1e-9 and abs(fd - fp) < 1e-4 * abs(fp)
    assert kkt(sp, xd, yd, lamd) < 1e-8
    torch.testing.assert_close(lamd, lamp, rtol=1e-2, atol=1e-6)
    assert float((xd - xp).abs().mean()) < 1e-3


def test_infeasible_subproblem_uses_the_artificial_variables():
    """The compliance-like constraint cannot be met within the move limits: y > 0, λ = c + d y."""
    sp = subproblem(200, g=(5.0, -0.01))
    x, y, z, lam, ok = dual_subsolv(*sp)
    assert ok and float(y[0]) > 0
    torch.testing.assert_close(lam[0], sp[9][0] + sp[10][0] * y[0])
    assert kkt(sp, x, y, lam) < 1e-8
    low, upp, alfa, beta, p0, q0, P, Q, b, c, d = sp
    xp, yp, _, _ = primal_dual_subsolv(
        low, upp, alfa, beta, p0, q0, P, Q, 1.0, torch.zeros(2, dtype=torch.float64), b, c, d
    )
    assert objective(sp, x, y) <= objective(sp, xp, yp) + 1e-9


def test_unconstrained_and_nonzero_a():
    """m = 0: x is the closed-form minimizer; a ≠ 0 goes to the primal–dual method."""
    low, upp, alfa, beta, p0, q0, *_ = subproblem(30)
    empty = torch.zeros(0, dtype=torch.float64)
    x, y, z, lam = subsolv(
        low, upp, alfa, beta, p0, q0, torch.zeros(0, 30, dtype=torch.float64),
        torch.zeros(0, 30, dtype=torch.float64), 1.0, empty, empty, empty, empty,
    )  # fmt: skip
    xs = low + (upp - low) * q0.sqrt() / (p0.sqrt() + q0.sqrt())
    torch.testing.assert_close(x, torch.clamp(xs, min=alfa, max=beta))
    sp = subproblem(30)
    low, upp, alfa, beta, p0, q0, P, Q, b, c, d = sp
    a = torch.tensor([0.5, 0.0], dtype=torch.float64)
    x, y, z, lam = subsolv(low, upp, alfa, beta, p0, q0, P, Q, 1.0, a, b, c, d)
    x2, y2, z2, lam2 = primal_dual_subsolv(low, upp, alfa, beta, p0, q0, P, Q, 1.0, a, b, c, d)
    torch.testing.assert_close(x, x2)


def test_warm_start_from_the_multipliers():
    """Started at the solution's multipliers the dual iteration is done before its first Newton
    step (the optimizers pass the previous step's multipliers); from the default start one
    iteration is not enough. The solution does not depend on the start."""
    sp = subproblem(400)
    x, y, z, lam, ok = dual_subsolv(*sp)
    assert ok
    xw, yw, _, lamw, okw = dual_subsolv(*sp, max_iter=1, lam0=lam)
    assert okw
    torch.testing.assert_close(xw, x, rtol=0, atol=0)
    torch.testing.assert_close(lamw, lam, rtol=0, atol=0)
    assert not dual_subsolv(*sp, max_iter=1)[4]
    # from any other start it converges to the same point
    x2, _, _, lam2, ok2 = dual_subsolv(*sp, lam0=10 * lam + 1)
    assert ok2
    torch.testing.assert_close(x2, x, rtol=0, atol=1e-9)
    torch.testing.assert_close(lam2, lam, rtol=1e-7, atol=1e-12)


def test_optimizers_keep_the_multipliers_in_their_state():
    from torchfem.optim import GCMMA, MMA

    for cls in (MMA, GCMMA):
        x = torch.tensor([0.5, 4.0], dtype=torch.float64, requires_grad=True)
        opt = cls([x], lower=0.0, upper=5.0)
        for _ in range(3):
            opt.step(lambda x=x: ((x - 3).square().sum(), (x.sum() - 4).reshape(1)))
        saved = opt.state_dict()["state"][0]["multipliers"]
        torch.testing.assert_close(saved, opt.last["multipliers"], rtol=0, atol=0)
        assert opt._lam0(1) is opt.state[x]["multipliers"]
