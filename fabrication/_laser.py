"""The 2D laser-cutting flow: density field -> cut paths in millimetres.

Martínez et al. (2015, §6.1) is the minimum: threshold at 0.5, keep the components anchored to
attachment points, upsample bilinearly (x2) and extract paths at the iso-value 0.5. Beyond it:
simplification within a tolerance in mm, removal of features thinner than a minimum size, physical
scaling and kerf compensation, all on shapely polygons.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon

from torchfem.errors import TorchFEMError

from ._components import ComponentReport, keep_components, threshold
from ._contours import as_multipolygon, field_polygons, upsample


@dataclass(frozen=True)
class CutPaths:
    """Closed cut paths of a flat part, in millimetres.

    Attributes
    ----------
    polygons : shapely MultiPolygon; exteriors counter-clockwise, holes clockwise (y up). These
        are the paths the laser follows (kerf already applied).
    size_mm : (width, height) of the design domain in mm; the domain's first node is at (0, 0).
    cell_size_mm : edge length of one design cell in mm.
    density : (nx, ny) the input field, for previews.
    solid : (nx, ny) bool, the thresholded and filtered mask.
    components : what component filtering removed (areas in mm^2).
    field_area_mm2 : area of the thresholded, upsampled field (pixel count x pixel area), before
        simplification, feature removal and kerf.
    kerf_mm : kerf the paths were compensated for.
    threshold_level : the threshold that made ``solid``.
    """

    polygons: MultiPolygon
    size_mm: tuple[float, float]
    cell_size_mm: float
    density: np.ndarray = field(repr=False)
    solid: np.ndarray = field(repr=False)
    components: ComponentReport
    field_area_mm2: float
    kerf_mm: float = 0.0
    threshold_level: float = 0.5

    @property
    def rings(self) -> list[np.ndarray]:
        """Every closed path as an (n, 2) array (last point repeats the first)."""
        out = []
        for p in self.polygons.geoms:
            out.append(np.asarray(p.exterior.coords))
            out.extend(np.asarray(r.coords) for r in p.interiors)
        return out

    @property
    def n_contours(self) -> int:
        return len(self.rings)

    @property
    def cut_length_mm(self) -> float:
        return float(
            sum(p.exterior.length + sum(r.length for r in p.interiors) for p in self.polygons.geoms)
        )

    @property
    def area_mm2(self) -> float:
        """Enclosed area of the part (holes subtracted)."""
        return float(self.polygons.area)

    def measurements(self) -> dict:
        return {
            "contours": self.n_contours,
            "parts": len(self.polygons.geoms),
            "cut_length_mm": self.cut_length_mm,
            "area_mm2": self.area_mm2,
        }


def cut_paths(
    density,
    anchors=None,
    *,
    threshold_level: float = 0.5,
    upsample_factor: int = 2,
    cell_size_mm: float | None = None,
    width_mm: float | None = None,
    simplify_mm: float = 0.01,
    min_feature_mm: float = 0.0,
    kerf_mm: float = 0.0,
    keep: str = "anchored",
) -> CutPaths:
    """Cut paths for a laser cutter from a 2D density field.

    Parameters
    ----------
    density : (nx, ny) array in [0, 1], indexed ``[ix, iy]`` (x right, y up).
    anchors : (nx, ny) bool, cells at supports or loads; components touching none are removed.
    threshold_level : solid where ``density > threshold_level``; in (0, 1).
    upsample_factor : bilinear upsampling of the solid mask before contouring.
    cell_size_mm : edge length of one cell in mm (default 1 mm).
    width_mm : overall width of the domain in mm instead of ``cell_size_mm``.
    simplify_mm : Douglas-Peucker tolerance in mm (topology preserved); 0 turns it off.
    min_feature_mm : bars thinner and holes narrower than this are removed (morphological
        opening then closing with mitred joins, so square corners stay square).
    kerf_mm : laser kerf; the paths are offset outward from the material by half of it. It must
        be smaller than the part, than its narrowest hole and than the gaps between its parts.
    keep : component rule, see :func:`keep_components`.

    Returns
    -------
    CutPaths

    Raises
    ------
    TorchFEMError
        For a bad threshold, an all-void or all-solid field, sizes that are not positive finite
        numbers, a part that vanishes under ``min_feature_mm``, or a kerf the part cannot take.
    """
    density = np.asarray(density, dtype=np.float64)
    if density.ndim != 2:
        raise TorchFEMError(f"laser cutting needs a 2D field, got shape {density.shape}")
    h = _cell_size_mm(density.shape[0], cell_size_mm, width_mm)
    for name, v in (
        ("simplify_mm", simplify_mm),
        ("min_feature_mm", min_feature_mm),
        ("kerf_mm", kerf_mm),
    ):
        if not (np.isfinite(v) and v >= 0):
            raise TorchFEMError(f"{name} must be a finite number >= 0, got {v}")
    mask = threshold(density, threshold_level)
    solid, report = keep_components(mask, anchors, rule=keep, cell_measure=h * h)
    up = upsample(solid, upsample_factor)
    pixel = h / int(upsample_factor)
    field_area = float(np.count_nonzero(up > 0.5)) * pixel * pixel
    geom = _clean(field_polygons(up, 0.5, pixel), simplify_mm, min_feature_mm)
    polys = as_multipolygon(geom)
    if polys.is_empty:
        raise TorchFEMError(
            f"nothing is left to cut at threshold {threshold_level}: the solid cells give no "
            "closed contour"
        )
    if kerf_mm > 0:
        polys = _apply_kerf(polys, float(kerf_mm))
    return CutPaths(
        polygons=polys,
        size_mm=(density.shape[0] * h, density.shape[1] * h),
        cell_size_mm=h,
        density=density,
        solid=solid,
        components=report,
        field_area_mm2=field_area,
        kerf_mm=float(kerf_mm),
        threshold_level=float(threshold_level),
    )


def _cell_size_mm(nx: int, cell_size_mm, width_mm) -> float:
    """The cell edge in mm from one of ``cell_size_mm`` or the domain's ``width_mm``."""
    if cell_size_mm is not None and width_mm is not None:
        raise TorchFEMError("give cell_size_mm or width_mm, not both")
    if width_mm is not None:
        if not (np.isfinite(width_mm) and width_mm > 0):
            raise TorchFEMError(f"width_mm must be a positive finite number, got {width_mm}")
        return float(width_mm) / nx
    h = 1.0 if cell_size_mm is None else float(cell_size_mm)
    if not (np.isfinite(h) and h > 0):
        raise TorchFEMError(f"cell_size_mm must be a positive finite number, got {cell_size_mm}")
    return h


