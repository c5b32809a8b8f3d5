"""Reading cut files back with independent parsers (svgelements, ezdxf)."""

import ezdxf
import numpy as np
import svgelements


def signed_area(pts):
    """Shoelace area of an (n, 2) ring: positive counter-clockwise."""
    x, y = pts[:, 0], pts[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def svg_rings(path):
    """Closed subpaths of an SVG in mm (svgelements with 25.4 px per inch), y up again."""
    svg = svgelements.SVG.parse(str(path), ppi=25.4)
    height = svg.height
    rings = []
    for el in svg.elements():
        if isinstance(el, svgelements.Path):
            for sub in el.as_subpaths():
                sub = svgelements.Path(sub)
                pts = np.array([(s.end.x, height - s.end.y) for s in sub if s.end is not None])
                rings.append(pts)
    return rings, svg


def dxf_rings(path):
    doc = ezdxf.readfile(str(path))
    audit = doc.audit()
    rings = [np.array(p.get_points("xy")) for p in doc.modelspace().query("LWPOLYLINE")]
    return rings, doc, audit
