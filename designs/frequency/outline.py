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
    """An outline from a file, multiplied by ``scale`` (e.g. 1e-3 for mm), (n, 2).

    ``.csv``/``.txt``: one point ``x y`` per row, separated by a comma, a semicolon or
    whitespace (further numeric columns are ignored); an optional header row of column names
    (``x,y``), blank rows and ``#`` comments are skipped; the polygon may repeat its first point
    at the end. ``.svg``: the first path, sampled. Anything else — other text where a number
    belongs, NaN or inf, fewer than 3 distinct points, a self-intersecting polygon — raises a
    :class:`~torchfem.errors.TorchFEMError` naming the file (and, for a bad row, its line)."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"outline file not found: {p}")
    try:
        factor = float(scale)
    except (TypeError, ValueError):
        factor = float("nan")
    if not (np.isfinite(factor) and factor > 0):
        raise TorchFEMError(f"the outline scale must be a positive number, got {scale!r}")
    suffix = p.suffix.lower()
    if suffix == ".svg":
        pts = _read_svg(p)
    elif suffix in (".csv", ".txt"):
        pts = _read_rows(p)
    else:
        raise TorchFEMError(f"unsupported outline file {p.name}: use .csv, .txt or .svg")
    if len(pts) < 3:
        raise TorchFEMError(f"{p}: an outline needs at least 3 points, the file holds {len(pts)}")
    try:
        return validate_outline(_ccw(_dedupe(pts * factor)))
    except TorchFEMError as exc:
        raise TorchFEMError(f"{p}: {exc}") from None


def _read_rows(p: Path) -> np.ndarray:
    """The (n, 2) points of a text outline (see :func:`read_outline`)."""
    try:
        text = p.read_text(encoding="utf-8-sig")  # -sig: a spreadsheet's byte-order mark
    except UnicodeDecodeError:
        raise TorchFEMError(f"{p}: not a text file (expected UTF-8 rows 'x y')") from None
    expected = "two numbers x, y separated by a comma, semicolon or whitespace"
    rows, first = [], True
    for number, line in enumerate(text.splitlines(), start=1):
        body = line.split("#", 1)[0].strip()
        if not body:
            continue
        sep = ";" if ";" in body else "," if "," in body else None
        fields = [f.strip().strip("\"'") for f in body.split(sep)]
        while fields and not fields[-1]:  # a trailing separator
            fields.pop()
        values = [_number(f) for f in fields]
        if first and all(v is None for v in values):
            first = False  # a header row of column names
            continue
        first = False
        bad = next((f for f, v in zip(fields, values, strict=True) if v is None), None)
        if len(fields) < 2 or bad is not None:
            got = f"{bad!r} in " if bad is not None else ""
            hint = " (a decimal comma? write 1.5, not 1,5)" if sep == ";" and "," in body else ""
            raise TorchFEMError(f"{p}, line {number}: expected {expected}; got {got}{line!r}{hint}")
        if not all(np.isfinite(values[:2])):
            raise TorchFEMError(
                f"{p}, line {number}: coordinates must be finite numbers, got {line.strip()!r}"
            )
        rows.append(values[:2])
    if not rows:
        raise TorchFEMError(f"{p} holds no points: expected rows of {expected}")
    return np.array(rows, dtype=float)


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def _read_svg(p: Path) -> np.ndarray:
    from svgelements import SVG
    from svgelements import Path as SvgPath

    try:
        elements = list(SVG.parse(str(p)).elements())
    except Exception as exc:  # svgelements raises the XML parser's errors, of several types
        raise TorchFEMError(f"{p}: not a readable SVG file ({exc})") from None
    paths = [e for e in elements if isinstance(e, SvgPath) and len(e) > 0]
    if not paths:
        raise TorchFEMError(f"{p} holds no path")
    path0 = paths[0]
    pts = np.array([(q.x, q.y) for q in (path0.point(t) for t in np.linspace(0, 1, 200))])
    pts[:, 1] *= -1  # SVG's y points down
    return pts


def validate_outline(poly: np.ndarray) -> np.ndarray:
    """Check a polygon (n, 2): at least 3 points, finite, enclosing an area, simple (no
    self-intersection)."""
    from shapely.geometry import Polygon
    from shapely.validation import explain_validity

    poly = np.asarray(poly, dtype=float)
    if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3:
        n = len(poly) if poly.ndim == 2 and poly.shape[1:] == (2,) else None
        got = f"{n} distinct point{'s' if n != 1 else ''}" if n is not None else f"{poly.shape}"
        raise TorchFEMError(f"an outline needs at least 3 points (n, 2), got {got}")
    if not np.isfinite(poly).all():
        raise TorchFEMError("the outline has NaN or inf coordinates")
    spread = np.linalg.svd(poly - poly.mean(0), compute_uv=False)
    if spread[1] <= 1e-9 * spread[0]:
        raise TorchFEMError("the outline encloses no area (its points lie on a line)")
    shape = Polygon(poly)
    if not shape.is_valid:
        raise TorchFEMError(f"the outline intersects itself ({explain_validity(shape)})")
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