def _clean(geom, simplify_mm: float, min_feature_mm: float):
    """Douglas-Peucker within ``simplify_mm``; bars and slits thinner than ``min_feature_mm``
    removed by an opening and a closing with mitred joins (square corners stay square)."""
    if simplify_mm > 0:
        geom = geom.simplify(simplify_mm, preserve_topology=True)
    if min_feature_mm > 0:
        r = 0.5 * float(min_feature_mm)
        geom = geom.buffer(-r, join_style="mitre").buffer(r, join_style="mitre")
        geom = geom.buffer(r, join_style="mitre").buffer(-r, join_style="mitre")
        if geom.is_empty:
            raise TorchFEMError(
                f"min_feature_mm={min_feature_mm} removes the whole part; use a smaller value"
            )
    return geom


def _apply_kerf(polys: MultiPolygon, kerf_mm: float) -> MultiPolygon:
    """Offset the outlines outward from the material by half the kerf.

    A laser cannot cut a hole narrower than its kerf, nor keep apart parts closer than it: the
    offset would close the hole or join the parts, and the drawing would no longer be the part.
    Those cases, and a kerf at least as large as the part itself (a unit mistake), are errors.
    """
    minx, miny, maxx, maxy = polys.bounds
    width, height = maxx - minx, maxy - miny
    size = f"the part is {width:.4g} x {height:.4g} mm"
    if kerf_mm >= min(width, height):
        raise TorchFEMError(f"kerf_mm={kerf_mm:g} is as large as the part: {size}")
    half = 0.5 * kerf_mm
    holes = [Polygon(r) for p in polys.geoms for r in p.interiors]
    closed = [h for h in holes if h.buffer(-half, join_style="mitre").is_empty]
    if closed:
        narrowest = min(2.0 * shapely.maximum_inscribed_circle(h).length for h in holes)
        raise TorchFEMError(
            f"kerf_mm={kerf_mm:g} closes {len(closed)} of the part's {len(holes)} holes ({size}; "
            f"the narrowest hole is {narrowest:.4g} mm across): use a kerf below that, or drop "
            "such holes with min_feature_mm"
        )
    grown = as_multipolygon(polys.buffer(half, join_style="mitre"))
    if len(grown.geoms) < len(polys.geoms):
        gap = min(
            a.distance(b) for i, a in enumerate(polys.geoms) for b in list(polys.geoms)[i + 1 :]
        )
        raise TorchFEMError(
            f"kerf_mm={kerf_mm:g} joins parts that are {gap:.4g} mm apart ({size}): use a kerf "
            "below that"
        )
    return grown
