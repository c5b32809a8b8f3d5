"""Periodic homogenization: closed forms (all-solid cell, laminates), the Hashin–Shtrikman bounds,
Dong et al.'s published grid lattice, the self-adjoint gradient, and the symmetry projections."""

import numpy as np
import pytest
import torch

from torchfem import TorchFEMError
from torchfem.homogenization import fit_symmetry, homogenize, symmetry_fits
from torchfem.materials import Cubic, Isotropic, Orthotropic


def _base(E, nu, dim, plane="stress"):
    return Isotropic(E, nu).voigt(dim, plane)[0]


@pytest.mark.parametrize("shape, plane", [((4, 6), "stress"), ((5, 4), "strain"), ((3, 4, 3), "")])
def test_all_solid_cell_is_the_base_material(shape, plane):
    C = homogenize(torch.ones(shape), E=2.5, nu=0.3, plane=plane or "stress")
    torch.testing.assert_close(
        C, _base(2.5, 0.3, len(shape), plane or "stress"), rtol=1e-12, atol=1e-12
    )


def _laminate(Cs, fractions, normal):
    """Exact effective tensor of layers with normal ``normal`` (0-based axis): the stresses on the
    layer plane (σ_nn and the shears with n) and the in-plane strains are continuous."""
    nv = Cs[0].shape[0]
    if nv == 3:
        N = [normal, 2]
    else:
        N = [normal] + [3 + k for k in range(3) if k != normal]
    T = [i for i in range(nv) if i not in N]
    avg = lambda fs: sum(f * g for f, g in zip(fractions, fs, strict=True))  # noqa: E731
    inv = [torch.linalg.inv(C[N][:, N]) for C in Cs]
    CNN = torch.linalg.inv(avg(inv))
    TN = avg([C[T][:, N] @ i for C, i in zip(Cs, inv, strict=True)])
    NT = avg([i @ C[N][:, T] for C, i in zip(Cs, inv, strict=True)])
    TT = avg([C[T][:, T] - C[T][:, N] @ i @ C[N][:, T] for C, i in zip(Cs, inv, strict=True)])
    out = torch.zeros(nv, nv)
    out[np.ix_(N, N)] = CNN
    out[np.ix_(T, N)] = TN @ CNN
    out[np.ix_(N, T)] = CNN @ NT
    out[np.ix_(T, T)] = TT + TN @ CNN @ NT
    return out


@pytest.mark.parametrize("dim, normal", [(2, 0), (2, 1), (3, 0), (3, 2)])
def test_laminate_matches_the_closed_form(dim, normal):
    n = 6
    layers = torch.tensor([1.0, 0.0, 0.3, 1.0, 0.7, 0.0])  # solid fractions of the layers
    shape = [n if a == normal else (4 if dim == 2 else 3) for a in range(dim)]
    view = [n if a == normal else 1 for a in range(dim)]
    x = layers.reshape(view).expand(shape).contiguous()
    E, nu, void_E = 3.0, 0.3, 0.05
    C = homogenize(x, E=E, nu=nu, void_E=void_E)
    Cs = [_base(void_E + float(v) * (E - void_E), nu, dim) for v in layers]
    expected = _laminate(Cs, [1.0 / n] * n, normal)
    torch.testing.assert_close(C, expected, rtol=1e-9, atol=1e-9 * float(C.abs().max()))


def _hs_bounds(dim, K, G, f):
    """Hashin–Shtrikman bounds (lower, upper) of bulk and shear for two isotropic phases
    (stiff first) with volume fractions f: 3D, and 2D plane strain (area bulk modulus)."""

    def bound(a, b, fa, fb):  # reference phase a
        Ka, Ga, Kb, Gb = K[a], G[a], K[b], G[b]
        if dim == 3:
            Kb_ = Ka + fb / (1 / (Kb - Ka) + 3 * fa / (3 * Ka + 4 * Ga))
            Gb_ = Ga + fb / (1 / (Gb - Ga) + 6 * fa * (Ka + 2 * Ga) / (5 * Ga * (3 * Ka + 4 * Ga)))
        else:
            Kb_ = Ka + fb / (1 / (Kb - Ka) + fa / (Ka + Ga))
            Gb_ = Ga + fb / (1 / (Gb - Ga) + fa * (Ka + 2 * Ga) / (2 * Ga * (Ka + Ga)))
        return Kb_, Gb_

    upper = bound(0, 1, f[0], f[1])
    lower = bound(1, 0, f[1], f[0])
    return lower, upper


