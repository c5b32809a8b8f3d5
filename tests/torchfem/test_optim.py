"""OC, MMA and GCMMA on problems with known optima; KKT residuals; state_dict resume."""

import copy
import math

import numpy as np
import pytest
import torch
from scipy.optimize import minimize

from torchfem import TorchFEMError
from torchfem.optim import GCMMA, MMA, OC
from torchfem.optim.mma import kkt_residual

W = torch.tensor([61.0, 37.0, 19.0, 7.0, 1.0])


def cantilever():
    """Svanberg (1987) §6: five hollow square segments, min weight s.t. a tip-deflection bound."""
    x = torch.full((5,), 5.0, requires_grad=True)
    return x, lambda: (0.0624 * x.sum(), (W / x**3).sum() - 1)


@pytest.mark.parametrize("cls", [MMA, GCMMA])
def test_svanberg_cantilever(cls):
    x, closure = cantilever()
    opt = cls([x], lower=1.0, upper=10.0)
    for _ in range(40):
        opt.step(closure)
    # Svanberg 1987, Table: optimum 1.340 at x = (6.016, 5.309, 4.494, 3.502, 2.153)
    assert abs(float(0.0624 * x.detach().sum()) - 1.33996) < 1e-4
    np.testing.assert_allclose(x.detach(), [6.016, 5.309, 4.494, 3.502, 2.153], atol=2e-3)
    assert opt.last["kkt"] < 1e-5
    assert float((W / x.detach() ** 3).sum() - 1) < 1e-6


def test_mma_projection_onto_halfplane_multiplier():
    """min |x - (3, 3)|² s.t. x1 + x2 <= 4: x* = (2, 2), lambda* = 2."""
    x = torch.tensor([0.5, 4.0], requires_grad=True)
    opt = MMA([x], lower=0.0, upper=5.0)
    for _ in range(40):
        opt.step(lambda: ((x - 3).square().sum(), (x.sum() - 4).reshape(1)))
    torch.testing.assert_close(x.detach(), torch.tensor([2.0, 2.0]), atol=1e-6, rtol=0)
    assert abs(float(opt.last["multipliers"][0]) - 2.0) < 1e-4
    assert opt.last["kkt"] < 1e-6


def test_mma_bound_active_and_circle():
    """min -x1 - 2 x2 s.t. x1² + x2² <= 1, x1 <= 0.3: x* = (0.3, sqrt(0.91))."""
    x = torch.tensor([0.1, 0.1], requires_grad=True)
    opt = MMA([x], lower=torch.tensor([0.0, 0.0]), upper=torch.tensor([0.3, 2.0]))
    for _ in range(60):
        opt.step(lambda: (-x[0] - 2 * x[1], x.square().sum() - 1))
    torch.testing.assert_close(x.detach(), torch.tensor([0.3, math.sqrt(0.91)]), atol=1e-6, rtol=0)
    # stationarity in x2: -2 + 2 lam x2 = 0
    assert abs(float(opt.last["multipliers"][0]) - 1 / math.sqrt(0.91)) < 1e-4


def toy2():
    """Svanberg's GCMMA toy problem: two non-convex (for the feasible set) ball constraints."""
    x = torch.tensor([4.0, 3.0, 2.0], requires_grad=True)

    def closure():
        g1 = (x[0] - 5) ** 2 + (x[1] - 2) ** 2 + (x[2] - 1) ** 2 - 9
        g2 = (x[0] - 3) ** 2 + (x[1] - 4) ** 2 + (x[2] - 3) ** 2 - 9
        return x.square().sum(), torch.stack([g1, g2])

    return x, closure


