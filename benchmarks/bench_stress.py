"""Benchmark of stress-constrained topology optimization against PolyStress
(Giraldo-Londoño & Paulino 2021, their MATLAB code on their hardware).

Cases:

* ``50k``: the L-bracket at 280 cells per side, 50,176 Q4 in the L (PolyStress: volume 0.33,
  333 iterations, 500 s), to convergence with the thresholded check;
* ``200k``: 560 per side, 200,704 Q4 (PolyStress: 2,883 s);
* ``3d``: one iteration (solve, adjoint, MMA) of a 3D L-bracket of 100k hex cells;
* ``convergence``: the constrained maximum stress of the relaxed and thresholded designs at
  two resolutions (mesh convergence);
* ``small``: 100 per side, for a quick look.

Each row reports the time, iterations, per-iteration time, volume fraction (relaxed and
thresholded), the largest von Mises stress (relaxed design; thresholded design by a fresh solve)
and the peak memory of the process.

Usage::

    python benchmarks/bench_stress.py [--case small|50k|200k|3d|convergence] [--json]
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from designs.stress import Settings, lbracket, run  # noqa: E402
from designs.stress.model import StressModel  # noqa: E402
from designs.stress.run import StressFunctions  # noqa: E402
from torchfem.optim import MMA  # noqa: E402

PAPER = {"50k": (0.33, 333, 500.0), "200k": (None, None, 2883.0)}


def _peak_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def full_run(nelx: int, label: str) -> dict:
    t = time.perf_counter()
    result = run(lbracket(nelx), Settings(progress=False, plot=False))
    s = result.summary()
    paper = PAPER.get(label, (None, None, None))
    return {
        "case": label,
        "cells": int((~result.outside).sum()),
        "time_s": round(time.perf_counter() - t, 1),
        "iterations": s["iterations"],
        "per_iteration_s": round(result.timings["per_iteration_s"], 3),
        "volume_fraction": round(s["volume_fraction"], 4),
        "volume_fraction_thresholded": round(s["volume_fraction_thresholded"], 4),
        "max_von_mises": round(s["max_von_mises"], 2),
        "max_von_mises_thresholded": round(s["max_von_mises_thresholded"], 2),
        "max_von_mises_contour": round(s["max_von_mises_contour"], 2),
        "corrections": s["corrections"],
        "converged": s["converged"],
        "thresholded_within_limit": s["thresholded_within_limit"],
        "paper_volume": paper[0],
        "paper_iterations": paper[1],
        "paper_time_s": paper[2],
        "peak_gib": round(_peak_gib(), 2),
    }


def one_iteration_3d(nelx: int = 80, nelz: int = 25, repeats: int = 3) -> dict:
    """Median time of one iteration (analysis, adjoint, MMA step) after a warm-up."""
    model = StressModel(lbracket(nelx, nelz=nelz))
    x = torch.full((model.n_vars,), 0.5, dtype=torch.float64, requires_grad=True)
    opt = MMA([x], lower=0.0, upper=1.0, move=0.15, asyinit=0.2)
    functions = StressFunctions(model, x)
    opt.step(functions.closure)  # warm-up: pattern, hierarchy set-up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        opt.step(functions.closure)
        times.append(time.perf_counter() - t)
    return {
        "case": "3d",
        "cells": int(model.inside.sum()),
        "dofs": 3 * model.mesh.n_nodes,
        "iteration_s": round(sorted(times)[len(times) // 2], 2),
        "peak_gib": round(_peak_gib(), 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", default="small",
                        choices=["small", "50k", "200k", "3d", "convergence"])  # fmt: skip
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.case == "3d":
        rows = [one_iteration_3d()]
    elif args.case == "convergence":
        rows = [full_run(n, f"{n} per side") for n in (100, 200)]
    else:
        rows = [full_run({"small": 100, "50k": 280, "200k": 560}[args.case], args.case)]
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    keys = list(rows[0])
    print(" | ".join(keys))
    for row in rows:
        print(" | ".join(str(row[k]) for k in keys))


if __name__ == "__main__":
    main()
