"""Benchmark of the two-scale design (Zhu et al. 2017): step times, the Fig. 8 comparison and
the constraint formulations.

Cases:

* ``step``: the median time of one design iteration (filter, retraction onto the gamut, solve
  with per-cell C, adjoint, MMA step) on the issue's 96 × 24 macro grid and on larger ones, for
  the analytic and the shipped cubic gamut (2D: the gamuts are 2D; the paper's Table 2 times a
  96 × 24 × 4 3D grid at 5 s per step on its hardware);
* ``fig8``: the Fig. 8 cantilever at half the mass with SIMP p = 3 (the compliance design), the
  analytic gamut E ≤ ρ³ and the cubic gamut;
* ``solvers``: the per-cell gamut constraints held by the Newton retraction (default), by an
  augmented Lagrangian beside MMA, and by Ipopt (the paper's solver, through cyipopt when it
  imports: ``cyipopt-wheels`` ships Ipopt; the project does not depend on it).

Usage::

    python benchmarks/bench_twoscale.py [--case step|fig8|solvers|all] [--nelx N --nely N]
        [--steps N] [--repeat N] [--grids 96x24,192x48] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from designs import compliance  # noqa: E402
from designs.twoscale import (  # noqa: E402
    AnalyticGamut,
    Settings,
    TwoScaleFunctions,
    TwoScaleModel,
    cantilever,
    resolve_gamut,
    run,
)
from torchfem.optim import MMA  # noqa: E402

QUIET = Settings(progress=False, plot=False, map_back=False)


def step_times(nelx: int, nely: int, gamut: str, repeat: int) -> dict:
    """Median seconds of one MMA iteration of the cantilever (after two warm-up steps): wall
    time, and the process's CPU time (all threads; on cores shared with other work the wall
    time counts their turns too, the CPU time does not)."""
    problem = cantilever(nelx, nely, gamut=gamut)
    model = TwoScaleModel(problem, resolve_gamut(problem)[0])
    x = model.initial().requires_grad_(True)
    opt = MMA([x], lower=0.0, upper=1.0, move=problem.move)
    functions = TwoScaleFunctions(model, x)
    times, cpu = [], []
    for k in range(repeat + 2):
        t, c = time.perf_counter(), time.process_time()
        opt.step(functions.closure)
        if k >= 2:
            times.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
    return {
        "case": "step",
        "grid": f"{nelx}x{nely}",
        "cells": nelx * nely,
        "gamut": gamut,
        "median_s": statistics.median(times),
        "min_s": min(times),
        "cpu_median_s": statistics.median(cpu),
        "repeat": repeat,
    }


def simp(nelx: int, nely: int, iterations: int) -> dict:
    """SIMP p = 3 on the same cantilever (density filter of the same radius, MMA)."""
    tw = cantilever(nelx, nely)
    problem = compliance.Problem(name="simp", shape=tw.shape, loads=tw.loads,
                                 supports=tw.supports, volfrac=tw.volfrac, penal=3.0,
                                 filter="density", rmin=tw.rmin, optimizer="mma",
                                 max_iter=iterations, tol=0.001, nu=tw.nu)  # fmt: skip
    t = time.perf_counter()
    r = compliance.run(problem, compliance.Settings(progress=False, plot=False))
    s = r.summary()
    return {"case": "fig8", "grid": f"{nelx}x{nely}", "method": "SIMP p=3",
            "compliance": s["compliance"], "mass": s["volume_fraction"],
            "iterations": s["iterations"], "max_phi": None,
            "time_s": time.perf_counter() - t}  # fmt: skip


def twoscale(nelx: int, nely: int, gamut: str, steps: int, **changes) -> dict:
    t = time.perf_counter()
    r = run(cantilever(nelx, nely, gamut=gamut, max_steps=steps, **changes), QUIET)
    label = f"{gamut} gamut" + "".join(f", {k}={v}" for k, v in changes.items())
    return {"case": "fig8", "grid": f"{nelx}x{nely}", "method": label,
            "compliance": r.compliance, "mass": r.mass, "iterations": r.iterations,
            "max_phi": r.max_phi_optimized, "time_s": time.perf_counter() - t}  # fmt: skip


def ipopt(nelx: int, nely: int, max_iter: int) -> dict | None:
    """Eq. 10 as the paper solves it: Ipopt (L-BFGS Hessian) on the normalized properties of
    the analytic gamut, one Φ(p_i) ≤ 0 per cell (sparse Jacobian: the filtered density reaches
    the neighbours within rmin) and the mass budget."""
    try:
        import cyipopt
    except ImportError:
        return None
    problem = cantilever(nelx, nely, gamut="analytic")
    model = TwoScaleModel(problem, AnalyticGamut(problem.exponent, problem.nu))
    n, k = model.n_cells, model.n_free
    eye = torch.eye(n, dtype=torch.float64)
    H = torch.stack([model.filter(eye[:, j]) for j in range(n)], 1)  # (n, n): ρ̃ = H x_ρ
    rows, cols = torch.nonzero(H, as_tuple=True)
    rho_rows, rho_cols = rows.numpy(), cols.numpy() * k  # x flattened (cell, coordinate)
    own = np.arange(n)
    pattern_r = np.concatenate([rho_rows, *[own] * (k - 1), np.full(n, n)])
    pattern_c = np.concatenate([rho_cols, *[own * k + j for j in range(1, k)], own * k])
    x0 = model.initial().reshape(-1).numpy()
    c0 = float(model.compliance(model.displacements(model.properties(model.initial()))))
    span = (model.upper - model.lower)[model.free]
    counts = []  # Ipopt's iterations, from its callback

    def tensor(x):
        return torch.as_tensor(x, dtype=torch.float64).reshape(n, k)

    class Eq10:
        def objective(self, x):
            with torch.no_grad():
                return float(model.compliance(model.displacements(model.properties(tensor(x)))))

        def gradient(self, x):
            xt = tensor(x).requires_grad_(True)
            c = model.compliance(model.displacements(model.properties(xt))) / c0
            (g,) = torch.autograd.grad(c, xt)
            return (g * c0).reshape(-1).numpy()

        def constraints(self, x):
            with torch.no_grad():
                p = model.properties(tensor(x))
                return np.concatenate([model.phi(p).numpy(), [float(model.mass(p))]])

        def intermediate(self, alg_mod, iter_count, *args):
            counts.append(iter_count)

        def jacobianstructure(self):
            return pattern_r, pattern_c

        def jacobian(self, x):
            q = model.properties(tensor(x)).requires_grad_(True)
            (dphi,) = torch.autograd.grad(model.phi(q).sum(), q)  # Φ_i depends on p_i only
            dphi = dphi[:, model.free] * span  # per normalized coordinate
            rho = (dphi[rows, 0] * H[rows, cols]).numpy()
            consts = [dphi[:, j].numpy() for j in range(1, k)]
            mass = (H.sum(0) / n * span[0]).numpy()
            return np.concatenate([rho, *consts, mass])

    nlp = cyipopt.Problem(n=n * k, m=n + 1, problem_obj=Eq10(), lb=np.zeros(n * k),
                          ub=np.ones(n * k), cl=np.full(n + 1, -1e20),
                          cu=np.concatenate([np.zeros(n), [problem.volfrac]]))  # fmt: skip
    options = {"hessian_approximation": "limited-memory", "max_iter": max_iter,
               "print_level": 0, "tol": 1e-6, "obj_scaling_factor": 1 / c0}  # fmt: skip
    for key, value in options.items():
        nlp.add_option(key, value)
    t = time.perf_counter()
    x, info = nlp.solve(x0)
    elapsed = time.perf_counter() - t
    with torch.no_grad():
        p = model.feasible(model.properties(tensor(x)))
        c = float(model.compliance(model.displacements(p)))
    return {"case": "fig8", "grid": f"{nelx}x{nely}", "method": "analytic gamut, Ipopt",
            "compliance": c, "mass": float(model.mass(p)),
            "iterations": counts[-1] if counts else None,
            "max_phi": float(info["g"][:n].max()), "time_s": elapsed,
            "status": info["status_msg"].decode() if isinstance(info["status_msg"], bytes)
            else str(info["status_msg"])}  # fmt: skip


def _table(rows: list[dict]) -> str:
    keys = [k for k in rows[0] if k != "case"]
    out = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        cells = [f"{r.get(k):.4g}" if isinstance(r.get(k), float) else str(r.get(k)) for k in keys]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", default="step", choices=("step", "fig8", "solvers", "all"))
    ap.add_argument("--nelx", type=int, default=64)
    ap.add_argument("--nely", type=int, default=32)
    ap.add_argument("--steps", type=int, default=40, help="two-scale steps of 5 iterations")
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--grids", default="96x24,192x48,384x96", help="grids of the step case")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    tables = {}
    if args.case in ("step", "all"):
        grids = [tuple(int(v) for v in g.split("x")) for g in args.grids.split(",")]
        gamuts = ("analytic", "2d-cubic")
        tables["step"] = [step_times(nx, ny, g, args.repeat) for nx, ny in grids for g in gamuts]
    nx, ny = args.nelx, args.nely
    if args.case in ("fig8", "all"):
        gamuts = [twoscale(nx, ny, g, args.steps) for g in ("analytic", "2d-cubic")]
        tables["fig8"] = [simp(nx, ny, 5 * args.steps), *gamuts]
    if args.case in ("solvers", "all"):
        rows = [twoscale(nx, ny, "analytic", args.steps),
                twoscale(nx, ny, "analytic", args.steps, constraint="al")]  # fmt: skip
        row = ipopt(nx, ny, 5 * args.steps)
        rows.append(row or {"case": "fig8", "method": "Ipopt: cyipopt does not import here"})
        tables["solvers"] = rows
    if args.json:
        print(json.dumps(tables))
    else:
        for name, rows in tables.items():
            print(f"\n{name} (torch threads {torch.get_num_threads()})\n{_table(rows)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
