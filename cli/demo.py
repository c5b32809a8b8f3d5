"""``torchfem demo``: a default design end to end, files under ``--out``."""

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

    from torchfem import Elasticity, Grid, Isotropic
    from torchfem.io import write_mesh

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    grid = Grid((40, 10, 10), cell_size=0.1)
    model = Elasticity(grid, Isotropic(E=1000.0, nu=0.3))
    model.fix(where=lambda x: x[:, 0] < 1e-9)
    model.add_traction(grid.select_faces(lambda x: x[:, 0] > 4 - 1e-9), [0.0, -1.0, 0.0])
    sol = model.solve()
    vm = sol.von_mises()[0, :, 0]
    path = write_mesh(
        out / "cantilever.vtu", grid, point_data={"u": sol.u[0]}, cell_data={"von_mises": vm}
    )
    summary = {
        "problem": "cantilever 40x10x10 H8",
        "dofs": grid.n_dofs,
        "compliance": float(sol.compliance()),
        "max_deflection": float(sol.u[0, :, 1].abs().max()),
        "max_von_mises": float(vm.max()),
        "time_s": time.perf_counter() - t0,
        "files": [str(path)],
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    emit(summary, args.json, title="torchfem demo")
    return 0
