"""Nodal stress (or any field) recovery from values at quadrature points.

Finite-element stresses are accurate at the quadrature points and poor at the nodes, where
designs and failure criteria read them. Three recoveries to nodes, from per-cell samples:

- :func:`extrapolate_to_nodes`: each cell's Gauss-point values fitted by its shape functions
  (least squares when the points and nodes differ in number, the linear corner functions when
  there are fewer points than nodes) and evaluated at its nodes, then averaged over the cells
  at each node. Linear in the samples: differentiable and cheap.
- :func:`patch_recovery`: Zienkiewicz and Zhu's superconvergent patch recovery (SPR; IJNME 33,
  1992, 1331-1364): around every vertex a least-squares polynomial (the terms of the element's
  shape functions) through the Gauss-point samples of the cells sharing it, evaluated at the
  patch's nodes. The recovered field of the ZZ error estimate.
- :func:`average_to_nodes` (:mod:`torchfem.quantities`): the plain mean of one value per cell.

:func:`interpolate_at` evaluates a nodal field at arbitrary points (the cell that contains each
point, the inverse isoparametric map, the shape functions).

Examples
--------
>>> import torch
>>> from torchfem import Elasticity, Grid
>>> from torchfem.recovery import extrapolate_to_nodes
>>> model = Elasticity(Grid((4, 2))).fix(box=([0, 0], [0, 2]))
>>> sol = model.add_force(box=([4, 0], [4, 2]), force=[0.1, 0.0]).solve()
>>> extrapolate_to_nodes(model.mesh, sol.stress("gauss")).shape   # (cases, nodes, Voigt)
torch.Size([1, 15, 3])
"""

from __future__ import annotations

import itertools

import numpy as np
import torch

from .elements import CORNER_TYPES, Element, element_for
from .errors import TorchFEMError
from .locate import locate_points
from .mesh_tools import boundary_faces_by_size

__all__ = [
    "extrapolate_to_nodes",
    "extrapolation_matrix",
    "interpolate_at",
    "patch_recovery",
    "polynomial_exponents",
    "sampling_points",
]


def _corners(element: Element) -> Element:
    """The linear element on the corners of a quadratic one (the element itself if linear)."""
    kind = CORNER_TYPES.get(element.cell_type)
    return element if kind is None else element_for(kind)


def degree(element: Element) -> int:
    """Polynomial degree of the element's displacement: 2 with mid-edge nodes, else 1."""
    return 2 if element.cell_type in CORNER_TYPES else 1


def extrapolation_matrix(element: Element, points: np.ndarray | None = None) -> np.ndarray:
    """The (n_nodes, n_q) matrix E taking values at reference ``points`` (n_q, dim; the
    stiffness quadrature by default) of a cell to values at its nodes.

    The samples are fitted by least squares with the element's own shape functions when there
    are at least as many points as nodes (exactly when as many: the Q4's 2×2, the H8's 2×2×2),
    else with the corner (linear) element's functions (T6's 3 points, T10's 8), else with a
    constant (T3, T4: one point); the fit is then evaluated at every node, mid-edge nodes
    included. A field the fit contains is reproduced exactly.
    """
    pts = element.rule(element.stiffness_degree)[0] if points is None else np.asarray(points)
    n_q = len(pts)
    low = _corners(element)
    if n_q >= element.n_nodes:
        fit, at_nodes = element.shape(pts), np.eye(element.n_nodes)
    elif n_q >= low.n_nodes:
        fit, at_nodes = low.shape(pts), low.shape(element.ref_nodes)
    else:
        fit, at_nodes = np.ones((n_q, 1)), np.ones((element.n_nodes, 1))
    return at_nodes @ np.linalg.pinv(fit)


def extrapolate_to_nodes(mesh, values: torch.Tensor, points: np.ndarray | None = None):
    """Nodal values (..., n_nodes, c) from per-cell values at reference ``points``
    (..., n_cells, n_q, c): each cell's values extrapolated to its nodes by
    :func:`extrapolation_matrix`, then averaged over the cells sharing each node."""
    E = torch.as_tensor(extrapolation_matrix(mesh.element, points), dtype=values.dtype)
    per_cell = torch.einsum("aq,...cqv->...cav", E.to(values.device), values)
    return _mean_at_nodes(mesh, per_cell)


