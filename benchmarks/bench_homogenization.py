"""Periodic homogenization: timings of one cell, a batch of 2D cells, and Dong et al.'s grid
lattice at 40³.

Prints markdown tables: cell, solver, seconds (median of the repeats: wall clock and the process's
CPU time, which a shared machine inflates less), and the published comparison (Dong, Tang & Zhao
2018: 40³ voxels, radius 0.1, λ = 115.4, μ = 79.6 give density 8.5 %, C11 = 7.1876,
C12 = 0.3875, C44 = 0.1489). The 32³ solvers run interleaved (A, B, A, B, ...) so that a load
from other processes hits both alike.

    python benchmarks/bench_homogenization.py             # 64², 32³ A/B, the 40³ lattice
    python benchmarks/bench_homogenization.py --direct    # also 32³ by PARDISO (about 30 s)
    python benchmarks/bench_homogenization.py --batch 10000 --batch-shape 32 32
    python benchmarks/bench_homogenization.py --ab-only --threads 1 --repeats 3
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from torchfem.homogenization import homogenize, symmetry_fits


def grid_lattice(n, radius=0.1):
    c = (np.arange(n) + 0.5) / n - 0.5
    X, Y, Z = np.meshgrid(c, c, c, indexing="ij")
    r2 = radius**2
    return ((Y**2 + Z**2 < r2) | (X**2 + Z**2 < r2) | (X**2 + Y**2 < r2)).astype(float)


def best(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def interleaved(fns: dict, repeats: int):
    """Median wall and CPU seconds of each function, run in turns (A, B, A, B, ...)."""
    wall = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    out = {}
    for _ in range(repeats):
        for k, fn in fns.items():
            t, c = time.perf_counter(), time.process_time()
            out[k] = fn()
            wall[k].append(time.perf_counter() - t)
            cpu[k].append(time.process_time() - c)
    return {k: (float(np.median(wall[k])), float(np.median(cpu[k])), out[k]) for k in fns}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--direct", action="store_true", help="also time 32³ by PARDISO")
    ap.add_argument("--repeats", type=int, default=5, help="32³ A/B rounds")
    ap.add_argument("--batch", type=int, default=0, help="time a batch of this many 2D cells")
    ap.add_argument("--batch-shape", type=int, nargs=2, default=(32, 32))
    ap.add_argument("--threads", type=int, default=0, help="torch threads (default: torch's)")
    ap.add_argument("--ab-only", action="store_true", help="only the 32³ A/B")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"torch threads: {torch.get_num_threads()}, load average {load:.1f}\n")
    ab_32(args.repeats)
    if args.ab_only:
        return
    print("| cell | solver | seconds |")
    print("|---|---|---|")
    x2 = torch.rand(64, 64, dtype=torch.float64)
    homogenize(x2)  # first call builds the periodic pattern and the scale map (kept per shape)
    t, _ = best(lambda: homogenize(x2), 10)
    print(f"| 64² random densities | auto (PARDISO) | {t:.4f} |")
    xg = x2.clone().requires_grad_(True)
    t, _ = best(lambda: torch.autograd.grad(homogenize(xg)[0, 0], xg), 5)
    print(f"| 64² with dC11/dx | auto (PARDISO) | {t:.4f} |")
    x3 = torch.rand(32, 32, 32, dtype=torch.float64)
    if args.batch:
        xb = torch.rand(args.batch, *args.batch_shape, dtype=torch.float64)
        homogenize(xb[:2], dim=2)
        t, _ = best(lambda: homogenize(xb, dim=2), 1)
        shape = "×".join(map(str, args.batch_shape))
        print(f"| batch of {args.batch} {shape} random | auto (PARDISO) | {t:.2f} |")
    if args.direct:
        t, _ = best(lambda: homogenize(x3, backend="pardiso"), 1)
        print(f"| 32³ random densities | PARDISO | {t:.2f} |")
    lam, mu = 115.4, 79.6
    E, nu = mu * (3 * lam + 2 * mu) / (lam + mu), lam / (2 * (lam + mu))
    x = grid_lattice(40)
    rows = []
    for rtol in (1e-4, 1e-8):
        t, C = best(lambda r=rtol: homogenize(x, E=E, nu=nu, rtol=r), 1)
        print(f"| 40³ grid lattice | auto (periodic multigrid), rtol {rtol:g} | {t:.2f} |")
        rows.append((rtol, C))
    print("\n| quantity | Dong et al. 2018 | torchfem (rtol 1e-4) | torchfem (rtol 1e-8) |")
    print("|---|---|---|---|")
    print(f"| density | 8.5 % | {100 * x.mean():.2f} % | {100 * x.mean():.2f} % |")
    for name, (i, j), ref in [
        ("C11", (0, 0), 7.1876),
        ("C12", (0, 1), 0.3875),
        ("C44", (3, 3), 0.1489),
    ]:
        vals = " | ".join(f"{float(C[i, j]):.6f}" for _, C in rows)
        print(f"| {name} | {ref} | {vals} |")
    fits = symmetry_fits(rows[-1][1])
    print(f"\nsymmetry class {fits['class']}, cubic fit {fits['cubic']}")


def ab_32(repeats: int):
    """One 32³ cell of random densities: Jacobi CG (the previous default) against the periodic
    multigrid (the default now), interleaved; C of each against the other."""
    x = torch.rand(32, 32, 32, dtype=torch.float64)
    fns = {
        "Jacobi CG, rtol 1e-6 (before)": lambda: homogenize(x, backend="pcg"),
        "periodic multigrid, rtol 1e-6 (auto, after)": lambda: homogenize(x),
    }
    for fn in fns.values():
        fn()  # the first call builds the pattern (CG) and the caches
    res = interleaved(fns, repeats)
    print(f"32³ random densities, {repeats} interleaved rounds, median seconds:\n")
    print("| solver | wall | CPU |")
    print("|---|---|---|")
    for k, (w, c, _) in res.items():
        print(f"| {k} | {w:.2f} | {c:.2f} |")
    Cs = [r[2] for r in res.values()]
    diff = float((Cs[0] - Cs[1]).abs().max() / Cs[1].abs().max())
    print(f"\nmax |C_CG − C_MG| / max |C| = {diff:.1e}\n")


if __name__ == "__main__":
    main()
