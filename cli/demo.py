"""``torchfem demo``: a default design end to end, files under ``--out``.

Steps: (1) optimize the top88 MBB beam (60 × 20, OC, sensitivity filter) and write its result
directory and convergence plot under ``OUT/mbb``; (2) export it as a laser-cut part (SVG, DXF,
the extruded 3 mm plate as STL, and a PNG preview of the cut paths), exactly as
``torchfem export`` does; (3) write a summary.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from .output import emit


def register(sub):
    p = sub.add_parser("demo", help="run the default end-to-end example and write its files")
    p.add_argument("--out", default="out", help="output folder (default: out)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    from designs.compliance import Settings, mbb
    from designs.compliance import run as optimize

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    # step 1: the design
    result = optimize(mbb(60, 20), Settings(progress=not args.json), out=out / "mbb")
    files = [str(result.path / name) for name in ("result.json", "result.npz", "convergence.png")]
    # step 2: the files a laser cutter and a printer read, through the export command's code
    from .export import export_result, print_report
    from .main import build_parser

    exports = export_result(
        build_parser().parse_args(
            [
                "export",
                str(result.path),
                "--cell-size-mm",
                "2",
                "--thickness-mm",
                "3",
                *(
                    arg
                    for ext in ("svg", "dxf", "stl", "png")
                    for arg in (f"--{ext}", str(out / f"mbb.{ext}"))
                ),
            ]
        )
    )
    files += [f["path"] for f in exports["files"]]
    summary = {
        "problem": "MBB beam 60x20 (top88 settings)",
        "iterations": result.summary["iterations"],
        "compliance": result.summary["compliance"],
        "volume_fraction": result.summary["volume_fraction"],
        "result": str(result.path),
        "files": files,
        "time_s": time.perf_counter() - t0,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    if not args.json:
        print_report(exports)
    emit(summary, args.json, title="torchfem demo")
    return 0
