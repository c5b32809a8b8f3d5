"""Quantities derived from meshes and solutions: rigid-body modes, connectivity, stress measures
and their aggregates, nodal averaging, mass properties. All torch, all differentiable.
"""

from __future__ import annotations

import numpy as np
import torch

from .errors import TorchFEMError


def rigid_body_modes(nodes: torch.Tensor) -> torch.Tensor:
    """Rigid-body displacement fields (n_nodes * dim, 3 | 6): translations, then rotations about
    the centroid (scaled to unit size) — about z in 2D; about x, y, z in 3D."""
    n, d = nodes.shape
    x = nodes - nodes.mean(0)
    size = x.abs().max().clamp_min(1e-300)
    x = x / size
    modes = []
    for a in range(d):
        t = torch.zeros_like(nodes)
        t[:, a] = 1
        modes.append(t)
    axes = [(0, 1)] if d == 2 else [(1, 2), (2, 0), (0, 1)]
    for i, j in axes:  # rotation in the (i, j) plane
        r = torch.zeros_like(nodes)
        r[:, i], r[:, j] = -x[:, j], x[:, i]
        modes.append(r)
    return torch.stack([m.reshape(-1) for m in modes], dim=1)


def rigid_mode_names(dim: int) -> list[str]:
    if dim == 2:
        return ["translation x", "translation y", "rotation about z"]
    return [
        "translation x",
        "translation y",
        "translation z",
        "rotation about x",
        "rotation about y",
        "rotation about z",
    ]


def connected_node_sets(mesh) -> list[torch.Tensor]:
    """Node index sets of the mesh's connected parts (cells sharing a node are connected)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    cells = mesh.cells.cpu().numpy()
    m, k = cells.shape
    rows = np.repeat(np.arange(m), k)
    A = sp.csr_matrix((np.ones(m * k), (rows, cells.reshape(-1))), shape=(m, mesh.n_nodes))
    n_parts, labels = connected_components(A.T @ A, directed=False)
    order = np.argsort(labels, kind="stable")
    splits = np.cumsum(np.bincount(labels, minlength=n_parts))[:-1]
    return [torch.as_tensor(p, device=mesh.device) for p in np.split(order, splits)]


def average_to_nodes(mesh, cell_values: torch.Tensor) -> torch.Tensor:
    """Average per-cell values (..., n_cells, c) to nodes (..., n_nodes, c), each node taking
    the mean over the cells that contain it."""
    k = mesh.cells.shape[1]
    idx = mesh.cells.reshape(-1)
    vals = cell_values.unsqueeze(-2).expand(*cell_values.shape[:-1], k, cell_values.shape[-1])
    vals = vals.reshape(*cell_values.shape[:-2], -1, cell_values.shape[-1])
    out = cell_values.new_zeros(*cell_values.shape[:-2], mesh.n_nodes, cell_values.shape[-1])
    out = out.index_add(-2, idx, vals)
    count = torch.bincount(idx, minlength=mesh.n_nodes).to(out)
    return out / count[:, None]


def von_mises(stress: torch.Tensor, plane: str = "stress", nu: float | None = None) -> torch.Tensor:
    """Von Mises stress from Voigt stresses (..., 3) in 2D or (..., 6) in 3D.

    2D plane stress assumes σ_zz = 0. For plane strain pass ``plane="strain"`` and ``nu`` to use
    σ_zz = ν (σ_xx + σ_yy); without ``nu`` σ_zz is taken as zero.
    A tiny floor inside the square root keeps the gradient finite at zero stress.
    """
    if stress.shape[-1] == 3:
        sx, sy, txy = stress.unbind(-1)
        sz = nu * (sx + sy) if (plane == "strain" and nu is not None) else torch.zeros_like(sx)
        tyz = txz = torch.zeros_like(sx)
    elif stress.shape[-1] == 6:
        sx, sy, sz, tyz, txz, txy = stress.unbind(-1)
    else:
        raise TorchFEMError(f"Voigt stress must have 3 or 6 components, got {stress.shape[-1]}")
    j2 = 0.5 * ((sx - sy) ** 2 + (sy - sz) ** 2 + (sz - sx) ** 2) + 3 * (txy**2 + tyz**2 + txz**2)
    return torch.sqrt(j2 + torch.finfo(stress.dtype).tiny ** 0.5)


def p_norm(
    values: torch.Tensor, p: float = 8.0, weights: torch.Tensor | None = None, dim: int = -1
) -> torch.Tensor:
    """Differentiable approximation of max from above: (Σ w vᵖ)^(1/p), computed stably by
    scaling with the (detached) maximum. With ``weights`` summing to 1 it is the p-mean."""
    m = values.detach().abs().amax(dim=dim, keepdim=True).clamp_min(1e-300)
    v = (values / m) ** p
    s = v.sum(dim) if weights is None else (v * weights).sum(dim)
    return m.squeeze(dim) * s ** (1 / p)


def ks(values: torch.Tensor, rho: float = 50.0, dim: int = -1) -> torch.Tensor:
    """Kreisselmeier–Steinhauser aggregate (1/ρ) log Σ exp(ρ v).

    It bounds the maximum from above: max(v) ≤ KS ≤ max(v) + log(n)/ρ.
    """
    return torch.logsumexp(rho * values, dim=dim) / rho


def mass_properties(mesh, density=1.0, nodes: torch.Tensor | None = None) -> dict:
    """Mass, volume, centre of mass and inertia tensor (about the centre of mass) of a solid mesh,
    by exact quadrature over its cells.

    Returns a dict with ``volume`` (scalar), ``mass`` (scalar), ``center`` (dim,) and ``inertia``
    ((3, 3) in 3D, (1, 1) polar moment in 2D), differentiable in ``density`` and ``nodes``.
    """
    el = mesh.element
    coords = mesh.cell_coords(nodes)
    pts, _ = el.rule(el.mass_degree)
    N = torch.as_tensor(el.shape(pts), dtype=coords.dtype, device=coords.device)
    _, dV, _ = el.gradients(coords, degree=el.mass_degree)
    x = torch.einsum("qa,cad->cqd", N, coords)  # quadrature points in space
    rho = torch.as_tensor(density, dtype=coords.dtype, device=coords.device)
    w = dV * (rho[:, None] if rho.dim() == 1 else rho)
    volume = dV.sum()
    mass = w.sum()
    center = torch.einsum("cq,cqd->d", w, x) / mass
    r = x - center
    if mesh.dim == 3:
        rr = (r * r).sum(-1)
        eye = torch.eye(3, dtype=coords.dtype, device=coords.device)
        inertia = torch.einsum(
            "cq,cqij->ij", w, rr[..., None, None] * eye - r[..., :, None] * r[..., None, :]
        )
    else:
        inertia = torch.einsum("cq,cq->", w, (r * r).sum(-1)).reshape(1, 1)
    return {"volume": volume, "mass": mass, "center": center, "inertia": inertia}
