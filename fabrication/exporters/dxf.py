"""DXF for laser cutters and CAD: closed LWPOLYLINEs on a CUT layer, units mm."""

from __future__ import annotations

import numpy as np

from torchfem.io import atomic_path

from . import register_exporter
from ._common import as_cut_paths

CUT_LAYER = "CUT"


@register_exporter(".dxf")
def write_dxf(cut, path, **_) -> dict:
    """Write every ring of ``cut`` as a closed LWPOLYLINE on layer ``CUT`` (R2010, mm)."""
    import ezdxf
    from ezdxf import units

    cut = as_cut_paths(cut, "DXF")
    doc = ezdxf.new("R2010", setup=False)
    doc.units = units.MM  # sets $INSUNITS = 4
    doc.header["$MEASUREMENT"] = 1  # metric
    doc.layers.add(CUT_LAYER, color=1)
    msp = doc.modelspace()
    for ring in cut.rings:
        pts = np.asarray(ring)[:-1]
        msp.add_lwpolyline(pts.tolist(), format="xy", close=True, dxfattribs={"layer": CUT_LAYER})
    with atomic_path(path) as tmp:
        doc.saveas(tmp)
    return cut.measurements()
