"""2D outlines of metallophone bars and their triangulations.

Outlines are closed polygons (n, 2) in metres, counter-clockwise, without the repeated first
point. Procedural ones: :func:`rectangle`, :func:`fish`, :func:`star`; files:
:func:`read_outline` (x y rows as .csv/.txt, or the first path of an .svg). :func:`triangulate`
meshes an outline with near-equilateral triangles (a lattice inside, the sampled boundary, scipy's
Delaunay, and shapely to drop triangles outside); :func:`rectangle_mesh` gives the structured,
mirror-symmetric triangulation the built-in bar uses.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from torchfem.errors import TorchFEMError


def rectangle(length: float, width: float) -> np.ndarray:
    """Corners of a length × width rectangle centred at the origin, (4, 2)."""
    a, b = length / 2, width / 2
    return np.array([[-a, -b], [a, -b], [a, b], [-a, b]], dtype=float)


def fish(length: float = 0.2, n: int = 40) -> np.ndarray:
    """A fish-like outline of the given length: a rounded, slightly asymmetric body (head at +x)
    and a forked tail fin, (2n + 3, 2)."""
    L = length
    s = np.linspace(1, 0, n, endpoint=False)[::-1][::-1]  # head (s = 1) → tail root (s → 0)
    x = -0.3 * L + 0.8 * L * s
    bump = np.sin(np.pi * np.clip(s, 0, 1)) ** 0.6
    upper = np.column_stack([x, 0.04 * L * (1 - s) + 0.17 * L * bump])
    lower = np.column_stack([x, -(0.035 * L * (1 - s) + 0.14 * L * bump)])[::-1]
    head = np.array([[0.5 * L, 0.0]])
    tail = np.array(
        [
            [-0.3 * L, 0.04 * L],
            [-0.5 * L, 0.17 * L],
            [-0.42 * L, 0.0],
            [-0.5 * L, -0.15 * L],
            [-0.3 * L, -0.035 * L],
        ]
    )
    poly = np.concatenate([head, upper[1:], tail, lower[:-1]])
    return validate_outline(_ccw(_dedupe(poly)))


def star(r_outer: float = 0.08, r_inner: float = 0.045, points: int = 5) -> np.ndarray:
    """A star with ``points`` tips, (2 * points, 2)."""
    if points < 3:
        raise TorchFEMError(f"a star needs at least 3 points, got {points}")
    t = np.pi / 2 + np.arange(2 * points) * np.pi / points
    r = np.where(np.arange(2 * points) % 2 == 0, r_outer, r_inner)
    return np.column_stack([r * np.cos(t), r * np.sin(t)])


def read_outline(path, scale: float = 1.0) -> np.ndarray:
    """An outline from a file: rows of ``x y`` (.csv, .txt; comma or whitespace separated) or
    the first path of an .svg (sampled), multiplied by ``scale`` (e.g. 1e-3 for mm)."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"outline file not found: {p}")
    if p.suffix.lower() == ".svg":
        from svgelements import SVG
        from svgelements import Path as SvgPath

        paths = [e for e in SVG.parse(str(p)).elements() if isinstance(e, SvgPath)]
        if not paths:
            raise TorchFEMError(f"{p} holds no path")
        path0 = paths[0]
        pts = np.array([(q.x, q.y) for q in (path0.point(t) for t in np.linspace(0, 1, 200))])
        pts[:, 1] *= -1  # SVG's y points down
    elif p.suffix.lower() in (".csv", ".txt"):
        text = p.read_text().replace(",", " ")
        pts = np.array(
            [
                [float(v) for v in ln.split()[:2]]
                for ln in text.splitlines()
                if ln.strip() and not ln.lstrip().startswith("#")
            ]
        )
    else:
        raise TorchFEMError(f"unsupported outline file {p.name}: use .csv, .txt or .svg")
    return validate_outline(_ccw(_dedupe(pts * scale)))


def validate_outline(poly: np.ndarray) -> np.ndarray:
    """Check a polygon (n, 2): at least 3 points, finite, simple (no self-intersection)."""
    from shapely.geometry import Polygon

    poly = np.asarray(poly, dtype=float)
    if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3:
        raise TorchFEMError(f"an outline must be (n >= 3, 2) points, got {poly.shape}")
    if not np.isfinite(poly).all():
        raise TorchFEMError("the outline has NaN or inf coordinates")
    if not Polygon(poly).is_valid:
        raise TorchFEMError("the outline intersects itself")
    return poly


