"""Stress measures (torchfem.stress) and the polynomial / domain-restricted density filter:
closed forms, bounds, and gradients through the FE solve (densities and node coordinates)."""

import math

import pytest
import torch

from torchfem import Elasticity, Grid, Isotropic, Mesh
from torchfem.errors import TorchFEMError
from torchfem.filters import DensityFilter
from torchfem.quantities import von_mises
from torchfem.stress import (
    AdaptiveNormalization,
    AugmentedLagrangian,
    aggregate,
    j2,
    polynomial_vanishing,
    relaxation,
)

D = torch.float64


def test_j2_closed_forms():
    """Uniaxial σ: J2 = σ²/3 (von Mises = σ); pure shear τ: J2 = τ² (von Mises = √3 τ)."""
    s = torch.tensor([[7.0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 2.0]], dtype=D)
    torch.testing.assert_close(j2(s), torch.tensor([49 / 3, 4.0], dtype=D))
    torch.testing.assert_close(von_mises(s[:, [0, 1, 5]]), torch.tensor([7, 2 * 3**0.5], dtype=D))


@pytest.mark.parametrize("kind", ["qp", "epsilon"])
def test_relaxation_ends_and_finite_slope(kind):
    """η(0) = 0, η(1) = 1, increasing, and a finite gradient at 0 (x^q with q < 1 has none)."""
    x = torch.linspace(0, 1, 101, dtype=D, requires_grad=True)
    eta = relaxation(x, kind, q=0.5, eps=0.2)
    assert float(eta[0].detach()) == 0 and abs(float(eta[-1].detach()) - 1) < 1e-14
    assert bool((eta.diff() > 0).all())
    (g,) = torch.autograd.grad(eta.sum(), x)
    assert bool(torch.isfinite(g).all())
    assert float(g[0]) < 40  # qp: q δ^(q-1) / scale ≈ 16; epsilon: 1/ε = 5
    with pytest.raises(TorchFEMError, match="0 < q <= 1"):
        relaxation(x, "qp", q=1.5)


def test_epsilon_relaxation_is_cheng_guo():
    """σ η(x) ≤ σ_lim ⇔ x (σ/σ_lim − 1) ≤ ε (1 − x) (Cheng & Guo 1997)."""
    x = torch.rand(200, dtype=D)
    r = 0.2 + 3 * torch.rand(200, dtype=D)  # σ / σ_lim
    eps = 0.2
    lhs = r * relaxation(x, "epsilon", eps=eps) <= 1
    rhs = x * (r - 1) <= eps * (1 - x)
    assert bool((lhs == rhs).all())


def test_aggregates_bound_the_maximum():
    v = torch.rand(1000, dtype=D) * 1.2
    top = float(v.max())
    assert float(aggregate(v, "pnorm", p=8)) >= top
    assert float(aggregate(v, "pmean", p=8)) <= top
    ks = float(aggregate(v, "ks", rho=50))
    assert top <= ks <= top + math.log(1000) / 50
    # p → ∞ and ρ → ∞ approach the maximum
    assert abs(float(aggregate(v, "pnorm", p=64)) - top) < 0.15 * top
    assert abs(float(aggregate(v, "ks", rho=1000)) - top) < 0.01


def test_adaptive_normalization_recovers_the_maximum():
    """With α = 1, c · aggregate equals the maximum it was updated with (Le et al. 2010)."""
    v = torch.rand(500, dtype=D)
    norm = AdaptiveNormalization(alpha=1.0)
    pn = float(aggregate(v, "pnorm", p=8))
    c = norm.update(float(v.max()), pn)
    assert abs(c * pn - float(v.max())) < 1e-12
    with pytest.raises(TorchFEMError):
        AdaptiveNormalization(alpha=0.0)


def test_augmented_lagrangian_closed_form_and_update():
    """P = (1/n) Σ λh + μ/2 h², h = max(g, −λ/μ); λ ← λ + μ h stays ≥ 0."""
    g = torch.tensor([0.3, -0.2, 0.0, -2.0], dtype=D, requires_grad=True)
    al = AugmentedLagrangian(4, mu0=10.0, mu_max=11.0, alpha=1.2)
    al.lam = torch.tensor([0.0, 1.0, 0.5, 3.0], dtype=D)
    h = torch.maximum(g.detach(), -al.lam / 10)
    expected = float((al.lam * h + 5 * h**2).sum() / 4)
    assert abs(float(al(g).detach()) - expected) < 1e-14
    (dg,) = torch.autograd.grad(al(g), g)
    active = g.detach() >= -al.lam / 10
    torch.testing.assert_close(dg, torch.where(active, (al.lam + 10 * h) / 4, 0 * h))
    lam = al.update(g)
    assert bool((lam >= 0).all()) and al.mu == 11.0  # μ capped at mu_max
    torch.testing.assert_close(lam, al.lam)


