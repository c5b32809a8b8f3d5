"""The CAD model of a laser-cut part: its cut paths extruded to a plate of given thickness."""

from __future__ import annotations

import numpy as np

from torchfem.errors import TorchFEMError

from ._laser import CutPaths
from ._optional import require


def plate_solid(cut: CutPaths, thickness_mm: float = 3.0):
    """Extrude the cut paths along +z into a cadquery solid (a compound if several parts).

    Parameters
    ----------
    cut : the cut paths (mm).
    thickness_mm : plate thickness in mm.

    Returns
    -------
    cadquery.Shape (a Solid or Compound), in mm.
    """
    cq = require("cadquery")
    if not thickness_mm > 0:
        raise TorchFEMError(f"thickness_mm must be positive, got {thickness_mm}")
    solids = []
    for poly in cut.polygons.geoms:
        outer = _wire(cq, poly.exterior.coords)
        inner = [_wire(cq, r.coords) for r in poly.interiors]
        face = cq.Face.makeFromWires(outer, inner)
        solids.append(cq.Solid.extrudeLinear(face, cq.Vector(0, 0, float(thickness_mm))))
    if not solids:
        raise TorchFEMError("the cut paths are empty: nothing to extrude")
    return solids[0] if len(solids) == 1 else cq.Compound.makeCompound(solids)


def _wire(cq, coords):
    pts = np.asarray(coords)[:-1]  # shapely repeats the first point
    return cq.Wire.makePolygon([cq.Vector(float(x), float(y), 0.0) for x, y in pts], close=True)


def shape_to_mesh(shape, tolerance_mm: float = 0.01):
    """Tessellate a cadquery shape into a watertight :class:`trimesh.Trimesh` (mm)."""
    import trimesh

    verts, tris = shape.tessellate(float(tolerance_mm), 0.1)
    v = np.array([(p.x, p.y, p.z) for p in verts], dtype=np.float64)
    mesh = trimesh.Trimesh(v, np.asarray(tris, dtype=np.int64), process=True)
    mesh.merge_vertices()
    trimesh.repair.fix_normals(mesh)
    return mesh


def plate_mesh(cut: CutPaths, thickness_mm: float = 3.0):
    """The extruded plate as a triangle mesh (mm), through cadquery's tessellation."""
    return shape_to_mesh(plate_solid(cut, thickness_mm))
