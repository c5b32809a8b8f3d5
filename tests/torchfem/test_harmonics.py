"""Manifold harmonics and the soft clamp (torchfem.harmonics): the cotangent Laplacian's exact
properties, the basis against a dense generalized eigen-solve, the clamp's bounds and inverse."""

import numpy as np
import pytest
import scipy.linalg
import torch

from torchfem.errors import TorchFEMError
from torchfem.harmonics import SoftClamp, cotangent_laplacian, manifold_harmonics


def _sheet(nx=9, ny=6, jitter=0.2, seed=0):
    """A triangulated 2 × 1 rectangle with interior vertices moved at random, (n, 2), (t, 3)."""
    x, y = np.meshgrid(np.linspace(0, 2, nx), np.linspace(0, 1, ny), indexing="ij")
    pts = np.column_stack([x.ravel(), y.ravel()])
    interior = (x.ravel() > 0) & (x.ravel() < 2) & (y.ravel() > 0) & (y.ravel() < 1)
    h = min(2 / (nx - 1), 1 / (ny - 1))
    pts[interior] += jitter * h * np.random.default_rng(seed).uniform(-1, 1, (interior.sum(), 2))
    i = np.arange(nx * ny).reshape(nx, ny)[:-1, :-1].ravel()
    tri = np.concatenate(
        [np.column_stack([i, i + ny, i + ny + 1]), np.column_stack([i, i + ny + 1, i + 1])]
    )
    return pts, tri, interior


def test_cotangent_laplacian_reproduces_linear_functions():
    """Rows sum to zero, L is symmetric, the lumped areas sum to the area, and L annihilates
    linear functions at interior vertices (the cotangent formula's linear precision), also as a
    3D surface (the sheet tilted out of plane)."""
    pts, tri, interior = _sheet()
    L, areas = cotangent_laplacian(pts, tri)
    assert areas.sum() == pytest.approx(2.0, rel=1e-12)
    assert abs(L - L.T).max() < 1e-14 * abs(L).max()
    np.testing.assert_allclose(np.asarray(L.sum(1)).ravel(), 0.0, atol=1e-12)
    for f in (pts[:, 0], 2 * pts[:, 1] - pts[:, 0]):
        assert np.abs((L @ f)[interior]).max() < 1e-12
    R = np.linalg.qr(np.random.default_rng(1).standard_normal((3, 3)))[0]
    tilted = np.column_stack([pts, np.zeros(len(pts))]) @ R.T
    L3, areas3 = cotangent_laplacian(tilted, tri)
    assert abs(L3 - L).max() < 1e-12 * abs(L).max()
    np.testing.assert_allclose(areas3, areas, rtol=1e-12)


def test_harmonics_are_the_generalized_eigenvectors():
    """Against dense LAPACK on L φ = λ A φ: the same basis (unit RMS, signs by the fixed
    reference), the constant first, A-orthogonal columns."""
    pts, tri, _ = _sheet()
    m = 8
    G = manifold_harmonics(pts, tri, m)
    L, areas = cotangent_laplacian(pts, tri)
    lam, phi = scipy.linalg.eigh(L.toarray(), np.diag(areas), subset_by_index=[0, m - 1])
    assert (np.diff(lam) > 1e-6 * lam[-1]).all()  # simple eigenvalues: the basis is unique
    phi = phi / np.sqrt((phi**2).mean(0))
    w = 1.0 + 0.1 * np.random.default_rng(20161205).standard_normal(len(pts))
    phi *= np.where(w @ phi < 0, -1.0, 1.0)
    np.testing.assert_allclose(G, phi, atol=1e-8)
    np.testing.assert_allclose(G[:, 0], 1.0, atol=1e-8)
    gram = G.T @ (areas[:, None] * G)
    assert np.abs(gram - np.diag(np.diag(gram))).max() < 1e-8 * np.abs(gram).max()


def test_harmonics_errors():
    pts, tri, _ = _sheet(4, 3)
    with pytest.raises(TorchFEMError, match="number of harmonics"):
        manifold_harmonics(pts, tri, len(pts) - 1)
    flat = np.concatenate([tri, [[0, 1, 2]]])  # three vertices on the edge x = 0: zero area
    with pytest.raises(TorchFEMError, match="degenerate"):
        cotangent_laplacian(pts, flat)


def test_soft_clamp_bounds_slope_and_inverse():
    c = SoftClamp(0.002, 0.01)
    y = c(torch.linspace(-1, 1, 101))
    assert float(y.min()) > 0.002 and float(y.max()) < 0.01
    t = torch.tensor(0.006, requires_grad=True)
    (slope,) = torch.autograd.grad(c(t), t)
    assert float(slope) == pytest.approx(1.0)
    v = torch.tensor([0.0025, 0.006, 0.0099])
    torch.testing.assert_close(c(c.inverse(v)), v)
    per_entry = SoftClamp(torch.tensor([0.0, 1.0]), torch.tensor([1.0, 3.0]))
    torch.testing.assert_close(per_entry(torch.tensor([0.5, 2.0])), torch.tensor([0.5, 2.0]))
    with pytest.raises(TorchFEMError):
        c.inverse(torch.tensor([0.02]))
    with pytest.raises(TorchFEMError, match="lower < upper"):
        SoftClamp(1.0, 1.0)
