"""Cage deformation of 2D outlines (Musialski et al. 2016, §5.2 and Fig. 10; Bharaj et al. 2015).

The outline's triangulation is embedded in a cage polygon with n control points by mean-value
coordinates (Floater 2003; Hormann & Floater 2006): every point is a fixed affine combination
x = Σ_j w_j(x) c_j of the cage vertices, so moving the cage moves the bar's outline and its
interior linearly. Three of the 2n cage dofs are fixed to remove rigid motion (translation and
rotation leave the spectrum unchanged), leaving a (2n − 3)-dimensional design space; with a
mirror-symmetric cage and ``symmetric=True`` only symmetric cage motions are kept (the fixed dof
is then the x translation). The plate thickness stays constant, so the bar is still cut from
plate, but its silhouette changes.

Each free cage displacement goes through the soft clamp into ±``bound`` (Musialski et al. 2016,
§5.3), which keeps the cage from folding; a deformation that would still invert a triangle is
reported by :meth:`CageBar.is_valid` so the optimizer rejects the step.
"""

from __future__ import annotations

import numpy as np
import torch

from torchfem.errors import TorchFEMError
from torchfem.harmonics import SoftClamp
from torchfem.materials import Isotropic

from .bar import ExtrudedBar, _mirror_map


def mean_value_coordinates(points, cage) -> torch.Tensor:
    """Mean-value coordinates of points strictly inside a simple polygon.

    w_j = (tan(α_{j−1}/2) + tan(α_j/2)) / r_j, normalized to sum to one, with r_j = |c_j − x|
    and α_j the signed angle at x between c_j − x and c_{j+1} − x; tan(α/2) is evaluated as
    det / (r_j r_{j+1} + dot), which holds for non-convex cages too (Hormann & Floater 2006).

    Parameters
    ----------
    points : (p, 2) tensor or array.
    cage : (n, 2) polygon vertices, counter-clockwise.

    Returns
    -------
    (p, n) weights: rows sum to one and reproduce the points, W @ cage = points
    (linear precision). Differentiable in ``points`` and ``cage``.
    """
    x = torch.as_tensor(points, dtype=torch.float64)
    c = torch.as_tensor(cage, dtype=x.dtype, device=x.device)
    s = c[None, :, :] - x[:, None, :]  # (p, n, 2)
    s1 = torch.roll(s, -1, dims=1)
    r = s.norm(dim=-1)
    r1 = torch.roll(r, -1, dims=1)
    det = s[..., 0] * s1[..., 1] - s[..., 1] * s1[..., 0]
    dot = (s * s1).sum(-1)
    t = det / (r * r1 + dot)  # tan(α_j / 2)
    w = (torch.roll(t, 1, dims=1) + t) / r
    return w / w.sum(1, keepdim=True)


def make_cage(outline, n: int = 9, margin: float = 0.15, symmetric: bool = False) -> np.ndarray:
    """A cage of ``n`` points around an outline: the convex hull grown by ``margin`` × its
    largest extent, sampled evenly by arc length from its rightmost point on the y = c_y line
    (so a mirror-symmetric outline gives a mirror-symmetric cage); the margin grows until the
    cage polygon holds the outline with room to spare. Returns (n, 2) counter-clockwise."""
    from shapely.geometry import Point, Polygon
    from shapely.geometry.polygon import orient

    if n < 3:
        raise TorchFEMError(f"a cage needs at least 3 control points, got {n}")
    if margin <= 0:
        raise TorchFEMError(f"the cage margin must be positive, got {margin}")
    poly = np.asarray(outline, dtype=float)
    hull = Polygon(poly).convex_hull
    size = float(np.ptp(poly, axis=0).max())
    cy = 0.0 if symmetric else float(hull.centroid.y)
    m = margin
    for _ in range(20):
        ring = orient(hull.buffer(m * size, quad_segs=32), 1.0).exterior
        s0 = ring.project(Point(poly[:, 0].max() + 10 * size, cy))
        s = s0 + ring.length * np.arange(n) / n
        cage = np.array([ring.interpolate(v % ring.length).coords[0] for v in s])
        if symmetric:
            k = np.arange(n)
            mirror = cage[(-k) % n] * np.array([1.0, -1.0])
            cage = 0.5 * (cage + mirror)
        if Polygon(cage).is_valid and Polygon(cage).buffer(-0.02 * m * size).contains(
            Polygon(poly)
        ):
            return cage
        m *= 1.5
    raise TorchFEMError(f"no {n}-point cage holds the outline; use more control points")