def triangulate(poly: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate the inside of a polygon with triangles of edge ≈ h.

    Returns
    -------
    points : (n, 2), triangles : (t, 3) counter-clockwise.
    """
    from scipy.spatial import Delaunay
    from shapely import contains_xy
    from shapely.geometry import Polygon

    poly = validate_outline(poly)
    shape = Polygon(poly)
    # boundary: every edge subdivided to length <= h
    bnd = []
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        k = max(1, int(np.ceil(np.linalg.norm(b - a) / h)))
        bnd.append(a + (b - a) * np.arange(k)[:, None] / k)
    bnd = np.concatenate(bnd)
    # interior: a triangular lattice, away from the boundary
    lo, hi = poly.min(0), poly.max(0)
    dy = h * np.sqrt(3) / 2
    ys = np.arange(lo[1] + dy / 2, hi[1], dy)
    pts = [
        np.column_stack(
            [
                np.arange(lo[0] + (i % 2) * h / 2, hi[0], h),
                np.full_like(np.arange(lo[0] + (i % 2) * h / 2, hi[0], h), y),
            ]
        )
        for i, y in enumerate(ys)
    ]
    lattice = np.concatenate(pts) if pts else np.zeros((0, 2))
    inner = shape.buffer(-0.55 * h)
    lattice = lattice[contains_xy(inner, lattice[:, 0], lattice[:, 1])] if len(lattice) else lattice
    points = np.concatenate([bnd, lattice])
    tri = Delaunay(points).simplices
    c = points[tri].mean(1)
    tri = tri[contains_xy(shape, c[:, 0], c[:, 1])]
    tri = _orient(points, tri)
    area = _areas(points, tri)
    tri = tri[area > 1e-6 * h * h]
    used = np.unique(tri)
    remap = np.full(len(points), -1)
    remap[used] = np.arange(len(used))
    return points[used], remap[tri]


def rectangle_mesh(length: float, width: float, nx: int, ny: int):
    """Structured triangulation of a centred rectangle, mirror-symmetric about y = 0 and x = 0
    (``nx``, ``ny`` even): each quad split along the diagonal that points away from the centre."""
    if nx % 2 or ny % 2 or nx < 2 or ny < 2:
        raise TorchFEMError(f"nx and ny must be even and >= 2, got {nx}, {ny}")
    x = np.linspace(-length / 2, length / 2, nx + 1)
    y = np.linspace(-width / 2, width / 2, ny + 1)
    X, Y = np.meshgrid(x, y, indexing="ij")
    points = np.column_stack([X.ravel(), Y.ravel()])
    idx = np.arange(len(points)).reshape(nx + 1, ny + 1)
    tris = []
    for i in range(nx):
        for j in range(ny):
            a, b, c, d = idx[i, j], idx[i + 1, j], idx[i + 1, j + 1], idx[i, j + 1]
            if (i < nx // 2) == (j < ny // 2):  # diagonal b-d
                tris += [[a, b, d], [b, c, d]]
            else:  # diagonal a-c
                tris += [[a, b, c], [a, c, d]]
    return points, np.array(tris)


def _areas(points, tri):
    p = points[tri]
    return 0.5 * (
        (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
        - (p[:, 2, 0] - p[:, 0, 0]) * (p[:, 1, 1] - p[:, 0, 1])
    )


def _orient(points, tri):
    tri = tri.copy()
    flip = _areas(points, tri) < 0
    tri[flip] = tri[flip][:, [0, 2, 1]]
    return tri


def _dedupe(pts):
    pts = np.asarray(pts, dtype=float)
    keep = np.ones(len(pts), dtype=bool)
    d = np.linalg.norm(np.diff(pts, axis=0, append=pts[:1]), axis=1)
    keep &= d > 1e-12 * max(1.0, float(np.abs(pts).max()))
    return pts[keep]


def _ccw(pts):
    x, y = pts[:, 0], pts[:, 1]
    signed = 0.5 * (x * np.roll(y, -1) - np.roll(x, -1) * y).sum()
    return pts if signed > 0 else pts[::-1].copy()
