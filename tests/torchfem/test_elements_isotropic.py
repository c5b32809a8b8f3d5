"""The isotropic fast paths (torchfem.elements.isotropic) against the generic B-matrix path:
the same element matrices, energies and gradients in the node coordinates."""

import pytest
import torch

from torchfem.elements import Hexa8, Tetra10, Wedge15, element_for
from torchfem.elements.isotropic import bilinear_energies, isotropic_stiffness, modal_energies
from torchfem.errors import TorchFEMError
from torchfem.materials import Isotropic

MAT = Isotropic(69e9, 0.33, 2700.0)
ELEMENTS = [Wedge15(), Hexa8(), Tetra10()]


def _cells(element, n=3, seed=0):
    """``n`` distorted copies of the reference cell, (n, a, 3), metres-sized."""
    g = torch.Generator().manual_seed(seed)
    ref = torch.as_tensor(element.ref_nodes, dtype=torch.float64)
    return 0.01 * (ref + 0.08 * torch.randn(n, *ref.shape, generator=g, dtype=torch.float64))


def _generic(element, coords):
    """Element stiffness and mass by the generic path, (n, 3a, 3a) each."""
    K = element.stiffness(coords, MAT.voigt3d()[0])
    M = element.mass(coords, float(MAT.density))
    return K, M


def _fields(coords, k, seed):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(*coords.shape, k, generator=g, dtype=torch.float64)


@pytest.mark.parametrize("element", ELEMENTS, ids=lambda e: e.cell_type)
def test_stiffness_equals_the_b_matrix_path(element):
    coords = _cells(element)
    K_fast = isotropic_stiffness(element, coords, MAT)
    K, _ = _generic(element, coords)
    scale = float(K.abs().max())
    torch.testing.assert_close(K_fast, K, rtol=0, atol=1e-13 * scale)
    # and its gradient in the coordinates: a random functional of K, both ways
    R = torch.randn_like(K)
    x = coords.clone().requires_grad_(True)
    (g_fast,) = torch.autograd.grad((isotropic_stiffness(element, x, MAT) * R).sum(), x)
    (g,) = torch.autograd.grad((_generic(element, x)[0] * R).sum(), x)
    torch.testing.assert_close(g_fast, g, rtol=0, atol=1e-12 * float(g.abs().max()))


@pytest.mark.parametrize("element", ELEMENTS, ids=lambda e: e.cell_type)
def test_modal_energies_equal_the_quadratic_forms(element):
    """Σ_e u_eᵀ(K_e − λ M_e)u_e per field, and its coordinate gradient, as the generic element
    matrices give them."""
    coords = _cells(element, seed=1)
    U = _fields(coords, 3, seed=2)
    lam = torch.tensor([1e6, 3e6, 8e6], dtype=torch.float64)
    x = coords.clone().requires_grad_(True)
    e_fast = modal_energies(element, x, U, MAT, lam)
    K, M = _generic(element, x)
    u = U.reshape(len(coords), -1, 3)  # (cells, dofs, k): dofs interleaved node·3 + axis
    e = torch.einsum("cik,cij,cjk->k", u, K, u) - lam * torch.einsum("cik,cij,cjk->k", u, M, u)
    torch.testing.assert_close(e_fast, e, rtol=1e-11, atol=0)
    w = torch.tensor([1.0, -2.0, 0.5], dtype=torch.float64)
    (g_fast,) = torch.autograd.grad((e_fast * w).sum(), x)
    (g,) = torch.autograd.grad((e * w).sum(), x)
    torch.testing.assert_close(g_fast, g, rtol=0, atol=1e-10 * float(g.abs().max()))


@pytest.mark.parametrize("element", ELEMENTS, ids=lambda e: e.cell_type)
def test_bilinear_energies_equal_the_bilinear_forms(element):
    coords = _cells(element, seed=3)
    U, W = _fields(coords, 2, seed=4), _fields(coords, 2, seed=5)
    x = coords.clone().requires_grad_(True)
    strain, kinetic, kinetic_z = bilinear_energies(element, x, U, W, MAT)
    K, M = _generic(element, x)
    u, w = U.reshape(len(coords), -1, 2), W.reshape(len(coords), -1, 2)
    torch.testing.assert_close(strain, torch.einsum("cik,cij,cjk->k", w, K, u), rtol=1e-11, atol=0)
    torch.testing.assert_close(kinetic, torch.einsum("cik,cij,cjk->k", w, M, u), rtol=1e-11, atol=0)
    z = torch.zeros(u.shape[1], dtype=torch.bool)
    z[2::3] = True
    Mz = M * (z[:, None] & z[None, :])
    torch.testing.assert_close(
        kinetic_z, torch.einsum("cik,cij,cjk->k", w, Mz, u), rtol=1e-11, atol=0
    )
    # the coordinate gradient of the pair's strain term against the generic path
    (g_fast,) = torch.autograd.grad(strain.sum() - 1e6 * kinetic.sum(), x)
    K2, M2 = _generic(element, x)
    ref = torch.einsum("cik,cij,cjk->", w, K2, u) - 1e6 * torch.einsum("cik,cij,cjk->", w, M2, u)
    (g,) = torch.autograd.grad(ref, x)
    torch.testing.assert_close(g_fast, g, rtol=0, atol=1e-10 * float(g.abs().max()))


def test_modal_energy_gradient_is_the_eigenvalue_derivative():
    """On one free wedge: at an eigenpair of K v = λ M v the modal energy is 0 and its gradient
    in the coordinates equals the central difference of λ."""
    el = element_for("wedge15")
    coords = _cells(el, n=1, seed=6)

    def eig(x):
        K, M = _generic(el, x)
        L = torch.linalg.cholesky(M[0])
        A = torch.cholesky_solve(K[0], L)  # M⁻¹K, same eigenvalues
        lam, V = torch.linalg.eig(A)
        lam, V = lam.real, V.real
        order = torch.argsort(lam)
        j = order[8]  # an elastic mode (6 rigid-body modes first)
        v = V[:, j] / torch.sqrt(V[:, j] @ M[0] @ V[:, j])
        return lam[j], v

    lam, v = eig(coords)
    x = coords.clone().requires_grad_(True)
    e = modal_energies(el, x, v.reshape(1, -1, 3, 1), MAT, lam[None])
    assert abs(float(e.detach())) < 1e-9 * float(lam)
    (grad,) = torch.autograd.grad(e.sum(), x)
    h = 1e-8
    for node, axis in ((0, 0), (7, 2), (14, 1)):
        d = torch.zeros_like(coords)
        d[0, node, axis] = h
        fd = (eig(coords + d)[0] - eig(coords - d)[0]) / (2 * h)
        assert float(grad[0, node, axis]) == pytest.approx(float(fd), rel=1e-5)


def test_per_cell_moduli_are_refused():
    el = Hexa8()
    coords = _cells(el)
    with pytest.raises(TorchFEMError, match="one E"):
        isotropic_stiffness(el, coords, Isotropic(torch.tensor([1.0, 2.0, 3.0]), 0.3))
