"""``torchfem render``: a PNG picture of what a result (or a mesh file) will make."""

from __future__ import annotations

from pathlib import Path

from .output import emit

MESH_SUFFIXES = (".stl", ".3mf", ".obj", ".ply", ".off", ".glb")
# What ``render`` draws of a result: the part as ``export`` makes it with its default settings,
# without kerf (the picture shows the design, not the laser's path).
GEOMETRY_DEFAULTS = {
    "kerf_mm": 0.0,
    "upsample": 2,
    "simplify_mm": 0.01,
    "min_feature_mm": 0.0,
    "keep": "anchored",
    "smooth": 10,
    "decimate_mm": 0.0,
}


def register(sub):
    from .export import add_geometry_options

    p = sub.add_parser(
        "render",
        help="render a result directory or a mesh file to PNG",
        description="2D results: cut paths over the density. 3D results and mesh files: an "
        "offscreen render of the surface.",
    )
    p.add_argument("result", metavar="RESULT", help="a result directory or a mesh file")
    p.add_argument("--png", required=True, metavar="F", help="output picture (.png)")
    add_geometry_options(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    from fabrication import CutPaths, export, read_result
    from torchfem.errors import TorchFEMError
    from torchfem.io import check_writable

    from .export import build_geometry, check_options

    if not args.png.lower().endswith(".png"):
        raise TorchFEMError(f"--png needs a file ending in .png, got {args.png!r}")
    check_writable(args.png)
    src = Path(args.result)
    if src.suffix.lower() in MESH_SUFFIXES:
        obj = _load_mesh(src)
    else:
        for name, default in GEOMETRY_DEFAULTS.items():
            setattr(args, name, default)
        check_options(args)
        geom = build_geometry(read_result(src), args)
        obj = geom if isinstance(geom, CutPaths) else geom.mesh
    info = export(obj, args.png)
    emit(info, args.json, title=f"rendered {args.result}")
    return 0


def _load_mesh(src: Path):
    import trimesh

    from torchfem.errors import TorchFEMError

    if not src.is_file():
        raise TorchFEMError(f"mesh file {str(src)!r} does not exist")
    try:
        mesh = trimesh.load(src, force="mesh")
    except Exception as exc:  # trimesh raises many types for a bad file
        raise TorchFEMError(f"cannot read mesh {str(src)!r}: {exc}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise TorchFEMError(f"{str(src)!r} holds no triangles to render")
    return mesh
