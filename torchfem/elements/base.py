"""Isoparametric elements, batched over cells.

An :class:`Element` knows its reference cell: shape functions N(ξ), their gradients, and quadrature
rules. Everything physical (Jacobians, strain-displacement matrices, stiffness and mass) is computed
from node coordinates with torch, for many cells at once, so gradients flow to the coordinates.

Conventions: dofs are interleaved per node (u0x, u0y[, u0z], u1x, ...). Voigt order is
(xx, yy, xy) in 2D and (xx, yy, zz, yz, xz, xy) in 3D, with engineering shear strains.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import torch


class Element:
    """Reference element of one cell type.

    Subclasses set ``cell_type`` (the meshio name), ``dim``, ``ref_nodes`` and implement
    :meth:`shape` / :meth:`shape_grad` on numpy arrays of reference points, and :meth:`rule`.
    """

    cell_type: str
    dim: int
    ref_nodes: np.ndarray  # (n_nodes, dim)
    faces: tuple[tuple[int, ...], ...] = ()  # local node ids of each face, outward-oriented
    stiffness_degree: int  # polynomial degree for exact integration of B^T C B on affine cells
    mass_degree: int

    @property
    def n_nodes(self) -> int:
        return len(self.ref_nodes)

    @property
    def n_dofs(self) -> int:
        return self.n_nodes * self.dim

    @property
    def n_voigt(self) -> int:
        return 3 if self.dim == 2 else 6

    def shape(self, xi: np.ndarray) -> np.ndarray:
        """Shape functions at reference points ``xi`` (n_q, dim) -> (n_q, n_nodes)."""
        raise NotImplementedError

    def shape_grad(self, xi: np.ndarray) -> np.ndarray:
        """Reference gradients dN/dξ at ``xi`` (n_q, dim) -> (n_q, n_nodes, dim)."""
        raise NotImplementedError

    def rule(self, degree: int) -> tuple[np.ndarray, np.ndarray]:
        """Quadrature points (n_q, dim) and weights (n_q,) exact for the given degree."""
        raise NotImplementedError

    def face_element(self, face: tuple[int, ...]) -> Element:
        """The surface element of a face of this element (for tractions)."""
        raise NotImplementedError

    # ------------------------------------------------------------------ cached reference data
    def _tables(self, degree: int, like: torch.Tensor):
        pts, wts = self.rule(degree)
        dN = torch.as_tensor(self.shape_grad(pts), dtype=like.dtype, device=like.device)
        N = torch.as_tensor(self.shape(pts), dtype=like.dtype, device=like.device)
        w = torch.as_tensor(wts, dtype=like.dtype, device=like.device)
        return N, dN, w

    @cached_property
    def centroid(self) -> np.ndarray:
        pts, wts = self.rule(1)
        return (pts * wts[:, None]).sum(0, keepdims=True) / wts.sum()

    # ------------------------------------------------------------------ batched physics
    def gradients(self, coords: torch.Tensor, points: np.ndarray | None = None, degree=None):
        """Physical shape-function gradients and integration weights.

        Parameters
        ----------
        coords : (n_cells, n_nodes, dim) node coordinates.
        points : optional reference points (n_q, dim); otherwise the stiffness quadrature.

        Returns
        -------
        dNdx : (n_cells, n_q, n_nodes, dim)
        dV : (n_cells, n_q) Jacobian determinant times weight (zero weight for explicit points).
        detJ : (n_cells, n_q)
        """
        if points is None:
            pts, wts = self.rule(degree if degree is not None else self.stiffness_degree)
        else:
            pts, wts = np.asarray(points, dtype=float), np.zeros(len(points))
        dN = torch.as_tensor(self.shape_grad(pts), dtype=coords.dtype, device=coords.device)
        w = torch.as_tensor(wts, dtype=coords.dtype, device=coords.device)
        J = torch.einsum("qad,cai->cqid", dN, coords)  # J[i, d] = dx_i / dξ_d
        detJ = torch.linalg.det(J)
        dNdx = torch.einsum("qad,cqdi->cqai", dN, torch.linalg.inv(J))
        return dNdx, detJ * w, detJ

    def jacobian_determinants(self, coords: torch.Tensor, degree=None) -> torch.Tensor:
        """det(∂x/∂ξ) at the quadrature points, (n_cells, n_q); no inversion, so it also works
        on degenerate cells (for validation)."""
        pts, _ = self.rule(degree if degree is not None else self.stiffness_degree)
        dN = torch.as_tensor(self.shape_grad(pts), dtype=coords.dtype, device=coords.device)
        return torch.linalg.det(torch.einsum("qad,cai->cqid", dN, coords))

    def strain_displacement(self, dNdx: torch.Tensor) -> torch.Tensor:
        """B matrices (…, n_voigt, n_dofs) from physical gradients (…, n_nodes, dim)."""
        shape = dNdx.shape[:-2]
        n = self.n_nodes
        B = dNdx.new_zeros(*shape, self.n_voigt, n, self.dim)
        g = dNdx
        if self.dim == 2:
            B[..., 0, :, 0] = g[..., 0]
            B[..., 1, :, 1] = g[..., 1]
            B[..., 2, :, 0] = g[..., 1]
            B[..., 2, :, 1] = g[..., 0]
        else:
            for i in range(3):
                B[..., i, :, i] = g[..., i]
            for row, (i, j) in zip((3, 4, 5), ((1, 2), (0, 2), (0, 1)), strict=True):
                B[..., row, :, i] = g[..., j]
                B[..., row, :, j] = g[..., i]
        return B.reshape(*shape, self.n_voigt, n * self.dim)

    def stiffness(self, coords: torch.Tensor, C: torch.Tensor, thickness=1.0) -> torch.Tensor:
        """Element stiffness matrices ∫ Bᵀ C B dV, shape (n_cells, n_dofs, n_dofs).

        ``C`` is (n_voigt, n_voigt) or (n_cells, n_voigt, n_voigt); ``thickness`` (2D) is a float
        or (n_cells,) tensor.
        """
        dNdx, dV, _ = self.gradients(coords)
        B = self.strain_displacement(dNdx)
        if C.dim() == 2:
            K = torch.einsum("cqvi,vw,cqwj,cq->cij", B, C, B, dV)
        else:
            K = torch.einsum("cqvi,cvw,cqwj,cq->cij", B, C, B, dV)
        return K * _per_cell(thickness, K)

    def mass(self, coords: torch.Tensor, density=1.0, thickness=1.0) -> torch.Tensor:
        """Consistent mass matrices ∫ ρ Nᵀ N dV, shape (n_cells, n_dofs, n_dofs)."""
        pts, wts = self.rule(self.mass_degree)
        N = torch.as_tensor(self.shape(pts), dtype=coords.dtype, device=coords.device)
        _, dV, _ = self.gradients(coords, degree=self.mass_degree)
        m = torch.einsum("qa,qb,cq->cab", N, N, dV)  # scalar mass per node pair
        m = m * _per_cell(density, m) * _per_cell(thickness, m)
        eye = torch.eye(self.dim, dtype=m.dtype, device=m.device)
        M = torch.einsum("cab,ij->caibj", m, eye)
        return M.reshape(len(coords), self.n_dofs, self.n_dofs)

    def face_load(self, coords: torch.Tensor, traction: torch.Tensor) -> torch.Tensor:
        """Consistent nodal forces ∫ N_a t dA of a traction on faces of this (surface) element.

        ``coords`` (n_faces, n_nodes, space_dim) with space_dim = dim + 1; ``traction`` (space_dim,)
        or (n_faces, space_dim), force per unit area (per unit length on 2D edges).
        Returns (n_faces, n_nodes, space_dim).
        """
        pts, wts = self.rule(self.mass_degree)
        N = torch.as_tensor(self.shape(pts), dtype=coords.dtype, device=coords.device)
        dN = torch.as_tensor(self.shape_grad(pts), dtype=coords.dtype, device=coords.device)
        w = torch.as_tensor(wts, dtype=coords.dtype, device=coords.device)
        J = torch.einsum("qad,cai->cqid", dN, coords)  # (f, q, space, ref)
        dA = torch.sqrt(torch.linalg.det(J.transpose(-1, -2) @ J)) * w
        t = traction.to(coords).expand(len(coords), coords.shape[-1])
        return torch.einsum("qa,fq,fi->fai", N, dA, t)

    def face_pressure_load(self, coords: torch.Tensor, pressure: torch.Tensor) -> torch.Tensor:
        """Consistent nodal forces −∫ N_a p n dA of a pressure on faces of this (surface)
        element, n the outward normal.

        ``coords`` (n_faces, n_nodes, space_dim) with space_dim = dim + 1, faces oriented as
        :attr:`Element.faces` (counter-clockwise edges in 2D, right-hand normals in 3D);
        ``pressure`` a scalar or (n_faces,), force per unit area (per unit length on 2D edges),
        positive pushing on the face. Returns (n_faces, n_nodes, space_dim).

        The area-weighted normal n dA is (∂x/∂ξ)⊥ dξ on edges and ∂x/∂ξ × ∂x/∂η dξ dη on faces:
        a polynomial without square root, so the rule of :attr:`mass_degree` integrates it
        exactly on straight and curved linear and quadratic simplex faces.
        """
        pts, wts = self.rule(self.mass_degree)
        N = torch.as_tensor(self.shape(pts), dtype=coords.dtype, device=coords.device)
        dN = torch.as_tensor(self.shape_grad(pts), dtype=coords.dtype, device=coords.device)
        w = torch.as_tensor(wts, dtype=coords.dtype, device=coords.device)
        J = torch.einsum("qad,cai->cqid", dN, coords)  # (f, q, space, ref)
        if coords.shape[-1] == 2:
            normal = torch.stack([J[..., 1, 0], -J[..., 0, 0]], dim=-1)
        else:
            normal = torch.linalg.cross(J[..., 0], J[..., 1], dim=-1)
        p = pressure.to(coords).reshape(-1, 1, 1).expand(len(coords), 1, 1)
        return -torch.einsum("qa,fqi,q->fai", N, normal * p, w)

    def volume(self, coords: torch.Tensor) -> torch.Tensor:
        """Cell volumes (areas in 2D), shape (n_cells,)."""
        _, dV, _ = self.gradients(coords, degree=self.mass_degree)
        return dV.sum(-1)


def _per_cell(value, like: torch.Tensor) -> torch.Tensor | float:
    """Broadcast a float or (n_cells,) tensor over (n_cells, a, b)."""
    if isinstance(value, torch.Tensor) and value.dim() > 0:
        return value.to(like.dtype).reshape(-1, 1, 1)
    return value
