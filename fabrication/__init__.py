"""Fields and meshes to files: laser-cut paths, printable surfaces, microstructures, previews.

Knows arrays, grids and meshes; never the FEM or the design methods. A design reaches it as
a result directory (:func:`read_result`) or as plain arrays.

The public API is what this module exports (``__all__``); the modules with a leading underscore
may change without notice.
"""

from ._checks import mesh_report
from ._components import ComponentReport, keep_components
from ._laser import CutPaths, cut_paths
from ._microstructures import (
    CellMap,
    TileLibrary,
    assemble_voxels,
    builtin_library,
    map_cells,
    voxel_surface,
)
from ._planks import assemble_crossing, cross_lap_slots
from ._surface import PrintMesh, decimate, print_mesh, union
from .exporters import export, export_files, register_exporter, write_surface
from .results import ResultData, read_result

__all__ = [
    "CellMap",
    "ComponentReport",
    "CutPaths",
    "PrintMesh",
    "ResultData",
    "TileLibrary",
    "assemble_crossing",
    "assemble_voxels",
    "builtin_library",
    "cross_lap_slots",
    "cut_paths",
    "decimate",
    "export",
    "export_files",
    "keep_components",
    "map_cells",
    "mesh_report",
    "print_mesh",
    "read_result",
    "register_exporter",
    "union",
    "voxel_surface",
    "write_surface",
]
