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


def surface_mass_properties(vertices, faces, density=1.0, *, check: bool = True) -> dict:
    """Volume, mass, centre of mass and inertia tensor of the solid bounded by a closed triangle
    surface, by the divergence theorem (exact for the polyhedron; no volume mesh needed).

    Each triangle (a, b, c) and a reference point o span a tetrahedron of signed volume
    ``(a - o)·((b - o) × (c - o)) / 6``; summing the tetrahedra's closed-form moments (volume,
    first and second moments) gives the polyhedron's. The reference point is the vertex mean,
    which keeps round-off small for shapes far from the origin.

    Parameters
    ----------
    vertices : (n_vertices, 3) positions; a torch tensor keeps its gradient.
    faces : (n_faces, 3) vertex ids, counter-clockwise seen from outside (outward normals).
    density : mass per volume, a float or a 0-dim tensor.
    check : verify that the surface is closed and consistently oriented (every directed edge
        used once and its reverse once) and encloses a positive volume.

    Returns
    -------
    dict with ``volume`` (scalar), ``mass`` (scalar), ``center`` (3,), ``inertia`` (3, 3) about
    the centre of mass, and ``area`` (scalar) — the keys of :func:`mass_properties`, plus area.

    Examples
    --------
    >>> import torch
    >>> x = torch.tensor([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> f = torch.tensor([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    >>> round(float(surface_mass_properties(x, f)["volume"]), 6)
    0.166667
    """
    v = torch.as_tensor(vertices)
    if not torch.is_floating_point(v):
        v = v.double()
    f = torch.as_tensor(faces, device=v.device)
    if v.dim() != 2 or v.shape[1] != 3:
        raise TorchFEMError(f"vertices must be (n_vertices, 3), got {tuple(v.shape)}")
    if f.dim() != 2 or f.shape[1] != 3 or len(f) == 0 or torch.is_floating_point(f):
        raise TorchFEMError(f"faces must be a non-empty (n_faces, 3) int array, got {f.shape}")
    f = f.long()
    if int(f.min()) < 0 or int(f.max()) >= len(v):
        raise TorchFEMError(f"face vertex index out of range [0, {len(v) - 1}]")
    if not torch.isfinite(v).all():
        raise TorchFEMError("vertices contain NaN or inf")
    if check:
        _check_closed_oriented(f, len(v))
    x = v - v.detach().mean(0)
    a, b, c = x[f].unbind(1)  # (n_faces, 3) each
    cross = torch.linalg.cross(b, c, dim=1)
    vol6 = (a * cross).sum(1)  # six times the signed tetrahedron volumes
    volume = vol6.sum() / 6
    if check and float(volume.detach()) <= 0:
        raise TorchFEMError(
            f"the surface encloses a non-positive volume ({float(volume.detach()):.3g}): its "
            "faces point inward; flip them with faces[:, [0, 2, 1]]"
        )
    s = a + b + c
    first = (vol6[:, None] * s).sum(0) / 24  # Σ V_t (a + b + c) / 4
    # ∫ x xᵀ over the tetrahedron (o, a, b, c) = V_t / 20 (a aᵀ + b bᵀ + c cᵀ + s sᵀ)
    outer = sum(p[:, :, None] * p[:, None, :] for p in (a, b, c, s))
    second = torch.einsum("t,tij->ij", vol6 / 120, outer)
    rho = torch.as_tensor(density, dtype=v.dtype, device=v.device)
    centre_rel = first / volume
    sigma = second - volume * centre_rel[:, None] * centre_rel[None, :]  # about the centre
    eye = torch.eye(3, dtype=v.dtype, device=v.device)
    inertia = rho * (torch.trace(sigma) * eye - sigma)
    area = 0.5 * torch.linalg.cross(b - a, c - a, dim=1).norm(dim=1).sum()
    return {
        "volume": volume,
        "mass": rho * volume,
        "center": centre_rel + v.detach().mean(0),
        "inertia": inertia,
        "area": area,
    }


def _check_closed_oriented(faces: torch.Tensor, n_vertices: int) -> None:
    """Raise unless every directed edge occurs once and its reverse once (closed, manifold,
    consistently oriented)."""
    a = faces.reshape(-1)
    b = faces[:, [1, 2, 0]].reshape(-1)
    key = a * n_vertices + b
    unique, counts = torch.unique(key, return_counts=True)
    if (counts > 1).any():
        k = int(unique[counts > 1][0])
        raise TorchFEMError(
            f"edge ({k // n_vertices}, {k % n_vertices}) is used twice in the same direction: "
            "faces are inconsistently oriented or the surface is non-manifold"
        )
    missing = ~torch.isin(b * n_vertices + a, key)
    if missing.any():
        i = int(torch.nonzero(missing)[0])
        raise TorchFEMError(
            f"the surface is not closed: edge ({int(a[i])}, {int(b[i])}) borders one face only "
            f"({int(missing.sum())} open edges)"
        )
