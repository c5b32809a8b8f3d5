"""Subspace-projection optimizer (Musialski et al. 2016, §4.3) on analytic problems."""

import pytest
import torch

from torchfem.errors import TorchFEMError
from torchfem.optim.subspace import diagonal_dominance, least_norm_basis, minimize_properties


def test_least_norm_basis_is_pinv_times_gamma():
    J = torch.randn(3, 11)
    gamma = torch.tensor([2.0, 0.5, 7.0])
    B = least_norm_basis(J, gamma)
    torch.testing.assert_close(J @ B, torch.diag(gamma), atol=1e-12, rtol=0)
    torch.testing.assert_close(B, torch.linalg.pinv(J) * gamma, atol=1e-12, rtol=0)


def test_least_norm_basis_rejects_rank_deficient():
    J = torch.randn(2, 5)
    J[1] = 3 * J[0]
    with pytest.raises(TorchFEMError, match="rank-deficient"):
        least_norm_basis(J, torch.ones(2))


def test_diagonal_dominance_values():
    assert diagonal_dominance(torch.eye(4)) == 1.0
    G = torch.tensor([[1.0, -1.0], [0.0, 2.0]])
    assert diagonal_dominance(G) == pytest.approx((0.5 + 1.0) / 2)


class Counted:
    """φ(x) = A x + c (xᵀx) 1 + sin(x_0) e_0: k = 4 nonlinear properties of m = 24 parameters."""

    def __init__(self, m=24, k=4, seed=1):
        g = torch.Generator().manual_seed(seed)
        self.A = torch.randn(k, m, generator=g) / m**0.5
        self.calls = 0
        x_true = 0.8 * torch.randn(m, generator=g)
        self.targets = self(x_true).detach() + torch.tensor([3.0, 4.0, 5.0, 6.0])[:k]
        self.calls = 0

    def __call__(self, x):
        self.calls += 1
        phi = self.A @ x + 0.3 * (x * x).sum() + torch.tensor([3.0, 4.0, 5.0, 6.0])[: len(self.A)]
        return phi + torch.nn.functional.one_hot(torch.tensor(0), len(self.A)) * torch.sin(x[0])


@pytest.mark.parametrize(
    "method,subspace", [("lm", True), ("lm", False), ("qn", True), ("qn", False)]
)
def test_reaches_reachable_targets_and_counts_evaluations(method, subspace):
    prob = Counted()
    r = minimize_properties(
        prob,
        torch.zeros(24),
        targets=prob.targets,
        method=method,
        subspace=subspace,
        tol=1e-8,
        max_evals=2000,
        max_inner=200,
    )
    assert r.converged, r.reason
    rel = ((r.properties - prob.targets) / prob.targets).abs().max()
    assert rel <= 1e-8
    torch.testing.assert_close(prob(r.x).detach(), r.properties)
    assert r.n_full + r.n_sub == prob.calls - 1  # the check above is the one extra call
    if subspace:
        assert r.outer_iterations >= 1 and r.n_full == r.outer_iterations
        assert r.n_sub >= r.iterations >= 1  # every accepted step is one evaluation or more
    else:
        assert r.n_sub == 0 and r.outer_iterations == 0


def test_subspace_lm_needs_fewer_full_evaluations_than_full_lm():
    prob = Counted(m=48, k=4, seed=5)
    full = minimize_properties(
        prob, torch.zeros(48), targets=prob.targets, subspace=False, tol=1e-8
    )
    sub = minimize_properties(prob, torch.zeros(48), targets=prob.targets, subspace=True, tol=1e-8)
    assert full.converged and sub.converged
    assert sub.n_full < full.n_full


def test_square_rosenbrock_system():
    """k = m = 2: φ = (10 (x₁ − x₀²), x₀) with targets (0, 1) has the root (1, 1)."""
    phi = lambda x: torch.stack([10 * (x[1] - x[0] ** 2), x[0]])
    r = minimize_properties(
        phi, torch.tensor([-1.2, 1.0]), targets=[0.0, 1.0], scales=[1.0, 1.0], tol=1e-10
    )
    assert r.converged
    torch.testing.assert_close(r.x, torch.tensor([1.0, 1.0]), atol=1e-9, rtol=0)


def test_general_objective_with_quasi_newton():
    """f(φ) = (φ₀ − 1)² + cosh(φ₁ − 2), φ = (aᵀx, bᵀx + 0.2 sin x₀): minimum f = 1 at φ = (1, 2)."""
    g = torch.Generator().manual_seed(2)
    a, b = torch.randn(10, generator=g), torch.randn(10, generator=g)
    phi = lambda x: torch.stack([a @ x, b @ x + 0.2 * torch.sin(x[0])])
    f = lambda p: (p[0] - 1) ** 2 + torch.cosh(p[1] - 2)
    for subspace in (True, False):
        r = minimize_properties(
            phi,
            torch.zeros(10),
            objective=f,
            scales=[1.0, 1.0],
            method="qn",
            subspace=subspace,
            tol=1e-14,
            gtol=1e-9,
            max_outer=100,
            max_evals=2000,
        )
        assert r.converged, r.reason
        torch.testing.assert_close(r.properties, torch.tensor([1.0, 2.0]), atol=1e-8, rtol=0)
        assert r.objective == pytest.approx(1.0, abs=1e-14)


