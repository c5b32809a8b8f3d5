"""Cross-lap slots where two planks cross (the tables and chairs of Martínez et al. 2015).

Two flat parts stand upright and cross at right angles along a vertical line. Each gets a slot
as wide as the other plank is thick (plus a clearance): the first from the top down to the middle
of their common height, the second from the bottom up to it, so they slide together and the
assembly interlocks without interference.
"""

from __future__ import annotations

import dataclasses

from shapely.geometry import box

from torchfem.errors import TorchFEMError

from ._contours import as_multipolygon
from ._laser import CutPaths


def _vertical_extent(cut: CutPaths, x: float) -> tuple[float, float]:
    """Lowest and highest material of ``cut`` on the vertical line at ``x`` (mm)."""
    minx, miny, maxx, maxy = cut.polygons.bounds
    if not minx < x < maxx:
        raise TorchFEMError(f"the crossing at x={x} mm is outside the part ({minx}..{maxx} mm)")
    probe = cut.polygons.intersection(box(x - 1e-9, miny - 1, x + 1e-9, maxy + 1))
    if probe.is_empty:
        raise TorchFEMError(f"there is no material at x={x} mm to put a slot in")
    _, lo, _, hi = probe.bounds
    return lo, hi


def cross_lap_slots(
    top: CutPaths,
    bottom: CutPaths,
    at_top_mm: float,
    at_bottom_mm: float,
    thickness_top_mm: float,
    thickness_bottom_mm: float,
    clearance_mm: float = 0.1,
) -> tuple[CutPaths, CutPaths, dict]:
    """Cut matching slots into two planks that cross at right angles.

    Parameters
    ----------
    top, bottom : the two planks' cut paths (mm, y up = vertical). ``top`` is slotted from above,
        ``bottom`` from below.
    at_top_mm, at_bottom_mm : x of the crossing line in each plank.
    thickness_top_mm, thickness_bottom_mm : plate thicknesses; each slot is as wide as the other
        plank plus ``clearance_mm``.
    clearance_mm : extra slot width for the fit (>= 0).

    Returns
    -------
    (top, bottom, info) with the slotted planks and ``info`` = ``{"meet_mm": y where the slots
    meet, "overlap_mm": (lo, hi) common height, "slot_widths_mm": (top's, bottom's)}``.
    """
    if clearance_mm < 0 or thickness_top_mm <= 0 or thickness_bottom_mm <= 0:
        raise TorchFEMError("thicknesses must be positive and the clearance >= 0")
    lo_t, hi_t = _vertical_extent(top, at_top_mm)
    lo_b, hi_b = _vertical_extent(bottom, at_bottom_mm)
    lo, hi = max(lo_t, lo_b), min(hi_t, hi_b)
    if hi <= lo:
        raise TorchFEMError(
            f"the planks do not overlap in height at the crossing ({lo_t}..{hi_t} mm and "
            f"{lo_b}..{hi_b} mm)"
        )
    meet = 0.5 * (lo + hi)
    w_top = thickness_bottom_mm + clearance_mm
    w_bot = thickness_top_mm + clearance_mm
    big = 1e3 + max(top.polygons.bounds[3], bottom.polygons.bounds[3])
    slot_t = box(at_top_mm - w_top / 2, meet, at_top_mm + w_top / 2, big)
    slot_b = box(at_bottom_mm - w_bot / 2, -big, at_bottom_mm + w_bot / 2, meet)
    new_top = dataclasses.replace(top, polygons=as_multipolygon(top.polygons.difference(slot_t)))
    new_bot = dataclasses.replace(
        bottom, polygons=as_multipolygon(bottom.polygons.difference(slot_b))
    )
    info = {"meet_mm": meet, "overlap_mm": (lo, hi), "slot_widths_mm": (w_top, w_bot)}
    return new_top, new_bot, info


def extrude_manifold(cut: CutPaths, thickness_mm: float):
    """The plate of ``cut`` as a :class:`manifold3d.Manifold` (z from 0 to the thickness)."""
    import manifold3d
    import numpy as np
    from shapely.geometry.polygon import orient

    # CrossSection fills by the positive winding rule (the only rule manifold3d 4 has), so
    # outlines run counter-clockwise and holes clockwise
    rings = []
    for polygon in cut.polygons.geoms:
        polygon = orient(polygon, sign=1.0)
        rings.append(np.asarray(polygon.exterior.coords)[:-1])
        rings.extend(np.asarray(r.coords)[:-1] for r in polygon.interiors)
    section = manifold3d.CrossSection(rings)
    return manifold3d.Manifold.extrude(section, float(thickness_mm))


def assemble_crossing(top, bottom, at_top_mm, at_bottom_mm, thickness_top_mm, thickness_bottom_mm):
    """The two planks standing upright and crossing at the origin, as manifolds (mm).

    ``top`` lies in the x-z plane (its y becomes z), ``bottom`` in the y-z plane; both are
    centred on their thickness. Used to check fit: their intersection volume is the
    interference.
    """
    a = extrude_manifold(top, thickness_top_mm).translate((-at_top_mm, 0, -thickness_top_mm / 2))
    a = a.rotate((90, 0, 0))  # (x, y, z) -> (x, -z, y): plank height becomes z
    b = extrude_manifold(bottom, thickness_bottom_mm).translate(
        (-at_bottom_mm, 0, -thickness_bottom_mm / 2)
    )
    b = b.rotate((90, 0, 0)).rotate((0, 0, 90))  # then into the y-z plane
    return a, b
