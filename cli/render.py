"""``torchfem render``: a PNG picture of what a result (or a mesh file) will make."""

from __future__ import annotations

from pathlib import Path

from .output import emit

MESH_SUFFIXES = (".stl", ".3mf", ".obj", ".ply", ".off", ".glb")


def register(sub):
    p = sub.add_parser(
        "render",
        help="render a result directory or a mesh file to PNG",
        description="2D results: cut paths over the density. 3D results and mesh files: an "
        "offscreen render of the surface.",
    )
    p.add_argument("result", metavar="RESULT", help="a result directory or a mesh file")
    p.add_argument("--png", required=True, metavar="F", help="output picture (.png)")
    p.add_argument("--threshold", type=float, default=0.5, help="solid where density > this")
    size = p.add_mutually_exclusive_group()
    size.add_argument("--cell-size-mm", type=float, default=None, help="cell edge in mm")
    size.add_argument("--width-mm", type=float, default=None, help="overall width in mm")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    import trimesh

    from fabrication import CutPaths, export, read_result
    from fabrication._files import check_writable
    from torchfem.errors import TorchFEMError

    from .export import build_geometry

    if not args.png.lower().endswith(".png"):
        raise TorchFEMError(f"--png needs a file ending in .png, got {args.png!r}")
    check_writable(args.png)
    src = Path(args.result)
    if src.suffix.lower() in MESH_SUFFIXES:
        if not src.is_file():
            raise TorchFEMError(f"mesh file {str(src)!r} does not exist")
        try:
            obj = trimesh.load(src, force="mesh")
        except Exception as exc:  # trimesh raises many types for a bad file
            raise TorchFEMError(f"cannot read mesh {str(src)!r}: {exc}") from None
    else:
        data = read_result(src)
        for name, default in (
            ("kerf_mm", 0.0),
            ("upsample", 2),
            ("simplify_mm", 0.01),
            ("min_feature_mm", 0.0),
            ("keep", "anchored"),
            ("smooth", 10),
            ("decimate_mm", 0.0),
        ):
            setattr(args, name, default)
        geom = build_geometry(data, args)
        obj = geom if isinstance(geom, CutPaths) else geom.mesh
    info = export(obj, args.png)
    emit(info, args.json, title=f"rendered {args.result}")
    return 0
