"""The 2D laser-cutting flow and its SVG / DXF writers, read back by independent parsers."""

import numpy as np
import pytest
import shapely
from fab_fields import FIELDS, annulus, l_shape
from fab_readback import dxf_rings, signed_area, svg_rings
from shapely.geometry import Polygon

from fabrication import cut_paths, export, keep_components
from fabrication._components import threshold
from fabrication._contours import field_polygons, upsample
from torchfem.errors import TorchFEMError


def _upsampled_area(d, cell=1.0, factor=2):
    """Reference: pixel count of the thresholded, upsampled field times the pixel area."""
    up = upsample(threshold(d, 0.5), factor)
    return np.count_nonzero(up > 0.5) * (cell / factor) ** 2


@pytest.mark.parametrize("name", sorted(FIELDS))
def test_area_round_trip_svg_and_dxf(name, tmp_path):
    d = FIELDS[name]()
    ref = _upsampled_area(d, cell=0.5)
    cut = cut_paths(d, cell_size_mm=0.5, kerf_mm=0.0)
    assert cut.field_area_mm2 == pytest.approx(ref)
    assert cut.area_mm2 == pytest.approx(ref, rel=0.01)
    export(cut, tmp_path / "a.svg")
    export(cut, tmp_path / "a.dxf")
    rings, svg = svg_rings(tmp_path / "a.svg")
    assert len(rings) == cut.n_contours
    # outer rings CCW (+), holes CW (-): the signed sum is the enclosed area
    assert sum(signed_area(r) for r in rings) == pytest.approx(ref, rel=0.01)
    rings, doc, audit = dxf_rings(tmp_path / "a.dxf")
    assert not audit.has_errors and not audit.has_fixes
    assert doc.header["$INSUNITS"] == 4
    assert all(p.closed and p.dxf.layer == "CUT" for p in doc.modelspace().query("LWPOLYLINE"))
    assert len(rings) == cut.n_contours
    assert sum(signed_area(r) for r in rings) == pytest.approx(ref, rel=0.01)


def test_svg_is_sized_in_mm_without_fill(tmp_path):
    cut = cut_paths(annulus(), cell_size_mm=2.0)
    export(cut, tmp_path / "a.svg", margin_mm=1.0)
    text = (tmp_path / "a.svg").read_text()
    assert 'width="98.0000mm"' in text and 'height="98.0000mm"' in text
    assert 'viewBox="0 0 98.0000 98.0000"' in text
    assert 'fill="none"' in text and 'stroke="#ff0000"' in text
    # every path carries Inkscape's hairline mark (it does not inherit from the group): without
    # it Inkscape draws the 0.01 mm stroke below a pixel wide and shows an empty page
    assert text.count("<path ") == text.count('<path id="part') == len(cut.polygons.geoms)
    assert text.count('style="-inkscape-stroke:hairline"') == len(cut.polygons.geoms)
    _, svg = svg_rings(tmp_path / "a.svg")
    assert svg.width == pytest.approx(98.0)


def test_annulus_orientation_and_hole():
    cut = cut_paths(annulus(), cell_size_mm=1.0)
    (poly,) = cut.polygons.geoms
    assert poly.exterior.is_ccw
    assert len(poly.interiors) == 1 and not poly.interiors[0].is_ccw
    # the hole is centred and its radius is the inner radius (to within a pixel)
    hole = Polygon(poly.interiors[0])
    assert hole.centroid.x == pytest.approx(24, abs=0.05)
    assert np.sqrt(hole.area / np.pi) == pytest.approx(9.0, abs=0.5)


def test_island_inside_hole_is_a_separate_part():
    d = annulus()
    x, y = np.meshgrid(np.arange(48) + 0.5, np.arange(48) + 0.5, indexing="ij")
    d[np.hypot(x - 24, y - 24) < 4] = 1
    polys = field_polygons(upsample(d, 2), 0.5, 0.5)
    assert len(polys.geoms) == 2
    assert sorted(len(p.interiors) for p in polys.geoms) == [0, 1]