def test_recentre_hook_is_called_each_outer_iteration():
    prob = Counted(m=12, k=2)
    seen = []

    def recentre(x):
        seen.append(x.clone())
        return x

    r = minimize_properties(
        prob, torch.zeros(12), targets=prob.targets, recentre=recentre, tol=1e-10
    )
    assert r.converged
    assert len(seen) == r.outer_iterations


def test_clear_errors():
    phi = lambda x: torch.stack([x.sum(), (x * x).sum()])
    x0 = torch.ones(3)
    with pytest.raises(TorchFEMError, match="method"):
        minimize_properties(phi, x0, targets=[1.0, 1.0], method="sgd")
    with pytest.raises(TorchFEMError, match="least-squares"):
        minimize_properties(phi, x0, objective=lambda p: p.sum(), scales=[1, 1])
    with pytest.raises(TorchFEMError, match="scales"):
        minimize_properties(phi, x0, targets=[0.0, 1.0])
    with pytest.raises(TorchFEMError, match="targets must have shape"):
        minimize_properties(phi, x0, targets=[1.0, 1.0, 1.0])
    with pytest.raises(TorchFEMError, match="tau"):
        minimize_properties(phi, x0, targets=[1.0, 1.0], tau=1.5)


def test_transported_curvature_is_the_change_of_variables():
    """Where the basis changes, dφ = G_old dβ_old = G_new dβ_new, so the quadratic model
    ½ dβᵀ H⁻¹ dβ must be the same function of dφ before and after: H_new = T H Tᵀ with
    T = G_new⁻¹ G_old."""
    from torchfem.optim.subspace import _transport

    g = torch.Generator().manual_seed(4)
    L = torch.randn(3, 3, generator=g)
    H = L @ L.T + 0.1 * torch.eye(3)
    G_old = torch.eye(3) + 0.4 * torch.randn(3, 3, generator=g)
    G_new = torch.diag(torch.tensor([2.0, 0.5, 3.0]))
    H_new = _transport(H, G_old, G_new)
    d_old = torch.randn(3, generator=g)
    d_new = torch.linalg.solve(G_new, G_old @ d_old)
    q_old = d_old @ torch.linalg.solve(H, d_old)
    q_new = d_new @ torch.linalg.solve(H_new, d_new)
    assert float(q_new) == pytest.approx(float(q_old), rel=1e-12)
    # a property without gradient in the new subspace: its β keeps the mean curvature scale
    G_new[1, 1] = 0.0
    H_new = _transport(H, G_old, G_new)
    mean_scale = 0.5 * float(H_new[0, 0] + H_new[2, 2])  # the reached coordinates' mean
    assert float(H_new[1, 1]) == pytest.approx(mean_scale, rel=1e-14)
    assert float(H_new[1, [0, 2]].abs().max()) == 0.0
    assert bool((torch.linalg.eigvalsh(H_new) > 0).all())


def test_objective_without_interior_minimum_converges_in_subspaces():
    """φ = A atan(x + o) saturates like walls at their bounds; f = φ₀² + φ₁² + 0.05 φ₂ has no
    interior minimum (φ₂ keeps falling as x grows), so ∇f → 0 only in the limit and every
    subspace decorrelates after a few steps. With the curvature carried across outer
    iterations and the relative-decrease stop the subspace run converges at the defaults, as
    low as full-space BFGS; without them it ended rank-deficient and unconverged."""
    m = 30
    g = torch.Generator().manual_seed(3)
    A = torch.randn(3, m, generator=g)
    off = torch.randn(m, generator=g)
    phi = lambda x: A @ torch.atan(x + off) + torch.tensor([0.5, -0.3, 0.0])
    f = lambda p: p[0] ** 2 + p[1] ** 2 + 0.05 * p[2]
    runs = {
        sub: minimize_properties(
            phi,
            torch.zeros(m),
            objective=f,
            scales=[1.0] * 3,
            method="qn",
            subspace=sub,
            tol=1e-6,
            max_evals=300,
        )  # fmt: skip
        for sub in (True, False)
    }
    for r in runs.values():
        assert r.converged and r.reason == "tolerance", r.reason
        assert r.n_full + r.n_sub < 300
    assert runs[True].objective <= runs[False].objective + 1e-6
    assert runs[True].outer_iterations > 1