def _mean_at_nodes(mesh, per_cell: torch.Tensor) -> torch.Tensor:
    """Mean over the cells at each node of per-cell nodal values (..., n_cells, k, c)."""
    idx = mesh.cells.reshape(-1)
    flat = per_cell.reshape(*per_cell.shape[:-3], -1, per_cell.shape[-1])
    out = flat.new_zeros(*flat.shape[:-2], mesh.n_nodes, flat.shape[-1]).index_add(-2, idx, flat)
    return out / torch.bincount(idx, minlength=mesh.n_nodes).to(out)[:, None]


def sampling_points(element: Element) -> np.ndarray:
    """Sampling points of the patch fits (reference coordinates, (n_q, dim)): the stiffness
    quadrature, whose stresses :meth:`~torchfem.Solution.stress` gives at ``"gauss"``."""
    return element.rule(element.stiffness_degree)[0]


def polynomial_exponents(element: Element) -> np.ndarray:
    """Exponents (n_terms, dim) of the monomials of the patch polynomial: the terms of the
    element's own shape functions, as Zienkiewicz and Zhu take them: multilinear for the Q4 and
    H8 (1, x, y, xy; ...), serendipity for the Q8 (complete quadratic, x²y, xy²), complete
    linear or quadratic for simplices and wedges."""
    d, p = element.dim, degree(element)
    full = np.array(list(itertools.product(range(p + 1), repeat=d)))
    if element.cell_type in ("quad", "hexahedron"):
        keep = full.max(1) <= 1
    elif element.cell_type == "quad8":
        keep = (full.sum(1) <= 2) | ((full.sum(1) == 3) & (full.max(1) == 2))
    else:
        keep = full.sum(1) <= p
    terms = full[keep]
    return terms[np.lexsort((*terms.T[::-1], terms.sum(1)))]  # by total degree


def _monomials(x: torch.Tensor, exponents: np.ndarray) -> torch.Tensor:
    """The monomials ∏ x_i^e_i at points x (..., d) for exponents (n_terms, d): (..., n_terms).
    Powers by repeated products (``pow`` has a NaN gradient at 0 for exponent 0)."""
    powers = [torch.ones_like(x)]
    for _ in range(int(exponents.max())):
        powers.append(powers[-1] * x)
    table = torch.stack(powers, dim=-1)  # (..., d, max + 1)
    d = x.shape[-1]
    return torch.stack(
        [torch.prod(table[..., range(d), list(e)], dim=-1) for e in exponents], dim=-1
    )


