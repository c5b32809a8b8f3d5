"""STEP for CAD through cadquery: the extruded plate of cut paths, or a faceted solid of a mesh."""

from __future__ import annotations

import numpy as np

from torchfem.errors import TorchFEMError
from torchfem.io import atomic_path

from .._laser import CutPaths
from .._optional import require
from . import register_exporter

MAX_FACETS = 50_000


def mesh_solid(mesh, facet_tolerance_mm: float | None = None):
    """A cadquery solid bounded by the triangles of a closed mesh (one planar face each).

    Meant for voxel and decimated printed results; dense meshes make heavy STEP files, so a mesh
    of more than ``MAX_FACETS`` triangles is first decimated within ``facet_tolerance_mm`` (when
    given), and refused if it still has more.
    """
    cq = require("cadquery")
    if len(mesh.faces) > MAX_FACETS and facet_tolerance_mm is not None:
        from .._surface import decimate

        mesh = decimate(mesh, float(facet_tolerance_mm))
    if len(mesh.faces) > MAX_FACETS:
        raise TorchFEMError(
            f"a STEP solid of {len(mesh.faces)} triangles is too heavy (limit {MAX_FACETS}); "
            "decimate the mesh first, or give facet_tolerance_mm"
        )
    v = np.asarray(mesh.vertices, dtype=np.float64)
    faces = []
    for tri in np.asarray(mesh.faces):
        pts = [cq.Vector(*v[i]) for i in tri]
        faces.append(cq.Face.makeFromWires(cq.Wire.makePolygon(pts, close=True)))
    solid = cq.Solid.makeSolid(cq.Shell.makeShell(faces))
    if solid.Volume() < 0:
        raise TorchFEMError("the mesh is inside out; fix its normals before writing STEP")
    return solid


@register_exporter(".step", ".stp")
def write_step(
    obj, path, thickness_mm: float = 3.0, facet_tolerance_mm: float | None = None, **_
) -> dict:
    """STEP of the extruded plate (cut paths) or of a closed mesh; returns solid volume (mm³).

    ``facet_tolerance_mm``: meshes over ``MAX_FACETS`` triangles are decimated within it first.
    """
    import trimesh

    cq = require("cadquery")
    if isinstance(obj, CutPaths):
        from .._plate import plate_solid

        shape = plate_solid(obj, thickness_mm)
    elif isinstance(obj, trimesh.Trimesh):
        shape = mesh_solid(obj, facet_tolerance_mm)
    else:
        raise TorchFEMError(f"cannot write a {type(obj).__name__} as STEP")
    with atomic_path(path) as tmp:
        cq.exporters.export(cq.Workplane("XY").add(shape), str(tmp), exportType="STEP")
    return {"volume": float(shape.Volume()), "solids": len(shape.Solids()), "unit": "mm"}