def test_gcmma_and_mma_two_constraints_against_slsqp():
    cons = [
        {
            "type": "ineq",
            "fun": lambda v: 9 - ((v[0] - 5) ** 2 + (v[1] - 2) ** 2 + (v[2] - 1) ** 2),
        },
        {
            "type": "ineq",
            "fun": lambda v: 9 - ((v[0] - 3) ** 2 + (v[1] - 4) ** 2 + (v[2] - 3) ** 2),
        },
    ]
    ref = minimize(
        lambda v: v @ v, [4.0, 3.0, 2.0], bounds=[(0, 5)] * 3, constraints=cons, tol=1e-12
    )
    assert ref.success
    for cls in (GCMMA, MMA):
        x, closure = toy2()
        opt = cls([x], lower=0.0, upper=5.0)
        for _ in range(50):
            opt.step(closure)
        np.testing.assert_allclose(x.detach(), ref.x, atol=1e-5)
        assert opt.last["kkt"] < 1e-5


def test_gcmma_inner_loop_makes_steps_conservative():
    """From a far start MMA's plain approximation overshoots; GCMMA's inner loop corrects it and
    the objective decreases monotonically among feasible iterates. Without inner iterations
    (``max_inner=0``: the plain approximation) steps are not conservative and f rises."""

    def run(max_inner):
        x = torch.tensor([0.2], requires_grad=True)
        opt = GCMMA([x], lower=0.0, upper=10.0, max_inner=max_inner)
        values, conservative = [], []
        for _ in range(25):
            values.append(float(opt.step(lambda: ((x[0] - 7) ** 4 - 3 * x[0], None))))
            conservative.append(opt.last["conservative"])
        return x, values, conservative

    x, values, conservative = run(15)
    assert all(conservative)
    assert all(b <= a + 1e-6 for a, b in zip(values, values[1:], strict=False))
    xstar = 7 + (3 / 4) ** (1 / 3)
    assert abs(float(x.detach()) - xstar) < 1e-4
    _, plain, plain_conservative = run(0)
    assert sum(plain_conservative) < 25 // 2
    assert any(b > a + 1.0 for a, b in zip(plain, plain[1:], strict=False))


def test_oc_reciprocal_weights():
    """min Σ w_i / x_i s.t. Σ x_i <= V: x_i ∝ sqrt(w_i) (Lagrange)."""
    w = torch.tensor([1.0, 4.0, 9.0, 16.0])
    x = torch.full((4,), 0.25, requires_grad=True)
    opt = OC([x], lower=1e-3, upper=1.0, move=0.2, tol=1e-9)
    for _ in range(100):
        opt.step(lambda: ((w / x).sum(), x.sum() - 1.0))
    expected = w.sqrt() / w.sqrt().sum()
    torch.testing.assert_close(x.detach(), expected, atol=1e-6, rtol=0)
    # KKT: dc/dx + lam dv/dx = 0 with lam = multiplier at the end
    grad = -w / x.detach() ** 2
    lam = torch.tensor([opt.last["multiplier"]])
    assert kkt_residual(x.detach(), 1e-3, 1.0, grad, torch.zeros(1), torch.ones(1, 4), lam) < 1e-4


def test_oc_respects_bounds_and_move():
    x = torch.full((3,), 0.5, requires_grad=True)
    w = torch.tensor([1.0, 100.0, 1e4])
    opt = OC([{"params": [x], "lower": torch.tensor([0.0, 0.2, 0.0]), "upper": 0.6}], move=0.05)
    opt.step(lambda: ((w / x).sum(), x.sum() - 1.0))
    assert float((x.detach() - 0.5).abs().max()) <= 0.05 + 1e-15
    assert (x.detach() <= 0.6).all() and float(x.detach()[1]) >= 0.2


@pytest.mark.parametrize("cls, options", [(OC, {"move": 0.3}), (MMA, {}), (GCMMA, {}),
                                          (GCMMA, {"raa_memory": 0.5})])  # fmt: skip