def patch_recovery(mesh, values: torch.Tensor, points: np.ndarray | None = None, nodes=None):
    """Superconvergent patch recovery (Zienkiewicz & Zhu 1992) to nodes, (..., n_nodes, c).

    Parameters
    ----------
    mesh : the mesh the values live on.
    values : (..., n_cells, n_q, c) samples at reference ``points`` of every cell (by default
        :func:`sampling_points`).
    points : (n_q, dim) reference coordinates of the samples.
    nodes : (n_nodes, dim) coordinates replacing the mesh's.

    Notes
    -----
    Each vertex v (a cell corner) owns the patch of cells around it. A polynomial with the terms
    of :func:`polynomial_exponents`, in coordinates centred on v and scaled by the patch size,
    is fitted to the patch's samples by least squares (the normal equations of every patch
    are assembled at once and solved as one batch). A patch with too few samples or an
    ill-conditioned fit is dropped, and so are the patches of boundary vertices, whose
    one-sided fits are poor. Interior vertices take their own patch's value; every other node
    (mid-edge nodes, boundary vertices) the mean of the interior patches that contain it, else
    (a corner cell without interior vertex) the nearest interior patch's. Without any interior
    patch (a mesh one cell thick) the values are those of :func:`extrapolate_to_nodes`.
    """
    el = mesh.element
    pts = sampling_points(el) if points is None else np.asarray(points)
    coords = mesh.cell_coords(nodes).to(values.dtype)  # (m, k, d)
    x = mesh.nodes if nodes is None else nodes
    x = x.to(values.dtype)
    N = torch.as_tensor(el.shape(pts), dtype=values.dtype, device=values.device)
    X = torch.einsum("qa,cad->cqd", N, coords)  # (m, q, d) sample positions
    n, m = mesh.n_nodes, mesh.n_cells
    kc, terms = _corners(el).n_nodes, polynomial_exponents(el)
    if values.shape[-3:-1] != (m, len(pts)):
        raise TorchFEMError(
            f"values must be (..., {m}, {len(pts)}, c) at the sampling points, "
            f"got {tuple(values.shape)}"
        )
    # every (cell, corner) pair adds the cell's samples to the patch of that corner's vertex
    cell = torch.arange(m, device=mesh.device).repeat_interleave(kc)
    vert = mesh.cells[:, :kc].reshape(-1)
    dist = (X[cell] - x[vert][:, None]).norm(dim=-1).amax(-1).detach()
    size = dist.new_zeros(n).scatter_reduce(0, vert, dist, "amax").clamp_min(1e-300)
    P = _monomials((X[cell] - x[vert][:, None]) / size[vert][:, None, None], terms)  # (pairs, q, b)
    nb = P.shape[-1]
    A = P.new_zeros(n, nb, nb).index_add(0, vert, P.transpose(1, 2) @ P)
    rhs = torch.einsum("rqb,...rqv->...rbv", P, values[..., cell, :, :])
    rhs = rhs.new_zeros(*rhs.shape[:-3], n, nb, values.shape[-1]).index_add(-3, vert, rhs)
    count = torch.bincount(vert, minlength=n) * len(pts)
    ev = torch.linalg.eigvalsh(A.detach())
    valid = (count >= nb) & (ev[:, 0] > 1e-8 * ev[:, -1].clamp_min(1e-300))
    eye = torch.eye(nb, dtype=A.dtype, device=A.device)
    a = torch.linalg.solve(torch.where(valid[:, None, None], A, eye), rhs)  # (..., n, b, c)
    # evaluate each patch at every node of its cells, once per (vertex, node) pair
    key = torch.unique(vert[:, None] * n + mesh.cells[cell])
    pv, pn = key // n, key % n
    at = _monomials((x[pn] - x[pv]) / size[pv][:, None], terms)  # (pairs, b)
    vals = torch.einsum("rb,...rbv->...rv", at, a[..., pv, :, :])
    interior = torch.ones(n, dtype=torch.bool, device=mesh.device)
    for faces in boundary_faces_by_size(mesh).values():  # wedges have two face types
        interior[faces.reshape(-1)] = False
    good = valid[pv] & interior[pv]
    own = good & (pv == pn)
    centres = torch.nonzero(valid & interior).reshape(-1)
    if len(centres) == 0:  # no interior patch at all (a mesh one cell thick)
        return extrapolate_to_nodes(mesh, values, pts)
    # nodes in no interior patch (a corner in one triangle): the nearest interior patch
    from scipy.spatial import cKDTree

    _, j = cKDTree(x[centres].detach().cpu().numpy()).query(x.detach().cpu().numpy())
    near = centres[torch.as_tensor(j, device=mesh.device)]
    at = _monomials((x - x[near]) / size[near][:, None], terms)
    out = torch.einsum("nb,...nbv->...nv", at, a[..., near, :, :])
    for weight in (good, own):  # later rules win where they apply
        w = weight.to(vals.dtype)
        total = w.new_zeros(n).index_add(0, pn, w)
        mean = (
            vals.new_zeros(*vals.shape[:-2], n, vals.shape[-1]).index_add(-2, pn, vals * w[:, None])
            / total.clamp_min(1)[:, None]
        )
        out = torch.where((total > 0)[:, None], mean, out)
    return out


def interpolate_at(mesh, nodal_values: torch.Tensor, points, nodes=None, tol: float = 1e-6):
    """A nodal field (..., n_nodes, c) at physical ``points`` (n_points, dim): (..., n_points, c).

    Each point is located in a cell and mapped to reference coordinates
    (:func:`~torchfem.locate.locate_points`), where the cell's shape functions interpolate its
    nodal values. Differentiable in ``nodal_values``, ``points`` and ``nodes`` (the reference
    coordinates follow them to first order). Raises :class:`TorchFEMError` for points outside
    the mesh (``tol``: how far outside a cell, in reference coordinates).
    """
    el = mesh.element
    x = mesh.nodes if nodes is None else nodes
    pts = torch.as_tensor(points, dtype=x.dtype, device=x.device)
    cells, xi = locate_points(mesh, pts, nodes=x, tol=tol)
    N = torch.as_tensor(el.shape(xi.detach().cpu().numpy()), dtype=x.dtype, device=x.device)
    dN = torch.as_tensor(el.shape_grad(xi.detach().cpu().numpy()), dtype=x.dtype, device=x.device)
    N = N + torch.einsum("pad,pd->pa", dN, xi - xi.detach())  # first-order in the moving ξ
    v = nodal_values[..., mesh.cells[cells], :]  # (..., p, k, c)
    return torch.einsum("pa,...pac->...pc", N.to(v.dtype), v)
