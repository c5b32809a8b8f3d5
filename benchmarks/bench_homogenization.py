"""Periodic homogenization: timings of one cell and Dong et al.'s grid lattice at 40³.

Prints a markdown table: cell, solver, seconds (best of the repeats, wall clock), and the
published comparison (Dong, Tang & Zhao 2018: 40³ voxels, radius 0.1, λ = 115.4, μ = 79.6 give
density 8.5 %, C11 = 7.1876, C12 = 0.3875, C44 = 0.1489).

    python benchmarks/bench_homogenization.py            # 64², 32³ (CG) and the 40³ lattice
    python benchmarks/bench_homogenization.py --direct   # also 32³ by PARDISO (about 30 s)
"""

from __future__ import annotations

import argparse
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


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--direct", action="store_true", help="also time 32³ by PARDISO")
    args = ap.parse_args()
    torch.manual_seed(0)
    print(f"torch threads: {torch.get_num_threads()}\n")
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
    t, _ = best(lambda: homogenize(x3), 1)
    print(f"| 32³ random densities | auto (Jacobi CG, rtol 1e-6) | {t:.2f} |")
    if args.direct:
        t, _ = best(lambda: homogenize(x3, backend="pardiso"), 1)
        print(f"| 32³ random densities | PARDISO | {t:.2f} |")
    lam, mu = 115.4, 79.6
    E, nu = mu * (3 * lam + 2 * mu) / (lam + mu), lam / (2 * (lam + mu))
    x = grid_lattice(40)
    rows = []
    for rtol in (1e-4, 1e-8):
        t, C = best(lambda r=rtol: homogenize(x, E=E, nu=nu, backend="pcg", rtol=r), 1)
        print(f"| 40³ grid lattice | Jacobi CG, rtol {rtol:g} | {t:.2f} |")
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


if __name__ == "__main__":
    main()