class CageBar(ExtrudedBar):
    """A bar of constant thickness whose outline follows a deformation cage.

    Parameters
    ----------
    points : (v, 2) outline triangulation vertices in metres.
    triangles : (t, 3) counter-clockwise.
    material : :class:`~torchfem.materials.Isotropic`.
    cage : (n, 2) counter-clockwise cage polygon holding every point strictly inside
        (see :func:`make_cage`).
    thickness : the plate thickness in metres (constant).
    bound : largest displacement of a cage dof, as a fraction of the mean cage edge length.
    symmetric : keep the deformation mirror-symmetric about y = 0 (the cage and triangulation
        must be symmetric).
    """

    def __init__(
        self,
        points,
        triangles,
        material: Isotropic,
        cage,
        thickness: float = 0.01,
        bound: float = 0.3,
        symmetric: bool = False,
    ):
        self.points = np.asarray(points, dtype=float)
        self.triangles = np.asarray(triangles, dtype=np.int64)
        self.material = material
        self.cage = torch.as_tensor(np.asarray(cage, dtype=float))
        if float(thickness) <= 0:
            raise TorchFEMError(f"the plate thickness must be positive, got {thickness}")
        self.plate = float(thickness)
        self.bounds = (0.0, self.plate)  # the height map of a result: thickness / plate
        edge = float((self.cage - torch.roll(self.cage, -1, 0)).norm(dim=1).mean())
        if not 0 < bound < 0.5:
            raise TorchFEMError(f"the cage bound must be a fraction in (0, 0.5), got {bound}")
        self.clamp = SoftClamp(-bound * edge, bound * edge)
        self.weights = mean_value_coordinates(self.points, self.cage)
        if not torch.isfinite(self.weights).all() or (self.weights.sum(1) - 1).abs().max() > 1e-9:
            raise TorchFEMError("the cage must hold every outline point strictly inside")
        self.mirror = _mirror_map(self.points) if symmetric else None
        if symmetric and (self.mirror is None or _mirror_map(self.cage.numpy()) is None):
            raise TorchFEMError(
                "symmetric=True needs an outline mesh and cage symmetric about y = 0"
            )
        self.dof_map = torch.as_tensor(_cage_dofs(self.cage.numpy(), symmetric))  # (2n, m)
        self.shift = torch.zeros(self.dof_map.shape[1], dtype=torch.float64)
        self._build_connectivity()

    @property
    def n_params(self) -> int:
        return self.dof_map.shape[1]

    def displacements(self, alpha: torch.Tensor) -> torch.Tensor:
        """Cage vertex displacements (n, 2) in metres."""
        d = self.dof_map.to(alpha) @ self.clamp(alpha + self.shift.to(alpha))
        return d.reshape(-1, 2)

    def deformed_cage(self, alpha: torch.Tensor) -> torch.Tensor:
        return self.cage.to(alpha) + self.displacements(alpha)

    def outline_points(self, alpha: torch.Tensor) -> torch.Tensor:
        """The deformed triangulation vertices (v, 2): W (c + d)."""
        return self.weights.to(alpha) @ self.deformed_cage(alpha)

    def thickness(self, alpha: torch.Tensor) -> torch.Tensor:
        return torch.full((len(self.points),), self.plate, dtype=alpha.dtype, device=alpha.device)

    def recentre(self, alpha: torch.Tensor) -> torch.Tensor:
        """Make the current cage the clamp's origin (Musialski et al. 2016, §5.3); returns α = 0."""
        # clamp(0 + s') = clamp(α + s): the same cage, expressed from α = 0
        self.shift = (alpha.detach() + self.shift.to(alpha)).clone()
        return torch.zeros_like(alpha)

    def is_valid(self, alpha: torch.Tensor) -> bool:
        """False where the deformation folds a triangle (non-positive area)."""
        p = self.outline_points(alpha.detach())[torch.as_tensor(self.triangles)]
        u, v = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
        area = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
        return bool((area > 1e-3 * float(area.abs().mean())).all())

    def nodes(self, alpha: torch.Tensor) -> torch.Tensor:
        """Node coordinates (n_nodes, 3): the deformed outline, top z = 0, bottom z = −t."""
        p = self.outline_points(alpha)
        e = torch.as_tensor(self.edges, device=p.device)
        mid = 0.5 * (p[e[:, 0]] + p[e[:, 1]])
        xy = torch.cat([p, p, mid, mid, p])
        nv, ne = len(p), len(e)
        t = self.plate
        z = torch.cat(
            [
                torch.full((nv,), -t, dtype=p.dtype, device=p.device),
                torch.zeros(nv, dtype=p.dtype, device=p.device),
                torch.full((ne,), -t, dtype=p.dtype, device=p.device),
                torch.zeros(ne, dtype=p.dtype, device=p.device),
                torch.full((nv,), -0.5 * t, dtype=p.dtype, device=p.device),
            ]
        )
        return torch.cat([xy, z[:, None]], dim=1)


