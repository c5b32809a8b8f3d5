"""Fields and meshes to files: laser-cut paths, printable surfaces, microstructures, previews.

Knows arrays, grids and meshes; never the FEM or the design methods. A design reaches it as
a result directory (:func:`read_result`) or as plain arrays.
"""

from .checks import mesh_report, require_printable
from .components import ComponentReport, keep_components, threshold
from .contours import field_polygons, upsample
from .exporters import export, exporter_for, exporters, register_exporter
from .laser import CutPaths, cut_paths
from .microstructures import (
    CellMap,
    TileLibrary,
    assemble_voxels,
    box_frame_tile,
    builtin_library,
    cross_tile,
    hollow_cube_tile,
    interface_mismatch,
    map_cells,
    voxel_surface,
)
from .planks import assemble_crossing, cross_lap_slots, extrude_manifold
from .plate import plate_mesh, plate_solid
from .preview import cut_preview_png, mesh_preview_png
from .results import FORMAT_VERSIONS, ResultData, read_result
from .surface import (
    PrintMesh,
    decimate,
    marching_surface,
    match_volume,
    print_mesh,
    taubin_smooth,
    union,
)

__all__ = [
    "FORMAT_VERSIONS",
    "CellMap",
    "ComponentReport",
    "CutPaths",
    "PrintMesh",
    "ResultData",
    "TileLibrary",
    "assemble_crossing",
    "assemble_voxels",
    "box_frame_tile",
    "builtin_library",
    "cross_lap_slots",
    "cross_tile",
    "cut_paths",
    "cut_preview_png",
    "decimate",
    "export",
    "exporter_for",
    "exporters",
    "extrude_manifold",
    "field_polygons",
    "hollow_cube_tile",
    "interface_mismatch",
    "keep_components",
    "map_cells",
    "marching_surface",
    "match_volume",
    "mesh_preview_png",
    "mesh_report",
    "plate_mesh",
    "plate_solid",
    "print_mesh",
    "read_result",
    "register_exporter",
    "require_printable",
    "taubin_smooth",
    "threshold",
    "union",
    "upsample",
    "voxel_surface",
]
