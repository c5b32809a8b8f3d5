"""Triangle-mesh formats for printing and viewing: STL (binary), 3MF (with units), VTU."""

from __future__ import annotations

import numpy as np

from torchfem.io import atomic_path, write_atomic

from .._checks import mesh_report
from . import register_exporter
from ._common import as_mesh


@register_exporter(".stl")
def write_stl(obj, path, thickness_mm: float = 3.0, ascii: bool = False, **_) -> dict:
    """Binary STL (ASCII on request) of a mesh or of the extruded plate of cut paths."""
    mesh = as_mesh(obj, thickness_mm)
    data = mesh.export(file_type="stl_ascii" if ascii else "stl")
    write_atomic(path, data)
    return mesh_report(mesh)


@register_exporter(".3mf")
def write_3mf(obj, path, thickness_mm: float = 3.0, **_) -> dict:
    """3MF (units millimetre) of a mesh or of the extruded plate of cut paths."""
    mesh = as_mesh(obj, thickness_mm)
    data = mesh.export(file_type="3mf")
    write_atomic(path, data)
    return {**mesh_report(mesh), "unit": "millimeter"}


@register_exporter(".vtu")
def write_vtu(obj, path, thickness_mm: float = 3.0, **_) -> dict:
    """VTK unstructured grid (triangles) for ParaView, through meshio."""
    import meshio

    mesh = as_mesh(obj, thickness_mm)
    m = meshio.Mesh(np.asarray(mesh.vertices), [("triangle", np.asarray(mesh.faces))])
    with atomic_path(path) as tmp:
        meshio.write(tmp, m, file_format="vtu")
    return mesh_report(mesh)
