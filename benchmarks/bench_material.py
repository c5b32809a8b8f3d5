"""Benchmark of material design (Li & Zheng 2022): the bar with 0, 1, 2 extra vertex sets and the
~12k-hex figure with 0 and 2 extra sets, at full settings. Prints one table row per case: ε_u
(ours vs the paper), ε_E (eq. 16, a maximum) and the median relative error of E, regions, ADMM
iterations, fidelity evaluations, numeric factorizations, CG iterations / CG-solved systems of
the factorization reuse, time and time per factorization.

    .venv/bin/python benchmarks/bench_material.py [--cases bar0 bar1 bar2 figure] [--json]
        [--reuse auto|on|off]

The paper's times are its C++ implementation on a Xeon W-2133 (Table 1).
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from designs.material import Settings, bar_problem, direct, figure_problem, run  # noqa: E402

PAPER = {  # eps_u, time_s
    "bar0": (0.0248, 1049.0),
    "bar1": (0.0061, 1748.0),
    "bar2": (0.0053, 1179.0),
    "figure": (0.0197, 12952.8),
    "figure2": (0.0112, 26025.3),  # the paper's Fig. 4(b) has one extra set; ours has two
}
# weights used in docs/material.md (the scaled fidelity and E/E_ref)
WEIGHTS = {"mu": 1e-7, "r_p": 1e-5}


def case(name: str, height: int):
    if name.startswith("bar"):
        return bar_problem(int(name[3:]), **WEIGHTS)
    return figure_problem(height, extra_sets=2 if name == "figure2" else 0, **WEIGHTS)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=list(PAPER))
    ap.add_argument(
        "--height", type=int, default=80, help="figure height in cells (80: ~12k hexes)"
    )
    ap.add_argument("--json", action="store_true")
    ap.add_argument(
        "--reuse",
        choices=("auto", "on", "off"),
        default="auto",
        help="factorization reuse by preconditioned CG (auto: from direct.REUSE_ABOVE dofs)",
    )
    args = ap.parse_args(argv)
    if args.reuse != "auto":
        direct.REUSE_ABOVE = 0 if args.reuse == "on" else sys.maxsize
    torch.set_default_dtype(torch.float64)
    warnings.simplefilter("ignore")
    rows = []
    for name in args.cases:
        problem = case(name, args.height)
        r = run(problem, Settings())
        paper_eps, paper_t = PAPER[name]
        rows.append(
            {
                "case": name,
                "n_cells": problem.mesh.n_cells,
                "eps_u": r.eps_u_max,
                "eps_u_paper": paper_eps,
                "eps_E": r.eps_E,
                "median_rel_E": float(((r.E - problem.E_true).abs() / problem.E_true).median()),
                "n_regions": r.n_regions,
                "iterations": r.iterations,
                "evaluations": r.evaluations,
                "factorizations": r.factorizations,
                "cg_iterations": r.cg_iterations,
                "cg_solves": r.cg_solves,
                "converged": r.converged,
                "time_s": r.time_s,
                "time_per_factorization_s": r.time_s / max(r.factorizations, 1),
                "time_s_paper": paper_t,
            }
        )
        if not args.json:
            row = rows[-1]
            print(
                f"{name:7s} cells={row['n_cells']:6d} eps_u={row['eps_u']:.4%} "
                f"(paper {paper_eps:.2%}) eps_E={row['eps_E']:.2%} "
                f"median={row['median_rel_E']:.1%} regions={row['n_regions']:4d} "
                f"it={row['iterations']:3d} evals={row['evaluations']:5d} "
                f"fact={row['factorizations']:5d} cg={row['cg_iterations']:5d}/"
                f"{row['cg_solves']:d} time={row['time_s']:7.1f}s (paper {paper_t:g}s) "
                f"{row['time_per_factorization_s'] * 1e3:.0f} ms/fact",
                flush=True,
            )
    if args.json:
        print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
