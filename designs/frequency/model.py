"""The model a frequency problem describes: an extruded plate (thickness field or cage) along an
outline, or the offset-surface bell."""

from __future__ import annotations

import numpy as np

from torchfem.errors import TorchFEMError
from torchfem.materials import Isotropic

from .bar import ExtrudedBar
from .bell import OffsetSolid, bell_surface
from .cage import CageBar, make_cage
from .outline import fish, read_outline, rectangle, rectangle_mesh, star, triangulate
from .problem import Problem

#: The most triangles a plate mesh may have (or vertices a bell surface): some 400 times the
#: finest mesh of the docs (480 triangles). Every triangle carries a column of harmonics through
#: the dense eigen-solves, so a mesh size typed in millimetres instead of metres would exhaust
#: memory long before it finished; refused before meshing instead.
MAX_ELEMENTS = 200_000


def build_model(problem: Problem) -> ExtrudedBar:
    """The model of ``problem`` (its None fields resolved): an :class:`ExtrudedBar`, a
    :class:`~designs.frequency.CageBar` (``param="cage"``) or an
    :class:`~designs.frequency.OffsetSolid` (the bell)."""
    p = problem.resolved()
    material = Isotropic(p.E, p.nu, p.density)
    if p.is_bell:
        _check_size(p.n_around * p.n_profile, "bell vertices", "fewer n_around or n_profile")
        V, F = bell_surface(p.height, p.mouth_radius, p.n_around, p.n_profile)
        return OffsetSolid(V, F, material, p.thickness, tuple(p.bounds), p.n_harmonics)
    symmetric = p.modes == "vertical"
    pts, tri, poly = _triangulation(p, symmetric)
    if p.param == "cage":
        cage = make_cage(poly, p.cage_points, symmetric=symmetric)
        return CageBar(
            pts, tri, material, cage, thickness=p.thickness, bound=p.cage_bound,
            symmetric=symmetric,
        )  # fmt: skip
    return ExtrudedBar(
        pts, tri, material, thickness=p.thickness, bounds=tuple(p.bounds),
        n_harmonics=p.n_harmonics, symmetric=symmetric,
    )  # fmt: skip


def _triangulation(p: Problem, symmetric: bool):
    """Points (n, 2), triangles (t, 3) and outline polygon of a plate; exactly mirror-symmetric
    about y = 0 when ``symmetric``."""
    h = p.mesh_size
    if p.shape == "bar":
        nx = 2 * max(1, round(p.length / h / 2))
        ny = 2 * max(1, round(p.width / h / 2))
        _check_size(2 * nx * ny, "triangles", f"a mesh_size above {h:g} m")
        pts, tri = rectangle_mesh(p.length, p.width, nx, ny)
        return pts, tri, rectangle(p.length, p.width)
    if p.shape == "fish":
        poly = fish(p.length)
    elif p.shape == "star":
        poly = star(p.length / 2, 0.55 * p.length / 2)
    else:
        poly = read_outline(p.shape, p.outline_scale)
    from shapely.geometry import Polygon

    area = Polygon(poly).area
    _check_size(area / (np.sqrt(3) / 4 * h * h), "triangles", f"a mesh_size above {h:g} m")
    if symmetric:
        _check_symmetric(poly)
        pts, tri = _mirror_triangulation(poly, h)
    else:
        pts, tri = triangulate(poly, h)
    return pts, tri, poly


def _check_size(n, what, advice) -> None:
    if n > MAX_ELEMENTS:
        raise TorchFEMError(
            f"the model would have about {n:.3g} {what}, more than the {MAX_ELEMENTS:,} this "
            f"design solves: use {advice}"
        )


def _check_symmetric(poly) -> None:
    from shapely.affinity import scale
    from shapely.geometry import Polygon

    p = Polygon(poly)
    m = scale(p, 1, -1, origin=(0, 0))
    if p.symmetric_difference(m).area > 1e-6 * p.area:
        raise TorchFEMError(
            "modes='vertical' needs an outline symmetric about y = 0; use modes='all'"
        )


def _mirror_triangulation(poly, h):
    """Triangulate the upper half and mirror it, so the mesh is exactly symmetric."""
    from shapely.geometry import Polygon, box

    p = Polygon(poly)
    lo, hi = np.asarray(p.bounds[:2]), np.asarray(p.bounds[2:])
    half = p.intersection(box(lo[0] - 1, 0.0, hi[0] + 1, hi[1] + 1))
    up, tu = triangulate(np.asarray(half.exterior.coords)[:-1], h)
    on_axis = np.abs(up[:, 1]) < 1e-12 * max(1.0, np.abs(up).max())
    n = len(up)
    mirror_idx = np.where(on_axis, np.arange(n), n + np.cumsum(~on_axis) - 1)
    low = up[~on_axis] * np.array([1.0, -1.0])
    points = np.concatenate([up, low])
    tl = mirror_idx[tu][:, [0, 2, 1]]
    return points, np.concatenate([tu, tl])
