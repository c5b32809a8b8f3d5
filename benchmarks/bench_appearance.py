"""Benchmark of structure-and-appearance optimization at the Table 1 sizes of Martínez et al.
2015.

Cases (finest grid, exemplar, the paper's time and iteration count on one i7-4770K thread):

* ``62k``:  352 x 176 = 61,952 cells, sponge 200 x 200 (paper Fig. 2: 1'56", 77 iterations)
* ``202k``: 640 x 320 = 204,800 cells, web 240 x 240 (paper Fig. 1: 8'33", 120 iterations)

Each run uses the paper's settings (N = 15, r = 1.2, λ_occ = 20, three levels) with iteration
caps that add up to the paper's count, and reports the split of the appearance phase: FEM,
matching, appearance energy/gradient, optimizer step; C_opt (the SIMP reference) is timed apart.

Usage::

    python benchmarks/bench_appearance.py [--case 62k|202k|small] [--threads 2] [--json]
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from designs.appearance import Settings, builtin, run  # noqa: E402

CASES = {
    # name: (nelx, nely, exemplar, exemplar px, feature px, caps, paper time s, paper iterations)
    "small": (96, 48, "sponge", 100, 16, (20, 10, 5), None, None),
    "62k": (352, 176, "sponge", 200, 24, (40, 25, 12), 116, 77),
    "202k": (640, 320, "web", 240, 24, (60, 40, 20), 513, 120),
}


def _progress(iteration: int, x, d: dict) -> None:
    print(
        f"level {d['level']} it {d['iteration']}: C/Cmax {d['compliance_ratio']:.3f} "
        f"V {d['volume']:.3f} inner {d['inner']} {d['step_s']:.1f} s",
        file=sys.stderr,
        flush=True,
    )


def bench(case: str, device=None) -> dict:
    nelx, nely, kind, px, feature, caps, paper_s, paper_it = CASES[case]
    problem = builtin(
        "bridge", nelx=nelx, nely=nely, exemplar=kind, exemplar_size=px, exemplar_feature=feature
    )
    settings = Settings(
        alpha=1.2, iterations=list(caps), copt_iterations=[60, 30, 15], progress=False
    )
    t0, cpu0 = time.perf_counter(), time.process_time()
    res = run(problem, settings, device=device, callback=_progress)
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    t = res.timings
    appearance_phase = wall - t["c_opt_s"] - t["measure_s"]
    return {
        "case": case,
        "cells": nelx * nely,
        "exemplar": f"{kind} {px}x{px}",
        "iterations": sum(res.iterations_per_level),
        "iterations_per_level": res.iterations_per_level,
        "appearance_phase_s": appearance_phase,
        "c_opt_s": t["c_opt_s"],
        "fem_s": t["fem_s"],
        "matching_s": t["matching_s"],
        "appearance_s": t["appearance_s"],
        "optimizer_s": t["optimizer_s"],
        "measure_s": t["measure_s"],
        "total_s": wall,
        # CPU seconds of this process: on a loaded machine, the better estimate of an idle
        # machine's wall time with one thread
        "cpu_s": cpu,
        "compliance_ratio": res.compliance_ratio,
        "c_opt": res.c_opt,
        "c_opt_per_level": res.c_opt_per_level,
        "compliance": res.compliance,
        "appearance_energy": res.appearance_energy,
        "appearance_energy_c_opt": res.appearance_energy_c_opt,
        "fe_solves": t.get("fe_solves"),
        "paper_s": paper_s,
        "paper_iterations": paper_it,
        "threads": torch.get_num_threads(),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=sorted(CASES), action="append")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", default=None)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.set_default_dtype(torch.float64)
    # the first torch.optim optimizer of a process imports torch._dynamo (about 1.5 s here);
    # load it before the clock starts, so that the rows time the method and not a module load
    importlib.import_module("torch._dynamo")
    rows = [bench(c, args.device) for c in (args.case or ["62k", "202k"])]
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    head = "| case | cells | iters | appearance phase s | FEM | matching | energy | optimizer |"
    print(head + " C_opt s | final measure s | total s (CPU s) | FE solves | C/C_opt | paper |")
    print("|" + "---|" * 14)
    for r in rows:
        paper = f"{r['paper_s']} s / {r['paper_iterations']} it" if r["paper_s"] else "-"
        print(
            f"| {r['case']} | {r['cells']} | {r['iterations']} | {r['appearance_phase_s']:.1f} | "
            f"{r['fem_s']:.1f} | {r['matching_s']:.1f} | {r['appearance_s']:.1f} | "
            f"{r['optimizer_s']:.1f} | {r['c_opt_s']:.1f} | {r['measure_s']:.1f} | "
            f"{r['total_s']:.1f} ({r['cpu_s']:.1f}) | {r['fe_solves']} | "
            f"{r['compliance_ratio']:.4f} | {paper} |"
        )


if __name__ == "__main__":
    main()