def test_state_dict_resume_is_exact(cls, options):
    def make():
        x = torch.full((5,), 5.0, requires_grad=True)
        opt = cls([x], lower=1.0, upper=10.0, **options)
        return x, opt

    def closure_for(x):
        if cls is OC:
            return lambda: ((W / x).sum(), x.sum() - 20.0)
        return lambda: (0.0624 * x.sum(), (W / x**3).sum() - 1)

    x, opt = make()
    for _ in range(6):
        opt.step(closure_for(x))
    saved_x, saved_state = x.detach().clone(), copy.deepcopy(opt.state_dict())
    for _ in range(6):
        opt.step(closure_for(x))
    x2, opt2 = make()
    with torch.no_grad():
        x2.copy_(saved_x)
    opt2.load_state_dict(saved_state)
    for _ in range(6):
        opt2.step(closure_for(x2))
    torch.testing.assert_close(x2.detach(), x.detach(), rtol=0, atol=0)


def test_several_parameters_and_groups():
    a = torch.tensor([2.0], requires_grad=True)
    b = torch.tensor([[2.0, 2.0]], requires_grad=True)
    opt = MMA([{"params": [a], "upper": 3.0}, {"params": [b], "upper": 5.0}], lower=0.0)
    for _ in range(40):
        opt.step(lambda: ((a - 4).square().sum() + (b - 4).square().sum(), a.sum() + b.sum() - 6))
    # a is capped at 3; the rest shares the remaining budget
    torch.testing.assert_close(a.detach(), torch.tensor([2.0]), atol=1e-5, rtol=0)
    torch.testing.assert_close(b.detach(), torch.tensor([[2.0, 2.0]]), atol=1e-5, rtol=0)


def test_errors():
    x = torch.ones(2, requires_grad=True)
    with pytest.raises(TorchFEMError, match="closure"):
        MMA([x], lower=0.0, upper=2.0).step(None)
    with pytest.raises(TorchFEMError, match="exactly one constraint"):
        OC([x]).step(lambda: (x.sum(), torch.stack([x[0], x[1]])))
    with pytest.raises(TorchFEMError, match="lower < upper"):
        MMA([x], lower=1.0, upper=1.0).step(lambda: (x.sum(), x[0]))
    with pytest.raises(TorchFEMError, match="not finite"):
        MMA([x], lower=0.0, upper=2.0).step(lambda: (x.sum() / 0.0, x[0]))


def test_non_finite_gradient_names_the_constraint_and_entries():
    """sqrt(x - 1) at x = 1 has an infinite derivative: only constraint 1, entries 1 and 2."""
    x = torch.ones(4, requires_grad=True)

    def closure():
        return x.square().sum(), [x.sum() - 1, torch.sqrt(x[1:3] - 1).sum()]

    msg = r"^the gradient of constraint 1 is not finite in 2 of 4 entries \(x\[1\], x\[2\]\)$"
    with pytest.raises(TorchFEMError, match=msg):
        MMA([x], lower=0.0, upper=2.0).step(closure)
    # as one tensor the constraints share a graph: the message says so
    with pytest.raises(TorchFEMError, match="constraint 0 .* constraint 1 .* as a list"):
        MMA([x], lower=0.0, upper=2.0).step(lambda: (closure()[0], torch.stack(closure()[1])))
    # the objective, and entries of a second parameter (counted, the first five shown)
    y = torch.ones(2, 7, requires_grad=True)
    with pytest.raises(
        TorchFEMError,
        match=r"objective is not finite in 7 of 18 entries "
        r"\(params\[1\]\[1, 0\], params\[1\]\[1, 1\], .*params\[1\]\[1, 4\], …\)$",
    ):
        GCMMA([x, y], lower=0.0, upper=2.0).step(lambda: (torch.sqrt(y[1] - 1).sum(), x[0]))


def test_non_finite_value_names_the_function():
    x = torch.ones(2, requires_grad=True)
    with pytest.raises(TorchFEMError, match=r"^constraint 1 is not finite \(1: nan\)$"):
        OC([x]).step(lambda: (x.sum(), [x[0] - 1, x[1] * float("nan")]))
    with pytest.raises(TorchFEMError, match=r"^the objective is not finite \(inf\)$"):
        MMA([x], lower=0.0, upper=2.0).step(lambda: (x.sum() / 0.0, x[0]))
