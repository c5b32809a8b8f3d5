"""``torchfem export``: a result directory to files for laser cutters, printers and CAD."""

from __future__ import annotations

import math

import numpy as np

from .output import emit

FORMATS = ("svg", "dxf", "stl", "3mf", "step", "vtu", "png")
FLAT_FORMATS = ("svg", "dxf")  # cut paths: 2D results only
MAX_UPSAMPLE = 16  # 256 pixels per cell already resolve any curve a cell can hold


def register(sub):
    p = sub.add_parser(
        "export",
        help="write SVG/DXF/STL/3MF/STEP/PNG files from a result directory",
        description="Threshold the result's density, keep the anchored parts and write the "
        "requested files. 2D results give cut paths (SVG, DXF) and the extruded plate (STL, "
        "3MF, STEP); 3D results give a printable surface (STL, 3MF, STEP, VTU). The files are "
        "written all or none.",
    )
    p.add_argument("result", metavar="RESULT_DIR", help="a result directory (result.json/.npz)")
    for fmt in FORMATS:
        p.add_argument(f"--{fmt}", metavar="F", dest=f"out_{fmt}", help=f"write a .{fmt} file")
    add_geometry_options(p)
    p.add_argument("--kerf-mm", type=float, default=0.1, help="laser kerf (2D), default 0.1")
    p.add_argument("--thickness-mm", type=float, default=3.0, help="plate thickness (2D)")
    p.add_argument("--min-feature-mm", type=float, default=0.0, help="remove thinner features")
    p.add_argument("--simplify-mm", type=float, default=0.01, help="path tolerance (2D)")
    p.add_argument("--upsample", type=int, default=2, help="bilinear upsampling (2D), 1 to 16")
    p.add_argument(
        "--keep",
        choices=("anchored", "largest", "all"),
        default="anchored",
        help="which connected components to keep",
    )
    p.add_argument("--smooth", type=int, default=10, help="Taubin iterations (3D)")
    p.add_argument("--decimate-mm", type=float, default=0.0, help="decimation tolerance (3D)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def add_geometry_options(p) -> None:
    """The options ``export`` and ``render`` share: threshold and scale."""
    p.add_argument("--threshold", type=float, default=0.5, help="solid where density > this")
    size = p.add_mutually_exclusive_group()
    size.add_argument("--cell-size-mm", type=float, default=None, help="cell edge in mm")
    size.add_argument("--width-mm", type=float, default=None, help="overall width in mm")


def check_options(args) -> None:
    """Refuse option values no part can be made with, before any file is read or written."""
    from torchfem.errors import TorchFEMError

    def need(ok: bool, option: str, value, valid: str) -> None:
        if not ok:
            raise TorchFEMError(f"{option} must be {valid}, got {value}")

    t = args.threshold
    need(0.0 < t < 1.0, "--threshold", t, "in the open interval (0, 1)")
    for option, value in (("--cell-size-mm", args.cell_size_mm), ("--width-mm", args.width_mm)):
        if value is not None:
            need(math.isfinite(value) and value > 0, option, value, "a positive number of mm")
    for option, name, low in (
        ("--kerf-mm", "kerf_mm", 0.0),
        ("--thickness-mm", "thickness_mm", None),
        ("--min-feature-mm", "min_feature_mm", 0.0),
        ("--simplify-mm", "simplify_mm", 0.0),
        ("--decimate-mm", "decimate_mm", 0.0),
    ):
        if not hasattr(args, name):  # render has no such option
            continue
        value = getattr(args, name)
        if low is None:
            need(math.isfinite(value) and value > 0, option, value, "a positive number of mm")
        else:
            need(math.isfinite(value) and value >= low, option, value, "a number of mm >= 0")
    if hasattr(args, "upsample"):
        need(1 <= args.upsample <= MAX_UPSAMPLE, "--upsample", args.upsample, "in 1..16")
        need(args.smooth >= 0, "--smooth", args.smooth, "an iteration count >= 0")


def scale_to_mm(data, cell_size_mm=None, width_mm=None):
    """Cell edge lengths (dim,) in mm: given, from the overall width, from a result in mm, or 1."""
    h = np.asarray(data.cell_size, dtype=np.float64)
    if width_mm is not None:
        return h * (width_mm / (data.grid_shape[0] * h[0]))
    if cell_size_mm is not None:
        return h * (cell_size_mm / h[0])
    if data.length_unit == "mm":
        return h
    return h / h[0]


def build_geometry(data, args):
    """CutPaths (2D) or PrintMesh (3D) of a result, with the CLI's settings."""
    from fabrication import cut_paths, print_mesh
    from torchfem.errors import TorchFEMError

    h = scale_to_mm(data, args.cell_size_mm, args.width_mm)
    if data.dim == 2:
        if not np.allclose(h[0], h[1]):
            raise TorchFEMError(f"laser cutting needs square cells, got cell_size {data.cell_size}")
        return cut_paths(
            data.density,
            data.anchors,
            threshold_level=args.threshold,
            cell_size_mm=float(h[0]),
            upsample_factor=args.upsample,
            simplify_mm=args.simplify_mm,
            min_feature_mm=args.min_feature_mm,
            kerf_mm=args.kerf_mm,
            keep=args.keep,
        )
    return print_mesh(
        data.density,
        data.anchors,
        cell_size_mm=h,
        origin_mm=data.origin * (h / data.cell_size),
        threshold_level=args.threshold,
        keep=args.keep,
        smooth_iterations=args.smooth,
        decimate_mm=args.decimate_mm,
    )


def run(args) -> int:
    out = export_result(args)
    if args.json:
        emit(out, True)
        return 0
    print_report(out)
    return 0


def requested_outputs(args) -> list[tuple[str, str]]:
    """(format, path) of every file asked for, each checked for its suffix and folder."""
    from torchfem.errors import TorchFEMError
    from torchfem.io import check_writable

    outputs = [(fmt, getattr(args, f"out_{fmt}")) for fmt in FORMATS]
    outputs = [(fmt, path) for fmt, path in outputs if path]
    if not outputs:
        raise TorchFEMError(
            "nothing to write: give at least one of " + ", ".join(f"--{f}" for f in FORMATS)
        )
    for fmt, path in outputs:
        suffixes = (".step", ".stp") if fmt == "step" else (f".{fmt}",)
        if not path.lower().endswith(suffixes):
            raise TorchFEMError(f"--{fmt} needs a file ending in .{fmt}, got {path!r}")
        check_writable(path)
    return outputs


def export_result(args) -> dict:
    """Write the files the parsed ``args`` ask for, all or none; returns the ``--json`` report."""
    from fabrication import CutPaths, export_files, read_result
    from torchfem.errors import TorchFEMError

    outputs = requested_outputs(args)
    check_options(args)
    data = read_result(args.result)
    for fmt, _ in outputs:
        if data.dim == 3 and fmt in FLAT_FORMATS:
            raise TorchFEMError(f"--{fmt} needs a 2D result; {args.result!r} is 3D")
    geom = build_geometry(data, args)
    flat = isinstance(geom, CutPaths)
    h = scale_to_mm(data, args.cell_size_mm, args.width_mm)
    files = export_files(
        geom if flat else geom.mesh,
        [path for _, path in outputs],
        thickness_mm=args.thickness_mm,
        facet_tolerance_mm=0.25 * float(np.min(h)),  # STEP of dense meshes: decimated first
    )
    return {
        "result": str(args.result),
        "dim": data.dim,
        "grid_shape": list(data.grid_shape),
        "cell_size_mm": h.tolist(),
        "threshold": args.threshold,
        "components_removed": {
            "count": geom.components.removed,
            ("area_mm2" if flat else "volume_mm3"): geom.components.removed_measure,
            "cells": geom.components.removed_cells,
        },
        "files": files,
    }


def print_report(out: dict) -> None:
    """The human-readable form of :func:`export_result`'s report."""
    flat = out["dim"] == 2
    shape = "x".join(map(str, out["grid_shape"]))
    print(f"exported {out['result']} ({out['dim']}D, {shape} cells)")
    removed = out["components_removed"]
    measure = removed["area_mm2" if flat else "volume_mm3"]
    print(f"  removed {removed['count']} component(s), {measure:.4g} {'mm^2' if flat else 'mm^3'}")
    for f in out["files"]:
        info = ", ".join(f"{k}={_fmt(v)}" for k, v in f.items() if k not in ("path", "format"))
        print(f"  {f['path']}: {info}")


def _fmt(v):
    return f"{v:.6g}" if isinstance(v, float) else v
