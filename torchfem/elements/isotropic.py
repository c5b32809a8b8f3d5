"""Fast paths for isotropic solids: element stiffness and modal energies straight from the shape
gradients, without strain–displacement matrices.

For an isotropic material the stiffness integrand Bᵀ C B collapses to Lamé terms of the shape
gradients g_a = ∂N_a/∂x:

    K_aibj = ∫ λ g_ai g_bj + μ g_aj g_bi + μ δ_ij g_a·g_b dV,

which skips the (n_voigt, n_dofs) B matrices and the 6 × 6 contraction: several times faster
forward and backward than :meth:`Element.stiffness` with the isotropic Voigt tensor, to which it
is equal. The modal energies are the same integrands applied to given displacement fields: the
strain energy uᵀKu and kinetic energy uᵀMu of k modes per call, differentiable in the node
coordinates while the modes are held fixed. At an eigenpair (K − λM)u = 0 their difference is
zero and its gradient is the eigenvalue's, ∂λ/∂x = uᵀ(∂K/∂x − λ ∂M/∂x)u (first-order
perturbation, M-orthonormal u), through a graph of a few tensors per cell instead of the
(n_cells, n_dofs, n_dofs) element matrices.

Examples
--------
>>> import torch
>>> from torchfem.elements import Hexa8
>>> from torchfem.elements.isotropic import isotropic_stiffness
>>> from torchfem.materials import Isotropic
>>> el, mat = Hexa8(), Isotropic(1.0, 0.3)
>>> coords = torch.as_tensor(el.ref_nodes, dtype=torch.float64)[None]
>>> K = isotropic_stiffness(el, coords, mat)
>>> bool(torch.allclose(K, el.stiffness(coords, mat.voigt3d()[0])))
True
"""

from __future__ import annotations

import numpy as np
import torch

from ..errors import TorchFEMError

__all__ = ["bilinear_energies", "isotropic_stiffness", "modal_energies"]


def _lame(material) -> tuple[float, float]:
    """Lamé's λ and μ of an isotropic material with one E and ν for all cells."""
    E, nu = _scalar(material.E, "E"), _scalar(material.nu, "nu")
    lam = E * nu / ((1 + nu) * (1 - 2 * nu))
    mu = E / (2 * (1 + nu))
    return lam, mu


def _scalar(value, name: str) -> float:
    if np.ndim(value) != 0 and np.size(value) != 1:
        raise TorchFEMError(f"the isotropic fast path needs one {name} for all cells")
    return float(value.reshape(()) if isinstance(value, torch.Tensor) else np.asarray(value))


def isotropic_stiffness(element, coords: torch.Tensor, material) -> torch.Tensor:
    """Element stiffness matrices (n_cells, 3k, 3k) of a 3D element with k nodes and an
    isotropic material (:class:`~torchfem.materials.Isotropic` with scalar E and ν), equal to
    ``element.stiffness(coords, material.voigt3d()[0])``; differentiable in ``coords``
    (n_cells, k, 3)."""
    lam, mu = _lame(material)
    g, dV, _ = element.gradients(coords)  # (c, q, a, 3), (c, q)
    gw = g * dV[..., None, None]
    K = lam * torch.einsum("cqai,cqbj->caibj", gw, g)
    K = K + mu * torch.einsum("cqaj,cqbi->caibj", gw, g)
    dots = torch.einsum("cqak,cqbk->cab", gw, g)
    eye = torch.eye(3, dtype=g.dtype, device=g.device)
    K = K + mu * dots[:, :, None, :, None] * eye[None, None, :, None, :]
    n = coords.shape[1] * 3
    return K.reshape(len(coords), n, n)


def _kinetic_fields(element, coords, *fields):
    """Each field (c, a, 3, k) at the mass quadrature points, (c, q, 3, k), and the mass rule's
    weights dV (c, q) (the rule of :meth:`Element.mass`)."""
    pts, _ = element.rule(element.mass_degree)
    N = torch.as_tensor(element.shape(pts), dtype=coords.dtype, device=coords.device)
    _, dVm, _ = element.gradients(coords, degree=element.mass_degree)
    return [torch.einsum("qa,caik->cqik", N, f) for f in fields], dVm


def modal_energies(element, coords, U, material, lam) -> torch.Tensor:
    """Σ_e u_eᵀ (K_e − λ M_e) u_e per mode, (k,), differentiable in ``coords`` (n_cells, a, 3);
    the modes ``U`` (n_cells, a, 3, k) and ``lam`` (k,) are held fixed.

    The strain energy density is λ_L tr(H)² + μ (tr(H²) + tr(H Hᵀ)) with H = ∂u/∂x, integrated
    with the quadrature of :func:`isotropic_stiffness`; the kinetic term ρ |N u|² uses the mass
    rule of :meth:`Element.mass`. At an eigenpair the value is 0 and the gradient is
    ∂λ/∂coords.
    """
    lam_l, mu = _lame(material)
    U = U.detach().to(coords)
    g, dV, _ = element.gradients(coords)  # (c, q, a, 3), (c, q)
    H = torch.einsum("caik,cqaj->cqkij", U, g)  # (c, q, k, 3, 3)
    tr = torch.diagonal(H, dim1=-2, dim2=-1).sum(-1)
    dens = lam_l * tr**2 + mu * ((H * H.transpose(-1, -2)).sum((-2, -1)) + (H * H).sum((-2, -1)))
    strain = torch.einsum("cqk,cq->k", dens, dV)
    (u,), dVm = _kinetic_fields(element, coords, U)
    kinetic = _scalar(material.density, "density") * torch.einsum("cqik,cq->k", u * u, dVm)
    return strain - lam.detach().to(coords) * kinetic


def bilinear_energies(element, coords, U, W, material):
    """Σ_e w_eᵀ K_e u_e, Σ_e w_eᵀ M_e u_e and its z part Σ_e w_{e,z}ᵀ M_e u_{e,z}, each (k,) for
    the k pairs of fields ``U``, ``W`` (n_cells, a, 3, k), differentiable in ``coords`` (the
    fields held fixed); the quadrature of :func:`isotropic_stiffness` and
    :meth:`Element.mass`."""
    lam_l, mu = _lame(material)
    U, W = U.detach().to(coords), W.detach().to(coords)
    g, dV, _ = element.gradients(coords)  # (c, q, a, 3), (c, q)
    Hu = torch.einsum("caik,cqaj->cqkij", U, g)  # (c, q, k, 3, 3)
    Hw = torch.einsum("caik,cqaj->cqkij", W, g)
    tr_u = torch.diagonal(Hu, dim1=-2, dim2=-1).sum(-1)
    tr_w = torch.diagonal(Hw, dim1=-2, dim2=-1).sum(-1)
    dens = lam_l * tr_u * tr_w
    dens = dens + mu * ((Hu * Hw.transpose(-1, -2)).sum((-2, -1)) + (Hu * Hw).sum((-2, -1)))
    strain = torch.einsum("cqk,cq->k", dens, dV)
    (u, w), dVm = _kinetic_fields(element, coords, U, W)
    rho = _scalar(material.density, "density")
    kinetic = rho * torch.einsum("cqik,cq->k", u * w, dVm)
    kinetic_z = rho * torch.einsum("cqk,cq->k", u[:, :, 2] * w[:, :, 2], dVm)
    return strain, kinetic, kinetic_z