@pytest.mark.parametrize("shape", [(32, 32), (12, 12, 12)])
def test_random_two_phase_cells_lie_inside_the_hashin_shtrikman_bounds(shape):
    # correlated random cells (periodic Gaussian-smoothed noise, thresholded at fraction p):
    # uncorrelated voxel noise in 3D is held together by single-voxel bridges that one H8
    # per voxel makes too stiff (8³ at p = 0.6 gives K 8 % above the upper bound)
    from scipy.ndimage import gaussian_filter

    dim = len(shape)
    E, nu = 1.0, 0.3
    rng = np.random.default_rng(0)
    for p, E2 in [(0.3, 0.05), (0.6, 0.05), (0.6, 0.2)]:
        r = gaussian_filter(rng.random(shape), 1.0, mode="wrap")
        x = torch.tensor((r < np.quantile(r, p)).astype(float))
        C = homogenize(x, E=E, nu=nu, void_E=E2, plane="strain")
        fit = fit_symmetry(C, "isotropic")
        Cs = [_base(E, nu, dim, "strain"), _base(E2, nu, dim, "strain")]
        # the phases' bulk and shear moduli (2D: plane-strain area bulk modulus λ + μ)
        K = [float(c[0, 0] + (dim - 1) * c[0, 1]) / dim for c in Cs]
        G = [float(c[-1, -1]) for c in Cs]
        f = [float(x.mean()), 1 - float(x.mean())]
        (K_lo, G_lo), (K_hi, G_hi) = _hs_bounds(dim, K, G, f)
        Kh, Gh = fit.constants["K"], fit.constants["G"]
        assert K_lo < Kh < K_hi, (p, K_lo, Kh, K_hi)
        assert G_lo < Gh < G_hi, (p, G_lo, Gh, G_hi)
        # and clearly below the Voigt mean, which the HS upper bound improves on
        assert Kh < 0.97 * (f[0] * K[0] + f[1] * K[1])


def grid_lattice(n, radius=0.1):
    """Dong et al.'s grid lattice: three orthogonal bars of circular section through the cell's
    centre (a voxel is solid when its centre lies within ``radius`` of an axis)."""
    c = (np.arange(n) + 0.5) / n - 0.5
    X, Y, Z = np.meshgrid(c, c, c, indexing="ij")
    r2 = radius**2
    return ((Y**2 + Z**2 < r2) | (X**2 + Z**2 < r2) | (X**2 + Y**2 < r2)).astype(float)


def test_dong_grid_lattice_matches_the_published_tensor():
    # Dong, Tang & Zhao 2018 (the 169-line homogenization code), 40³ voxels, radius 0.1,
    # λ = 115.4, μ = 79.6: density 8.5 %, C11 = 7.1876, C12 = 0.3875, C44 = 0.1489
    lam, mu = 115.4, 79.6
    E, nu = mu * (3 * lam + 2 * mu) / (lam + mu), lam / (2 * (lam + mu))
    x = grid_lattice(40)
    assert abs(x.mean() - 0.085) < 6e-4
    # energy error ~ rtol²: 1e-4 gives C to ~1e-8 (checked against rtol 1e-8 in the benchmark);
    # "auto" is the periodic multigrid here (40³ halves to 5³)
    C = homogenize(x, E=E, nu=nu, rtol=1e-4)
    for (i, j), published in {(0, 0): 7.1876, (0, 1): 0.3875, (3, 3): 0.1489}.items():
        assert abs(float(C[i, j]) - published) <= 5e-5, ((i, j), float(C[i, j]))  # rounds to it
    fits = symmetry_fits(C)
    assert fits["class"] == "cubic" and fits["cubic"]["error"] < 1e-8


def test_batched_cells_equal_single_cells_and_direct_equals_cg():
    x = torch.rand(3, 5, 6)
    C = homogenize(x, dim=2)
    assert C.shape == (3, 3, 3)
    for k in range(3):
        torch.testing.assert_close(C[k], homogenize(x[k]), rtol=1e-12, atol=1e-14)
    y = torch.rand(4, 3, 4)
    torch.testing.assert_close(
        homogenize(y, void_E=1e-2, backend="pcg", rtol=1e-10),
        homogenize(y, void_E=1e-2, backend="splu"),
        rtol=1e-9,
        atol=1e-12,
    )


