"""``torchfem demo``: a default design end to end, files under ``--out``.

Steps: (1) optimize the top88 MBB beam (60 × 20, OC, sensitivity filter) and write its result
directory and pictures under ``OUT/mbb``; (2) export it as a laser-cut part with 2 mm cells (SVG,
DXF, the extruded 3 mm plate as STL, and a PNG preview of the cut paths), exactly as
``torchfem export`` does; (3) write ``OUT/summary.json``, the object ``--json`` prints.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from .output import emit

CELL_SIZE_MM = 2.0
THICKNESS_MM = 3.0
EXPORTS = ("svg", "dxf", "stl", "png")


def register(sub):
    p = sub.add_parser("demo", help="run the default end-to-end example and write its files")
    p.add_argument("--out", default="out", help="output folder (default: out)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    from designs.compliance import Settings, mbb
    from designs.compliance import run as optimize
    from torchfem.errors import TorchFEMError
    from torchfem.io import check_writable, write_atomic

    from .export import export_result, print_report
    from .main import build_parser

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise TorchFEMError(f"--out {str(out)!r} is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise TorchFEMError(f"cannot make the folder {str(out)!r}: {exc.strerror}") from None
    check_writable(out / "summary.json")  # before a minute of work, not after
    t0 = time.perf_counter()
    result = optimize(mbb(60, 20), Settings(progress=not args.json), out=out / "mbb")
    argv = ["export", str(result.path), "--cell-size-mm", str(CELL_SIZE_MM)]
    argv += ["--thickness-mm", str(THICKNESS_MM)]
    argv += [arg for ext in EXPORTS for arg in (f"--{ext}", str(out / f"mbb.{ext}"))]
    exports = export_result(build_parser(argv).parse_args(argv))
    s = result.summary()
    summary = {
        "problem": "MBB beam 60x20 (top88 settings)",
        "iterations": s["iterations"],
        "compliance": s["compliance"],
        "volume_fraction": s["volume_fraction"],
        "result": str(result.path),
        "files": [str(p) for p in result.files.values()] + [f["path"] for f in exports["files"]],
        "exports": exports["files"],
        "time_s": time.perf_counter() - t0,
    }
    write_atomic(out / "summary.json", json.dumps(summary, indent=2))
    if args.json:
        emit(summary, True)
        return 0
    print_report(exports)
    emit({k: v for k, v in summary.items() if k != "exports"}, False, title="torchfem demo")
    return 0
