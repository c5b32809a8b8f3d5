"""SVG for laser cutters: millimetre sizes, viewBox in mm, hairline cut strokes, no fill."""

from __future__ import annotations

from xml.sax.saxutils import quoteattr

import numpy as np

from torchfem.io import write_atomic

from . import register_exporter
from ._common import as_cut_paths

CUT_COLOUR = "#ff0000"
HAIRLINE_MM = 0.01
# Inkscape draws a 0.01 mm stroke below a pixel wide, so the cut paths would not show at any
# zoom a person uses (nor in its PNG export); its own hairline mark (one screen pixel at every
# zoom) makes them visible. The mark does not inherit from the group, so each path carries it;
# programs that do not know it ignore the unknown property and read the width.
HAIRLINE_STYLE = "-inkscape-stroke:hairline"


def svg_document(cut, margin_mm: float = 1.0) -> str:
    """The SVG text of ``cut``: one ``<path>`` per part (exterior and holes), y flipped to SVG's
    downward axis, the design domain plus ``margin_mm`` on each side as the page."""
    cut = as_cut_paths(cut, "SVG")
    w, h = cut.size_mm
    minx, miny, maxx, maxy = cut.polygons.bounds if not cut.polygons.is_empty else (0, 0, w, h)
    # the page holds the domain and whatever the kerf offset pushed outside it
    x0, y0 = min(0.0, minx) - margin_mm, min(0.0, miny) - margin_mm
    x1, y1 = max(w, maxx) + margin_mm, max(h, maxy) + margin_mm
    width, height = x1 - x0, y1 - y0
    paths = []
    for i, poly in enumerate(cut.polygons.geoms):
        d = " ".join(_ring(np.asarray(r.coords), x0, y1) for r in (poly.exterior, *poly.interiors))
        paths.append(f'  <path id="part{i}" style="{HAIRLINE_STYLE}" d="{d}"/>')
    return "\n".join(
        [
            '<?xml version="1.0" encoding="UTF-8"?>',
            '<svg xmlns="http://www.w3.org/2000/svg" version="1.1"',
            f'     width="{width:.4f}mm" height="{height:.4f}mm" '
            f'viewBox="0 0 {width:.4f} {height:.4f}">',
            f"  <title>{_esc('torchfem cut paths')}</title>",
            f'  <g id="cut" fill="none" stroke={quoteattr(CUT_COLOUR)} '
            f'stroke-width="{HAIRLINE_MM}">',
            *paths,
            "  </g>",
            "</svg>",
            "",
        ]
    )


def _esc(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;")


def _ring(coords: np.ndarray, x0: float, y1: float) -> str:
    pts = coords[:-1]
    xs, ys = pts[:, 0] - x0, y1 - pts[:, 1]
    body = " L".join(f"{x:.4f},{y:.4f}" for x, y in zip(xs, ys, strict=True))
    return f"M{body} Z"


@register_exporter(".svg")
def write_svg(cut, path, margin_mm: float = 1.0, **_) -> dict:
    """Write the cut paths as an SVG in mm; return contour count, cut length and area."""
    cut = as_cut_paths(cut, "SVG")
    write_atomic(path, svg_document(cut, margin_mm))
    return cut.measurements()