@pytest.mark.parametrize("shape", [(8, 8, 8), (16, 8, 4), (16, 16)])
def test_periodic_multigrid_equals_the_direct_solve(shape):
    # no node fixed, χ up to a translation: C and its gradient are those of the pinned direct
    # solve; at the default rtol 1e-6 C is within ~rtol² of it
    x = torch.rand(shape, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    x = x.requires_grad_(True)
    Cd = homogenize(x, backend="pardiso")
    (gd,) = torch.autograd.grad(Cd[0, 1] + Cd[-1, -1], x)
    for rtol, tol in [(1e-6, 1e-11), (1e-11, 1e-13)]:
        C = homogenize(x, backend="multigrid", rtol=rtol)
        torch.testing.assert_close(
            C.detach(), Cd.detach(), rtol=0, atol=tol * float(Cd.detach().abs().max())
        )
    (g,) = torch.autograd.grad(C[0, 1] + C[-1, -1], x)  # first order in the CG error
    torch.testing.assert_close(g, gd, rtol=0, atol=1e-10 * float(gd.abs().max()))


def test_periodic_multigrid_laminate_matches_the_closed_form():
    layers = torch.tensor([1.0, 0.0, 0.3, 1.0, 0.7, 0.0, 1.0, 0.5])
    x = layers.reshape(1, 1, 8).expand(8, 8, 8).contiguous()  # layers normal to z
    E, nu, void_E = 3.0, 0.3, 0.05
    C = homogenize(x, E=E, nu=nu, void_E=void_E, backend="multigrid", rtol=1e-10)
    Cs = [_base(void_E + float(v) * (E - void_E), nu, 3) for v in layers]
    expected = _laminate(Cs, [1.0 / 8] * 8, 2)
    torch.testing.assert_close(C, expected, rtol=1e-9, atol=1e-9 * float(C.abs().max()))


def test_auto_picks_the_periodic_multigrid_for_3d_cells_that_halve():
    from torchfem.homogenization import _choose_backend

    assert _choose_backend("auto", (32, 32, 32)) == "multigrid"
    assert _choose_backend("auto", (40, 40, 40)) == "multigrid"  # 40 → 20 → 10 → 5
    assert _choose_backend("auto", (33, 33, 33)) == "pcg"  # odd: no coarsening
    assert _choose_backend("auto", (8, 8, 8)) in ("pardiso", "splu")  # small: direct
    assert _choose_backend("auto", (64, 64)) in ("pardiso", "splu")  # 2D stays direct
    with pytest.raises(TorchFEMError, match="halve"):
        homogenize(torch.ones(21, 21, 21), backend="multigrid")  # 27,783 dofs, no halving
    torch.testing.assert_close(  # all-solid: every load is round-off, χ = 0
        homogenize(torch.ones(8, 8, 8), backend="multigrid"),
        _base(1.0, 0.3, 3),
        rtol=1e-12,
        atol=1e-12,
    )


def test_periodic_multigrid_gradient_passes_gradcheck():
    # three parameters spread over an 8³ cell (two multigrid levels), float64, tight CG
    g = torch.Generator().manual_seed(5)
    base = 0.2 + 0.6 * torch.rand(8, 8, 8, dtype=torch.float64, generator=g)
    modes = torch.rand(3, 8, 8, 8, dtype=torch.float64, generator=g) - 0.5
    theta = torch.zeros(3, dtype=torch.float64, requires_grad=True)

    def C(t):
        x = base + 0.3 * torch.einsum("k,kijl->ijl", t, modes)
        return homogenize(x, nu=0.25, void_E=0.05, backend="multigrid", rtol=1e-12)

    assert torch.autograd.gradcheck(C, (theta,), eps=1e-6, atol=1e-8)


@pytest.mark.parametrize("shape", [(3, 4), (2, 3, 2)])
def test_density_gradient_passes_gradcheck(shape):
    x = (0.2 + 0.7 * torch.rand(shape, dtype=torch.float64)).requires_grad_(True)
    assert torch.autograd.gradcheck(
        lambda v: homogenize(v, nu=0.25, void_E=0.05), (x,), eps=1e-6, atol=1e-7
    )
    s = (0.5 + torch.rand(shape, dtype=torch.float64)).requires_grad_(True)
    assert torch.autograd.gradcheck(
        lambda v: homogenize(x.detach(), scale=v), (s,), eps=1e-6, atol=1e-7
    )


def test_gradient_is_the_voxel_energy():
    # dC11/dx_e = (E − void_E) · ε-energy density of voxel e in case 1: summed x_e·∂C/∂x_e
    # over a cell without void recovers C (C is homogeneous of degree 1 in the moduli)
    s = (0.5 + torch.rand(6, 5)).requires_grad_(True)
    C = homogenize(torch.ones(6, 5), scale=s)
    for i, j in [(0, 0), (0, 1), (2, 2)]:
        (g,) = torch.autograd.grad(C[i, j], s, retain_graph=True)
        torch.testing.assert_close((g * s).sum(), C[i, j], rtol=1e-10, atol=1e-12)


def test_symmetry_projections_recover_the_constants():
    iso = fit_symmetry(Isotropic(2.0, 0.2).voigt(3)[0], "isotropic")
    assert iso.error < 1e-12
    assert iso.constants["E"] == pytest.approx(2.0) and iso.constants["nu"] == pytest.approx(0.2)
    assert iso.constants["G"] == pytest.approx(2.0 / 2.4)
    cub = Cubic(1.5, 0.25, 0.3).voigt(3)[0]
    fit = fit_symmetry(cub, "cubic")
    assert fit.error < 1e-12
    assert (fit.constants["E"], fit.constants["nu"], fit.constants["G"]) == pytest.approx(
        (1.5, 0.25, 0.3)
    )
    # the tensor-norm isotropic projection of a cubic tensor: K = (C11 + 2 C12) / 3,
    # G = (C11 − C12 + 3 C44) / 5
    p = fit_symmetry(cub, "isotropic")
    C11, C12, C44 = float(cub[0, 0]), float(cub[0, 1]), float(cub[3, 3])
    assert p.constants["K"] == pytest.approx((C11 + 2 * C12) / 3, rel=1e-12)
    assert p.constants["G"] == pytest.approx((C11 - C12 + 3 * C44) / 5, rel=1e-12)
    assert p.error > 0.01
    ortho = Orthotropic(1.0, 2.0, 3.0, 0.2, 0.1, 0.3, 0.4, 0.5, 0.6)
    got = fit_symmetry(ortho.voigt(3)[0], "orthotropic").constants
    want = dict(Ex=1, Ey=2, Ez=3, nu_xy=0.2, nu_xz=0.1, nu_yz=0.3, Gyz=0.4, Gxz=0.5, Gxy=0.6)
    assert got == pytest.approx(want, rel=1e-12)
    got2 = fit_symmetry(ortho.voigt(2, "stress")[0], "orthotropic").constants
    assert got2 == pytest.approx(dict(Ex=1, Ey=2, nu_xy=0.2, Gxy=0.6), rel=1e-12)
    rng = torch.Generator().manual_seed(1)
    A = torch.randn(6, 6, generator=rng)
    fits = symmetry_fits(A @ A.T + 6 * torch.eye(6))
    assert fits["class"] == "anisotropic"
    assert fits["isotropic"]["error"] > fits["cubic"]["error"] > fits["orthotropic"]["error"] > 0


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(TorchFEMError, match=r"\[0, 1\]"):
        homogenize(torch.full((4, 4), 1.5))
    with pytest.raises(TorchFEMError, match="2D or 3D"):
        homogenize(torch.ones(4))
    with pytest.raises(TorchFEMError, match="at least 2"):
        homogenize(torch.ones(1, 4))
    with pytest.raises(TorchFEMError, match="void_E"):
        homogenize(torch.ones(4, 4), void_E=0.0)
    with pytest.raises(TorchFEMError, match="NaN"):
        homogenize(torch.full((4, 4), float("nan")))
    with pytest.raises(TorchFEMError, match="symmetry class"):
        fit_symmetry(torch.eye(3), "hexagonal")
