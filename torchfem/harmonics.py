"""Manifold harmonics of triangle meshes and the soft clamp: a bounded, smooth parameterization
of offset fields on a surface.

Offsets (wall or plate thickness per vertex) are spanned by the first m eigenvectors of the
cotangent Laplace–Beltrami operator (Vallet & Lévy 2008): smooth, ordered by spatial frequency,
and orthonormal, so a few coefficients describe a smooth field. :class:`SoftClamp` is the arctan
constraint mapping of Musialski et al. 2016 (§5.3) that keeps the field inside [lower, upper]
by construction, so an optimizer of the coefficients needs no bound constraints. Both serve
every design that moves an offset surface (bars, bells, hollowed shapes).

Examples
--------
>>> import numpy as np
>>> from torchfem.harmonics import manifold_harmonics
>>> x, y = np.meshgrid(np.linspace(0, 1, 6), np.linspace(0, 1, 6))
>>> points = np.column_stack([x.ravel(), y.ravel()])
>>> i = np.arange(36).reshape(6, 6)[:-1, :-1].ravel()
>>> lower, upper = np.column_stack([i, i + 1, i + 7]), np.column_stack([i, i + 7, i + 6])
>>> faces = np.concatenate([lower, upper])
>>> G = manifold_harmonics(points, faces, 4)
>>> G.shape, bool(np.allclose(G[:, 0], 1.0))
((36, 4), True)
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import torch

from .errors import TorchFEMError

__all__ = ["SoftClamp", "cotangent_laplacian", "manifold_harmonics"]


def cotangent_laplacian(vertices: np.ndarray, faces: np.ndarray):
    """Cotangent stiffness matrix L (positive semi-definite) and lumped (barycentric) vertex
    areas of a triangle mesh in 2D or 3D.

    Parameters
    ----------
    vertices : (n, 2 | 3) coordinates.
    faces : (f, 3) vertex indices.

    Returns
    -------
    L : (n, n) scipy CSR, L_ij = −½ (cot α_ij + cot β_ij), rows sum to zero.
    areas : (n,) one third of the area of the triangles around each vertex.
    """
    V = np.asarray(vertices, dtype=float)
    F = np.asarray(faces, dtype=np.int64)
    if V.shape[1] == 2:
        V = np.column_stack([V, np.zeros(len(V))])
    n = len(V)
    rows, cols, vals = [], [], []
    double_area = np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    if (double_area <= 1e-14 * double_area.max()).any():
        raise TorchFEMError("the triangle mesh has degenerate (zero-area) faces")
    for k in range(3):  # the angle at corner k is opposite edge (i, j)
        i, j = F[:, (k + 1) % 3], F[:, (k + 2) % 3]
        u, w = V[i] - V[F[:, k]], V[j] - V[F[:, k]]
        cot = (u * w).sum(1) / double_area
        rows += [i, j]
        cols += [j, i]
        vals += [-0.5 * cot, -0.5 * cot]
    rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    L = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
    L = L - sp.diags(np.asarray(L.sum(1)).ravel())
    areas = np.bincount(F.ravel(), weights=np.repeat(double_area / 6.0, 3), minlength=n)
    return L.tocsr(), areas


def manifold_harmonics(vertices: np.ndarray, faces: np.ndarray, m: int) -> np.ndarray:
    """The first ``m`` manifold harmonics, (n, m), each scaled to unit RMS over the vertices.

    Eigenvectors of L φ = λ A φ for the m smallest λ (the first is the constant). Solved with
    scipy's shift-invert Lanczos; the unit-RMS scaling makes a coefficient a length in the
    units of the offsets it multiplies. Signs are fixed against a generic reference vector
    (wᵀφ > 0), so the basis, and with it the shape a given α describes, does not depend on
    the eigen-solver's round-off.
    """
    from scipy.sparse.linalg import eigsh

    L, areas = cotangent_laplacian(vertices, faces)
    n = L.shape[0]
    if not 1 <= m < n - 1:
        raise TorchFEMError(f"the number of harmonics must be in [1, {n - 2}], got {m}")
    A = sp.diags(areas)
    shift = -1e-8 * float(abs(L.diagonal() / areas).max())
    lam, phi = eigsh(L, k=m, M=A, sigma=shift, which="LM", v0=np.ones(n))
    order = np.argsort(lam)
    phi = phi[:, order]
    phi = phi / np.sqrt((phi**2).mean(0))
    # Deterministic signs: positive against w = 1 + 0.1 ξ (ξ a fixed random vector; where the
    # mean dominates, that is the sign of the mean). The mean alone is no reference: on a
    # mirror-symmetric mesh every harmonic odd about the mirror sums to round-off, so its sign
    # would follow the eigen-solver's last bits and one α would describe different shapes on
    # different ARPACK builds. ξ projects on every unit-RMS harmonic with a size of order √n.
    w = 1.0 + 0.1 * np.random.default_rng(20161205).standard_normal(n)
    phi *= np.where(w @ phi < 0, -1.0, 1.0)
    return phi


class SoftClamp:
    """δ' = o + (w/π) atan(π (δ − o)/w) with o = (lower + upper)/2, w = upper − lower.

    Maps ℝ into (lower, upper) with slope 1 at the centre (Musialski et al. 2016, §5.3, write
    atan(δ − o); the π/w scaling makes it unit-consistent and the identity to first order at
    the centre).
    ``lower``/``upper`` are floats or per-entry tensors.
    """

    def __init__(self, lower, upper):
        lo = torch.as_tensor(lower, dtype=torch.float64)
        hi = torch.as_tensor(upper, dtype=torch.float64)
        if (hi <= lo).any():
            raise TorchFEMError(f"soft clamp needs lower < upper, got {lower} and {upper}")
        self.lower, self.upper = lo, hi
        self.centre, self.width = (lo + hi) / 2, hi - lo

    def __call__(self, delta: torch.Tensor) -> torch.Tensor:
        o, w = self.centre.to(delta), self.width.to(delta)
        return o + (w / torch.pi) * torch.atan(torch.pi * (delta - o) / w)

    def inverse(self, value: torch.Tensor) -> torch.Tensor:
        """δ with clamp(δ) = value; ``value`` must lie strictly inside the bounds."""
        o, w = self.centre.to(value), self.width.to(value)
        lo, hi = self.lower.to(value), self.upper.to(value)
        if ((value <= lo) | (value >= hi)).any():
            raise TorchFEMError("the value to re-centre on lies outside the clamp's bounds")
        return o + (w / torch.pi) * torch.tan(torch.pi * (value - o) / w)
