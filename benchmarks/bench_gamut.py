"""The gamut's costs: homogenizing batches of 2D cells, building the SDF, querying Φ and ∇Φ.

Prints a markdown table: task, cells, seconds (median of the repeats: wall clock and the process's
CPU time, which a shared machine inflates less), per cell. Rows:

- 10,000 16² square-symmetric cells by :func:`designs.twoscale.cells.homogenize_small` (the
  sampler's path: a quarter of the unknowns for mirror-symmetric cells, batched Cholesky);
- 16² cells without symmetry by the same function (dense batched Cholesky on all unknowns);
- 16² and 64² cells by :func:`torchfem.homogenization.homogenize` (sparse direct, cell by cell),
  on ``--reference`` cells, and the total for 10,000 extrapolated from their median per cell;
- the SDF of the shipped database (build), Φ and ∇Φ at 10⁶ points.

    python benchmarks/bench_gamut.py                 # defaults: 10,000 cells, 3 repeats
    python benchmarks/bench_gamut.py --cells 2000 --reference 20 --repeats 1
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")  # many small factorizations: threads only contend

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402


def timed(fn, repeats):
    """Median wall and CPU seconds of ``fn`` over ``repeats`` calls."""
    wall, cpu = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return float(np.median(wall)), float(np.median(cpu))


def random_cells(n, r, rng, symmetric):
    from designs.twoscale.cells import expand, n_triangle

    if symmetric:
        return expand(rng.random((n, n_triangle(r))) < rng.uniform(0.3, 0.9, (n, 1)), r)
    return rng.random((n, r, r)) < rng.uniform(0.3, 0.9, (n, 1, 1))


def main():
    from designs.twoscale.cells import homogenize_small
    from designs.twoscale.database import load_database
    from designs.twoscale.sdf import GamutSDF
    from torchfem.homogenization import homogenize

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=10_000)
    ap.add_argument("--dense", type=int, default=1000, help="cells without symmetry")
    ap.add_argument("--reference", type=int, default=40, help="cells through homogenize")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=torch.get_num_threads())
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    rows = []

    def row(task, n, fn, total_for=None, repeats=args.repeats):
        wall, cpu = timed(fn, repeats)
        per = wall / n
        extra = f" → {per * total_for:.1f} s for {total_for:,}" if total_for else ""
        rows.append((task, n, wall, cpu, per * 1e3, extra))
        print(f"  {task}: {wall:.2f} s ({per * 1e3:.2f} ms/cell){extra}", flush=True)

    def modulus(cells):
        return torch.as_tensor(1e-9 + cells * (1 - 1e-9), dtype=torch.float64)

    sym = modulus(random_cells(args.cells, 16, rng, True))
    row("16² D4 cells, homogenize_small (mirror subspaces)", args.cells,
        lambda: homogenize_small(sym, chunk=256))  # fmt: skip
    gen = modulus(random_cells(args.dense, 16, rng, False))
    row("16² cells without symmetry, homogenize_small (dense)", args.dense,
        lambda: homogenize_small(gen, chunk=64), total_for=args.cells)  # fmt: skip
    for r in (16, 64):
        n = args.reference if r == 16 else max(2, args.reference // 4)
        x = torch.as_tensor(random_cells(n, r, rng, True), dtype=torch.float64)
        homogenize(x[:1], dim=2)  # the periodic structure of this shape, built once
        row(f"{r}² cells, torchfem homogenize (sparse direct, per cell)", n,
            lambda x=x: homogenize(x, dim=2), total_for=args.cells)  # fmt: skip
    db = load_database("2d-cubic")
    built = {}
    row(f"SDF of the shipped database ({len(db):,} cells, 4D grid)", len(db),
        lambda: built.update(g=GamutSDF.from_database(db)), repeats=1)  # fmt: skip
    g = built["g"]
    u = torch.rand(1_000_000, 4, dtype=torch.float64)
    p = g.lower + u * (g.upper - g.lower)
    row("Φ at 10⁶ points", 1_000_000, lambda: g.phi(p))
    row("Φ and ∇Φ at 10⁶ points (autograd)", 1_000_000, lambda: g.grad(p))
    print()
    print(f"threads {args.threads}, load average {os.getloadavg()[0]:.1f} "
          f"on {os.cpu_count()} cores")  # fmt: skip
    print("| task | cells | wall s | CPU s | ms per cell | |")
    print("|---|---:|---:|---:|---:|---|")
    for task, n, wall, cpu, per, extra in rows:
        print(f"| {task} | {n:,} | {wall:.2f} | {cpu:.2f} | {per:.3g} | {extra.strip(' →')} |")


if __name__ == "__main__":
    main()
