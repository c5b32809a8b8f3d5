"""Iso-contours of 2D fields as shapely polygons with holes, oriented outer CCW / holes CW."""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.polygon import orient
from skimage import measure, transform

from torchfem.errors import TorchFEMError


def upsample(field, factor: int = 2) -> np.ndarray:
    """Bilinear upsampling by an integer factor, pixel centres aligned with cell centres.

    Parameters
    ----------
    field : (nx, ny) array (a solid mask or a density).
    factor : integer >= 1.

    Returns
    -------
    (nx * factor, ny * factor) float32 array. Pixel ``j`` has its centre at ``(j + 0.5) / factor``
    cells from the grid's first node.
    """
    factor = int(factor)
    if factor < 1:
        raise TorchFEMError(f"upsample factor must be an integer >= 1, got {factor}")
    field = np.asarray(field, dtype=np.float32)
    if factor == 1:
        return field
    shape = (field.shape[0] * factor, field.shape[1] * factor)
    return transform.resize(
        field, shape, order=1, mode="edge", anti_aliasing=False, preserve_range=True
    ).astype(np.float32)


def field_polygons(field, level: float = 0.5, pixel_size: float = 1.0) -> MultiPolygon:
    """Polygons bounding ``field > level``, outer rings counter-clockwise and holes clockwise.

    The field is padded with void so that contours touching the domain boundary close on it.

    Parameters
    ----------
    field : (nx, ny) array indexed ``[ix, iy]`` (x right, y up); pixel ``(i, j)`` is centred at
        ``((i + 0.5) * pixel_size, (j + 0.5) * pixel_size)``.
    level : iso-value.
    pixel_size : edge length of one pixel in output units (mm for fabrication).

    Returns
    -------
    shapely MultiPolygon in output units, with the grid's first node at (0, 0).
    """
    field = np.asarray(field, dtype=np.float32)
    padded = np.pad(field, 1, constant_values=min(0.0, float(field.min())))
    rings = measure.find_contours(padded, level)
    # find_contours returns (row, col) = (ix, iy); shift by the pad and to pixel centres
    rings = [(r - 0.5) * pixel_size for r in rings if len(r) >= 4]
    polys = [Polygon(r) for r in rings]
    signed = np.array([_signed_area(r) for r in rings])
    keep = np.abs(signed) > 0
    polys = [p for p, k in zip(polys, keep, strict=True) if k]
    signed = signed[keep]
    if not polys:
        return MultiPolygon()
    # every ring winds one way around solid and the other way around void; the ring with the
    # largest area surrounds solid (the padding is void), which fixes the convention
    outer_sign = np.sign(signed[np.argmax(np.abs(signed))])
    outers = [i for i in range(len(polys)) if np.sign(signed[i]) == outer_sign]
    holes = [i for i in range(len(polys)) if np.sign(signed[i]) != outer_sign]
    # each hole belongs to the smallest outer ring that contains it
    order = sorted(outers, key=lambda i: abs(signed[i]))
    tree = shapely.STRtree([polys[i] for i in order])
    hole_lists: dict[int, list] = {i: [] for i in outers}
    for h in holes:
        pt = polys[h].exterior.coords[0]
        probe = shapely.Point(pt)
        cands = tree.query(polys[h], predicate="intersects")
        owner = None
        for c in sorted(cands):
            if polys[order[c]].covers(probe) and abs(signed[order[c]]) > abs(signed[h]):
                owner = order[c]
                break
        if owner is not None:
            hole_lists[owner].append(polys[h].exterior.coords)
    out = [orient(Polygon(polys[i].exterior.coords, hole_lists[i]), sign=1.0) for i in outers]
    return MultiPolygon(out)


def _signed_area(ring) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def as_multipolygon(geom) -> MultiPolygon:
    """Any polygonal shapely geometry as an oriented MultiPolygon (empty parts dropped)."""
    if geom.is_empty:
        return MultiPolygon()
    if isinstance(geom, Polygon):
        parts = [geom]
    elif isinstance(geom, MultiPolygon):
        parts = list(geom.geoms)
    else:  # GeometryCollection from buffer/make_valid: keep the polygonal parts
        parts = [g for g in getattr(geom, "geoms", []) if isinstance(g, Polygon | MultiPolygon)]
        parts = [p for g in parts for p in (g.geoms if isinstance(g, MultiPolygon) else [g])]
    return MultiPolygon([orient(p, sign=1.0) for p in parts if not p.is_empty and p.area > 0])