@pytest.mark.parametrize("kerf", [0.1, 0.25])
def test_kerf_grows_a_square_by_exactly_the_kerf(kerf):
    d = np.zeros((20, 20))
    d[5:15, 5:15] = 1
    base = cut_paths(d, cell_size_mm=1.0)
    cut = cut_paths(d, cell_size_mm=1.0, kerf_mm=kerf)
    minx, miny, maxx, maxy = cut.polygons.bounds
    assert maxx - minx == pytest.approx(10 + kerf, abs=1e-9)
    assert maxy - miny == pytest.approx(10 + kerf, abs=1e-9)
    # every edge moves out by kerf/2 (the contour's corners are chamfered by the iso-line, so the
    # mitred corners add only O(kerf^2))
    grown = cut.area_mm2 - base.area_mm2
    assert grown == pytest.approx(base.cut_length_mm * kerf / 2, abs=kerf**2)


def test_anchored_components_and_report():
    d = np.zeros((30, 20))
    d[2:10, 0:6] = 1  # anchored block on the support
    d[20:25, 10:15] = 1  # floating block, 25 cells
    anchors = np.zeros_like(d, bool)
    anchors[:, 0] = True
    cut = cut_paths(d, anchors, cell_size_mm=2.0)
    assert cut.components.removed == 1
    assert cut.components.removed_cells == 25
    assert cut.components.removed_measure == pytest.approx(25 * 4.0)
    assert cut.field_area_mm2 == pytest.approx(8 * 6 * 4.0)
    assert cut.area_mm2 == pytest.approx(8 * 6 * 4.0, rel=0.01)
    kept, report = keep_components(d > 0.5, None, rule="largest")
    assert report.removed == 1 and kept.sum() == 48


def test_width_scaling_and_min_feature():
    d = l_shape()
    d[14:30, 30] = 1  # a bar one cell wide, attached to the L
    cut = cut_paths(d, width_mm=80.0)  # 40 cells -> 2 mm each
    assert cut.cell_size_mm == 2.0 and cut.size_mm == (80.0, 80.0)
    thin = cut_paths(d, width_mm=80.0, min_feature_mm=3.0)
    # the 2 mm wide bar goes; the 20 mm wide L stays with square corners
    assert thin.area_mm2 == pytest.approx(l_shape().sum() * 4.0, rel=0.01)
    assert cut.area_mm2 > thin.area_mm2 + 30


def test_simplify_stays_within_its_tolerance():
    """Douglas-Peucker within 0.2 mm: the outline moves by at most 0.2 mm (Hausdorff distance)
    and keeps a fifth of its vertices (57 of 289) on a disk of radius 18 mm."""
    d = FIELDS["disk"]()
    fine = cut_paths(d, simplify_mm=0.0)
    coarse = cut_paths(d, simplify_mm=0.2)
    assert shapely.hausdorff_distance(fine.polygons, coarse.polygons) <= 0.2
    assert len(coarse.rings[0]) < 0.25 * len(fine.rings[0])
    assert coarse.area_mm2 == pytest.approx(fine.area_mm2, rel=0.01)


@pytest.mark.parametrize(
    "field, kwargs, match",
    [
        (np.zeros((8, 8)), {}, "all void"),
        (np.ones((8, 8)), {}, "all solid"),
        (l_shape(), {"threshold_level": 1.0}, "open interval"),
        (l_shape(), {"threshold_level": 0.0}, "open interval"),
        (l_shape(), {"cell_size_mm": -1.0}, "positive"),
        (l_shape(), {"kerf_mm": float("nan")}, "kerf_mm"),
        (l_shape(), {"min_feature_mm": 50.0}, "removes the whole part"),
        (np.ones((4, 4, 4)), {}, "2D field"),
    ],
)
def test_bad_input_is_a_clear_error(field, kwargs, match):
    with pytest.raises(TorchFEMError, match=match):
        cut_paths(field, **kwargs)
