"""Shape-edit timings (paper 004, Table 2) on the procedural opener at the paper's size.

    .venv/bin/python benchmarks/bench_shapeedit.py [--edge-length 0.00142] [--repeats 3]

Prints a table and writes benchmarks/results/shapeedit.json: meshing, set-up (pattern, local
update structure, coefficients, symbolic factorization), direct assembly from coordinates,
parametrized (DD) assembly, local update after a one-domain edit, numeric factorization +
substitution, an edit's solve by CG preconditioned with the previous factorization, and the
whole scaling optimization. Medians of ``--repeats``; run it alone on the machine.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import torch


def median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--edge-length", type=float, default=0.00142)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    torch.set_num_threads(2)
    from designs.shapeedit import ShapeEditor, builtin, optimize_scaling

    t = time.perf_counter()
    setup = builtin("opener", edge_length=args.edge_length)
    mesh_s = time.perf_counter() - t
    mesh = setup.model.mesh
    t = time.perf_counter()
    editor = ShapeEditor(setup.model, setup.domains)
    editor._chol.analyse()
    setup_s = time.perf_counter() - t
    ds, st = editor.stiffness, editor.state
    x = editor.nodes()
    direct = median_time(lambda: ds.direct_values(x, straight=True), args.repeats)
    dd = median_time(lambda: ds.values(st.scales, st.rotations), args.repeats)
    neck = setup.domains.index("neck")
    scales = st.scales.clone()

    def one_domain_edit():
        scales[neck, 2] *= 1.01
        ds.update([neck], scales, st.rotations)

    local = median_time(one_domain_edit, args.repeats)
    values = ds.values(st.scales, st.rotations).numpy()
    b = torch.ones(ds.n, dtype=torch.float64).numpy()

    def factor_solve():
        editor._chol.factor(values)
        editor._chol.solve(b)

    solve = median_time(factor_solve, args.repeats)
    first = editor.analyse()
    editor.scale("neck", [1, 1.0, 1.3])
    t = time.perf_counter()
    edited = editor.analyse()
    edit_s = time.perf_counter() - t
    editor.undo()
    t = time.perf_counter()
    result = optimize_scaling(editor, 55e6)
    opt_s = time.perf_counter() - t
    fresh = editor.check()
    rows = {
        "cells": mesh.n_cells,
        "nodes": mesh.n_nodes,
        "dofs_free": ds.n,
        "nnz_upper": ds.nnz,
        "mesh_s": mesh_s,
        "setup_s": setup_s,
        "direct_assembly_ms": 1e3 * direct,
        "dd_assembly_ms": 1e3 * dd,
        "local_update_ms": 1e3 * local,
        "factor_and_solve_s": solve,
        "edit_analyse_s": edit_s,
        "edit_solver": f"{edited.solver} ({edited.iterations} CG)",
        "optimization_s": opt_s,
        "max_von_mises_before_mpa": first.max_von_mises / 1e6,
        "max_von_mises_after_mpa": fresh.max_von_mises / 1e6,
        "sqp_iterations": result.iterations,
        "constrained_vertices": len(result.constrained_vertices),
        "domains_optimized": len(result.domains_optimized),
        "factorizations": editor.factorizations,
        "sqp_max_von_mises_mpa": [round(h["max_von_mises"] / 1e6, 2) for h in result.history],
    }
    for k, v in rows.items():
        print(f"{k:28s} {v:.4g}" if isinstance(v, float) else f"{k:28s} {v}")
    name = "shapeedit.json" if args.edge_length == 0.00142 else f"shapeedit_{args.edge_length}.json"
    out = Path(__file__).parent / "results" / name
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