def _cage_dofs(cage: np.ndarray, symmetric: bool) -> np.ndarray:
    """The map (2n, m) from free parameters to cage displacements (x0, y0, x1, y1, …).

    Asymmetric: all 2n dofs but 3 — both of vertex 0 and, at the vertex j farthest from it,
    the component normal to c_j − c_0 (an infinitesimal rotation about c_0); j's tangential
    component is kept as one parameter. Symmetric: a vertex above the axis carries x and y for
    itself and its mirror image (x, −y); a vertex on the axis only x; vertex 0's x is fixed.
    """
    n = len(cage)
    cols = []
    if not symmetric:
        j = int(np.argmax(np.linalg.norm(cage - cage[0], axis=1)))
        tangent = (cage[j] - cage[0]) / np.linalg.norm(cage[j] - cage[0])
        for v in range(1, n):
            if v == j:
                col = np.zeros(2 * n)
                col[2 * v : 2 * v + 2] = tangent
                cols.append(col)
                continue
            for a in range(2):
                col = np.zeros(2 * n)
                col[2 * v + a] = 1.0
                cols.append(col)
        return np.stack(cols, axis=1)
    mirror = _mirror_map(cage)
    scale = float(np.ptp(cage, axis=0).max())
    for v in range(n):
        w = int(mirror[v])
        on_axis = abs(cage[v, 1]) < 1e-9 * scale
        if on_axis:
            if v == 0:
                continue  # fixes the x translation
            col = np.zeros(2 * n)
            col[2 * v] = 1.0
            cols.append(col)
        elif cage[v, 1] > 0:
            cx, cy = np.zeros(2 * n), np.zeros(2 * n)
            cx[2 * v] = cx[2 * w] = 1.0
            cy[2 * v + 1], cy[2 * w + 1] = 1.0, -1.0
            cols += [cx, cy]
    if not cols:
        raise TorchFEMError("the symmetric cage leaves no free dof: use more control points")
    if abs(cage[0, 1]) >= 1e-9 * scale:
        raise TorchFEMError("a symmetric cage must start on the axis (vertex 0 at y = 0)")
    return np.stack(cols, axis=1)
