"""Point location in a mesh: the cell that contains each point and the point's reference
coordinates in it (the inverse of the isoparametric map).

Candidate cells come from bounding boxes (in chunks of points, so memory stays bounded); the map
x(ξ) = Σ N_a(ξ) x_a is inverted by Newton's method on all candidates at once, and a point takes
the candidate whose ξ lies inside the reference cell (the nearest, within a tolerance).

Examples
--------
>>> import torch
>>> from torchfem import Grid
>>> from torchfem.locate import locate_points
>>> cells, xi = locate_points(Grid((2, 1)), torch.tensor([[1.5, 0.25]]))
>>> cells.tolist(), xi.tolist()
([1], [[0.0, -0.5]])
"""

from __future__ import annotations

import numpy as np
import torch

from .elements import CORNER_TYPES
from .errors import TorchFEMError

__all__ = ["locate_points", "reference_distance"]

_SIMPLEX = {"triangle", "triangle6", "tetra", "tetra10"}
_WEDGE = {"wedge", "wedge15"}
_CHUNK = 2**22  # (point, cell) pairs tested per bounding-box chunk


def reference_distance(cell_type: str, xi: np.ndarray) -> np.ndarray:
    """How far reference points ``xi`` (n, dim) lie outside the reference cell, (n,):
    ≤ 0 inside ([-1, 1]^dim for quadrilaterals and hexahedra, the unit simplex, the unit
    triangle × [-1, 1] for wedges)."""
    if cell_type in _SIMPLEX:
        return np.maximum((-xi).max(1), xi.sum(1) - 1)
    if cell_type in _WEDGE:
        tri = np.maximum((-xi[:, :2]).max(1), xi[:, :2].sum(1) - 1)
        return np.maximum(tri, np.abs(xi[:, 2]) - 1)
    return np.abs(xi).max(1) - 1


def locate_points(mesh, points: torch.Tensor, nodes=None, tol: float = 1e-6, iterations=30):
    """Containing cells (n_points,) long and reference coordinates (n_points, dim) of points.

    Parameters
    ----------
    mesh : the mesh.
    points : (n_points, dim) physical coordinates.
    nodes : (n_nodes, dim) coordinates replacing the mesh's.
    tol : how far outside its cell a point may be, in reference coordinates (a point on a
        face or node belongs to one of its cells; one just outside a curved boundary that
        straight edges cut, to the nearest cell).
    iterations : Newton steps of the inverse map (affine cells need one).

    Returns
    -------
    cells, xi : the cell of each point and its reference coordinates. ``xi`` is differentiable
        in ``points`` and ``nodes`` (one Newton step taken with gradients at the solution, the
        implicit function's derivative), the search itself is not.
    """
    x = mesh.nodes if nodes is None else nodes
    pts = torch.as_tensor(points, dtype=x.dtype, device=x.device)
    if pts.dim() != 2 or pts.shape[1] != mesh.dim:
        raise TorchFEMError(f"points must be (n_points, {mesh.dim}), got {tuple(pts.shape)}")
    el = mesh.element
    coords = x[mesh.cells].detach()  # (m, k, d)
    lo, hi = coords.min(1).values, coords.max(1).values
    # a multilinear cell lies in its nodes' box; a curved quadratic one may bulge out of it
    pad = (hi - lo) * ((0.25 if mesh.cell_type in CORNER_TYPES else 0.0) + 2 * tol)
    lo, hi = lo - pad, hi + pad
    best_cell = torch.full((len(pts),), -1, dtype=torch.long, device=x.device)
    best_xi = np.zeros((len(pts), mesh.dim))
    best_d = np.full(len(pts), np.inf)
    step = max(1, _CHUNK // mesh.n_cells)
    P = pts.detach()
    for start in range(0, len(pts), step):  # chunks of points: bounded memory, not a hot path
        chunk = P[start : start + step]
        inside = ((chunk[:, None] >= lo) & (chunk[:, None] <= hi)).all(-1)
        pi, ci = torch.nonzero(inside, as_tuple=True)
        if len(pi) == 0:
            continue
        xi = _newton(el, coords[ci].cpu().numpy(), chunk[pi].cpu().numpy(), iterations)
        d = reference_distance(mesh.cell_type, xi)
        d[~np.isfinite(d)] = np.inf
        gi = pi.cpu().numpy() + start
        order = np.lexsort((d, gi))  # per point, its nearest candidate first
        first = order[np.r_[True, gi[order][1:] != gi[order][:-1]]]
        better = d[first] < best_d[gi[first]]
        take = first[better]
        best_d[gi[take]], best_xi[gi[take]] = d[take], xi[take]
        take_t = torch.as_tensor(take, device=x.device)
        best_cell[torch.as_tensor(gi[take], device=x.device)] = ci[take_t]
    outside = ~(best_d <= tol)
    if outside.any():
        i = int(np.nonzero(outside)[0][0])
        raise TorchFEMError(
            f"{int(outside.sum())} of {len(pts)} points lie outside the mesh, e.g. point {i} "
            f"at {P[i].tolist()}"
        )
    # one Newton step with gradients: ξ moves with the points and nodes to first order
    xi0 = best_xi
    N = torch.as_tensor(el.shape(xi0), dtype=x.dtype, device=x.device)
    dN = torch.as_tensor(el.shape_grad(xi0), dtype=x.dtype, device=x.device)
    cx = x[mesh.cells[best_cell]]  # (p, k, d) with gradients
    J = torch.einsum("pad,pai->pid", dN, cx)
    r = torch.einsum("pa,pai->pi", N, cx) - pts
    xi = torch.as_tensor(xi0, dtype=x.dtype, device=x.device)
    xi = xi - torch.linalg.solve(J, r[..., None])[..., 0]
    return best_cell, xi


def _newton(el, coords: np.ndarray, targets: np.ndarray, iterations: int) -> np.ndarray:
    """Reference coordinates (n, dim) with x(ξ) = target in each of n cells (numpy, batched)."""
    xi = np.repeat(el.centroid, len(coords), axis=0)
    scale = np.abs(coords).max() + 1.0
    for _ in range(iterations):
        N, dN = el.shape(xi), el.shape_grad(xi)
        r = np.einsum("pa,pai->pi", N, coords) - targets
        J = np.einsum("pad,pai->pid", dN, coords)
        ok = np.abs(np.linalg.det(J)) > 1e-300
        J[~ok] = np.eye(el.dim)
        dxi = np.linalg.solve(J, r[..., None])[..., 0]
        xi = np.clip(xi - dxi, -3.0, 3.0)  # far candidates stay finite (and outside)
        if np.abs(r).max() < 1e-14 * scale:
            break
    return xi