def test_polynomial_vanishing_sign():
    r = torch.tensor([0.5, 1.0, 1.5], dtype=D)
    g = polynomial_vanishing(r, torch.tensor([1.0, 1.0, 0.0], dtype=D))
    assert float(g[0]) < 0 and float(g[1]) == 0 and float(g[2]) == 0  # vanishes with the cell


def _cantilever(n=(6, 3)):
    fe = Elasticity(Grid(n), Isotropic(E=1.0, nu=0.3))
    fe.fix(box=([0, 0], [0, n[1]]))
    fe.add_force(box=([n[0], 0], [n[0], 0]), force=[0.0, -1.0])
    return fe


def test_relaxed_stress_aggregate_gradcheck_in_densities():
    """The p-norm of qp-relaxed solid von Mises stresses through the solve's adjoint."""
    fe = _cantilever()
    x0 = 0.3 + 0.6 * torch.rand(fe.mesh.n_cells, dtype=D)

    def f(x):
        sol = fe.solve(1e-3 + x**3)
        vm = sol.von_mises(solid=True)[0, :, 0]
        return aggregate(relaxation(x, "qp", q=0.8) * vm, "pnorm", p=6)

    assert torch.autograd.gradcheck(f, (x0.requires_grad_(True),), eps=1e-6, atol=1e-7)


def test_stress_aggregate_gradcheck_in_node_coordinates():
    """The KS aggregate of von Mises stresses (Gauss points) is differentiable in the nodes."""
    grid = Grid((3, 2))
    mesh = Mesh(grid.nodes.clone(), grid.cells.clone(), cell_type=grid.cell_type)
    fe = Elasticity(mesh, Isotropic(E=1.0, nu=0.3))
    fe.fix(box=([0, 0], [0, 2]))
    fe.add_force(box=([3, 0], [3, 0]), force=[0.0, -1.0])
    nodes = (mesh.nodes + 0.05 * torch.rand_like(mesh.nodes)).requires_grad_(True)

    def f(y):
        return aggregate(fe.solve(nodes=y).von_mises("gauss").reshape(-1), "ks", rho=2.0)

    assert torch.autograd.gradcheck(f, (nodes,), eps=1e-6, atol=1e-7)


def _brute_weights(grid, r, q, inside):
    c = grid.centroids().to(D)
    d = torch.cdist(c, c)
    H = r * torch.clamp(1 - d / r, min=0) ** q
    m = inside.to(D)
    return H * m[:, None] * m[None, :]


@pytest.mark.parametrize("shape", [(9, 7), (5, 4, 3)])
def test_polynomial_filter_with_a_domain_matches_brute_force(shape):
    grid = Grid(shape, cell_size=0.5)
    inside = torch.rand(grid.n_cells) > 0.3
    x = torch.rand(grid.n_cells, dtype=D)
    H = _brute_weights(grid, 1.3, 3.0, inside)
    Hs = H.sum(1)
    expected = torch.where(inside, (H @ x) / torch.where(inside, Hs, 1.0), 0.0)
    got = DensityFilter(grid, 1.3, exponent=3.0, domain=inside)(x)
    torch.testing.assert_close(got, expected)
    f = DensityFilter(grid, 1.3, exponent=3.0, domain=inside)
    assert torch.autograd.gradcheck(f, (x.clone().requires_grad_(True),))


def test_large_stencils_by_fft_match_the_direct_convolution(monkeypatch):
    import torchfem.filters as filters

    grid = Grid((40, 30), cell_size=0.25)
    inside = torch.ones(grid.n_cells, dtype=torch.bool)
    inside[:100] = False
    x = torch.rand(grid.n_cells, dtype=D)
    fft = DensityFilter(grid, 2.0, exponent=2.0, domain=inside)  # a 17 × 17 stencil
    assert fft.kernel.numel() > filters.FFT_KERNEL_SIZE
    monkeypatch.setattr(filters, "FFT_KERNEL_SIZE", 10**9)
    direct = DensityFilter(grid, 2.0, exponent=2.0, domain=inside)
    torch.testing.assert_close(fft(x), direct(x), rtol=0, atol=1e-14)
    assert float(fft(torch.zeros_like(x)).min()) >= 0  # no negative round-off


def test_filter_domain_errors():
    with pytest.raises(TorchFEMError, match="domain"):
        DensityFilter(Grid((3, 3)), 1.5, domain=torch.zeros(9, dtype=torch.bool))
    with pytest.raises(TorchFEMError, match="exponent"):
        DensityFilter(Grid((3, 3)), 1.5, exponent=-1.0)
