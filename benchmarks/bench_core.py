"""Core benchmark: pattern setup, assembly, forward solve and backward of one SIMP-style step.

Each case runs in its own subprocess so its peak memory is its own. The step: per-cell stiffness
scale s = E_min + ρ³ (1 − E_min) from a uniform density ρ = 0.3 requiring grad, displacements,
compliance, dc/dρ. 2D: an MBB-like cantilever (left edge clamped, a unit load at the bottom of the
free end); 3D: top3d's cantilever (face x = 0 clamped, unit loads on the free end's bottom edge).

Columns: ``pattern`` (sparsity pattern on free dofs; none for the matrix-free path), ``assembly``
(element matrices scattered into CSR values; for ``multigrid`` the hierarchy's Galerkin setup),
``forward`` (factorization or preconditioned CG), ``backward`` (adjoint and gradient), peak memory
above the interpreter's, and dofs per second of the whole step.

    python benchmarks/bench_core.py             # default sizes, a few minutes on 2 cores
    python benchmarks/bench_core.py --full      # the issue's full sweep (up to 1000x500, 80x40x40)
    python benchmarks/bench_core.py --compare   # also compare the CPU backends at a few sizes
    python benchmarks/bench_core.py --mg-scaling [--levels]  # matrix-free multigrid 16k to 1M
                                                # cells: per-cell cost, memory, V-cycle per level
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_2D = ["100x50", "200x100", "400x200"]
DEFAULT_3D = ["20x10x10", "40x20x20"]
FULL_2D = ["100x50", "200x100", "400x200", "1000x500"]
FULL_3D = ["20x10x10", "40x20x20", "60x30x30", "80x40x40"]
COMPARE = ["200x100", "20x10x10", "40x20x20"]
COMPARE_FULL = ["200x100", "1000x500", "20x10x10", "40x20x20", "60x30x30"]
BACKENDS = ["pardiso", "splu", "cholespy", "amg", "multigrid-csr", "multigrid"]
SPLU_MAX_DOFS = 60_000  # SuperLU's 3D fill-in makes larger cases take minutes


def run_case(shape, backend, threads):
    """One case in this process; returns a dict of timings (seconds) and memory (MiB)."""
    import resource
    import time

    import torch

    torch.set_default_dtype(torch.float64)
    torch.set_num_threads(threads)
    sys.path.insert(0, str(ROOT))
    from torchfem import Elasticity, Grid, Isotropic
    from torchfem.linalg import solve

    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    grid = Grid(shape)
    d = grid.dim
    model = Elasticity(grid, Isotropic(1.0, 0.3))
    model.fix(where=lambda x: x[:, 0] < 1e-9)
    n = shape
    if d == 2:
        model.add_force(box=([n[0], 0], [n[0], 0]), force=[0.0, -1.0])
    else:
        model.add_force(box=([n[0], 0, 0], [n[0], 0, n[2]]), force=[0.0, -1.0, 0.0])
    model.check_constraints_once()
    out = {"grid": "x".join(map(str, shape)), "backend": backend, "dofs": grid.n_dofs}
    for _ in range(2):  # the second, warm step is reported (a SIMP loop repeats it)
        out.update(_step(model, grid, backend, solve, time, torch))
        if out.get("pattern_first") is None:
            out["pattern_first"] = out["pattern"]
    out["pattern"] = out.pop("pattern_first")  # one-time cost, from the first step
    c = out.pop("c")
    out["compliance"] = float(c.detach())
    out["memory_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 - base
    return out


def _step(model, grid, backend, solve, time, torch):
    """One SIMP-style step: scale from densities, solve, compliance, gradient."""
    out = {}
    rho = torch.full((grid.n_cells,), 0.3, requires_grad=True)
    t0 = time.perf_counter()
    s = 1e-9 + rho**3 * (1 - 1e-9)
    if backend == "multigrid":  # matrix-free Grid path
        out["pattern"] = 0.0
        t = time.perf_counter()
        mg = model.grid_multigrid(s)
        out["assembly"] = time.perf_counter() - t  # the hierarchy (Galerkin) setup
        out["levels"] = len(mg.levels)
        del mg
        t = time.perf_counter()
        c = model.solve(s, backend="multigrid").compliance()
        out["forward"] = time.perf_counter() - t - out["assembly"]
    else:
        t = time.perf_counter()
        asm = model.assembler
        out["pattern"] = time.perf_counter() - t
        t = time.perf_counter()
        values = asm.values(model.element_stiffness(s))
        out["assembly"] = time.perf_counter() - t
        b = asm.reduce(model.forces).T.contiguous()
        t = time.perf_counter()
        if backend == "cholespy":
            c = _cholespy(asm.pattern, values, b)
        else:
            name = "multigrid" if backend == "multigrid-csr" else backend
            x = solve(asm.pattern, values, b, name, **model._solver_context(s, None, None, None))
            c = (b * x).sum()
        out["forward"] = time.perf_counter() - t
    t = time.perf_counter()
    out["backward"] = None
    if c.requires_grad:
        c.backward()
        out["backward"] = time.perf_counter() - t
    total = time.perf_counter() - t0
    if backend == "multigrid":  # the hierarchy was built twice: once alone, to time it
        total -= out["assembly"]
    out.update(total=total, c=c, dofs_per_s=grid.n_dofs / total)
    return out


def _cholespy(pattern, values, b):
    """Factor + solve with cholespy (no autograd: forward only)."""
    import torch
    from cholespy import CholeskySolverD, MatrixType

    solver = CholeskySolverD(pattern.n, pattern.crow, pattern.col, values.detach(), MatrixType.CSR)
    x = torch.zeros_like(b)
    solver.solve(b.detach().contiguous(), x)
    return (b * x).sum()


def subprocess_case(shape, backend, threads, timeout):
    cmd = [sys.executable, __file__, "--case", shape, backend, "--threads", str(threads)]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"grid": shape, "backend": backend, "error": f"over {timeout} s"}
    if res.returncode != 0:
        last = (res.stderr.strip().splitlines() or ["failed"])[-1]
        return {"grid": shape, "backend": backend, "error": last[:60]}
    return json.loads(res.stdout.strip().splitlines()[-1])


def fmt(row) -> str:
    if "error" in row:
        return f"| {row['grid']} | {row['backend']} | — | — | — | — | — | — | — | {row['error']} |"

    def t(k):
        v = row.get(k)
        return "—" if v is None else f"{v:.2f}"

    return (
        f"| {row['grid']} | {row['backend']} | {row['dofs']:,} | {t('pattern')} | "
        f"{t('assembly')} | {t('forward')} | {t('backward')} | {t('total')} | "
        f"{row['memory_mib']:.0f} | {row['dofs_per_s']:,.0f} |"
    )


HEADER = (
    "| grid | backend | dofs | pattern s | assembly s | forward s | backward s | total s "
    "| memory MiB | dofs/s |\n|---|---|---|---|---|---|---|---|---|---|"
)


LOOP_2D = ["352x176", "176x88"]  # the appearance design's fine and medium levels (62k cells)


def _wall_pattern(shape, seed, torch):
    """SIMP stiffness (penalty 3, E_min = 1e-9) of a Voronoi wall pattern between a solid deck
    and bottom chord (the appearance design's "cells" look), sites every ~17 cells."""
    nx, ny = shape
    g = torch.Generator().manual_seed(seed)
    sites = torch.rand(max(4, nx * ny // 300), 2, generator=g) * torch.tensor([nx, ny]).double()
    ix, iy = torch.meshgrid(torch.arange(nx) + 0.5, torch.arange(ny) + 0.5, indexing="ij")
    c = torch.stack([ix.reshape(-1), iy.reshape(-1)], 1).double()
    d = torch.cdist(c, sites).topk(2, dim=1, largest=False).values
    w = d[:, 1] - d[:, 0]
    rho = torch.sigmoid((torch.quantile(w, 0.35) - w) / 0.7).reshape(nx, ny)
    rho[:, int(0.96 * ny) :] = 1.0
    rho[:, :2] = 1.0
    return rho.reshape(-1)


def design_loop_2d(shape, threads, steps=4):
    """Successive solves of a 2D design loop (density moving 3% per step towards another
    pattern): mean wall and CPU seconds per solve after the first, per backend."""
    import time

    import torch

    torch.set_default_dtype(torch.float64)
    torch.set_num_threads(threads)
    sys.path.insert(0, str(ROOT))
    from torchfem import Elasticity, Grid, Isotropic
    from torchfem.linalg import PardisoCholesky

    nx, ny = shape
    model = Elasticity(Grid(shape), Isotropic(1.0, 0.3))
    model.fix(box=([0, 0], [nx // 20, 0]))
    model.fix(box=([nx - nx // 20, 0], [nx, 0]))
    model.add_force(box=([0, ny], [nx, ny]), force=[0.0, -1.0])
    rho0, rho1 = _wall_pattern(shape, 0, torch), _wall_pattern(shape, 1, torch)
    designs = [
        1e-9 + (1 - 1e-9) * ((1 - a) * rho0 + a * rho1) ** 3
        for a in torch.linspace(0, 0.03 * (steps - 1), steps).tolist()
    ]
    asm = model.assembler
    b = asm.reduce(model.forces).T.contiguous()
    rows = []

    def timed(name, fn):
        walls, cpus, its, out = [], [], [], None
        for s in designs:
            t0, c0 = time.perf_counter(), time.process_time()
            out, it = fn(s, out)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
            its.append(it)
        rows.append(
            dict(
                grid=f"{nx}x{ny}",
                dofs=asm.pattern.n,
                backend=name,
                first=walls[0],
                wall=sum(walls[1:]) / (steps - 1),
                cpu=sum(cpus[1:]) / (steps - 1),
                iterations=its[1:],
            )
        )

    def pardiso_reused(s, prev):
        with torch.no_grad():
            return model.solve(s, backend="pardiso").u, None

    def pardiso_fresh(s, prev):
        chol = PardisoCholesky.from_pattern(asm.pattern)
        with torch.no_grad():
            chol.factor(asm.values(model.element_stiffness(s)))
            return asm.expand(chol.solve(b).T.contiguous()), None

    def multigrid(warm):
        def run(s, prev):
            full = (model.forces * ~model.fixed).T.contiguous()
            mg = model.grid_multigrid(s)
            x0 = None if (prev is None or not warm) else prev
            x = mg.solve(full, rtol=1e-8, x0=x0)
            return x, mg.info["iterations"]

        return run

    timed("pardiso (analysis reused)", pardiso_reused)
    timed("pardiso (analysis each solve)", pardiso_fresh)
    timed("multigrid cold, rtol 1e-8", multigrid(False))
    timed("multigrid warm x0, rtol 1e-8", multigrid(True))
    return rows


MG_SCALING = ["40x20x20", "80x40x40", "100x100x100"]


def mg_scaling_case(shape, threads, repeats, levels):
    """Warm SIMP steps (uniform ρ = 0.3, solve + adjoint through ``Elasticity.solve``) on the
    matrix-free multigrid: median wall and CPU seconds, CG iterations, peak RSS (MiB, the whole
    process), the hierarchy; with ``levels`` also one V-cycle's time per level and part."""
    import resource
    import statistics
    import time

    import torch

    torch.set_default_dtype(torch.float64)
    torch.set_num_threads(threads)
    sys.path.insert(0, str(ROOT))
    from torchfem import Elasticity, Grid, Isotropic

    grid = Grid(shape)
    model = Elasticity(grid, Isotropic(1.0, 0.3))
    model.fix(where=lambda x: x[:, 0] < 1e-9)
    model.add_force(box=([shape[0], 0, 0], [shape[0], 0, shape[2]]), force=[0.0, -1.0, 0.0])
    model.check_constraints_once()

    def step():
        rho = torch.full((grid.n_cells,), 0.3, requires_grad=True)
        sol = model.solve(1e-9 + rho**3 * (1 - 1e-9), backend="multigrid")
        c = sol.compliance()
        c.backward()
        return float(c.detach()), sol.diagnostics.iterations

    step()  # warm-up: imports, the first allocations
    walls, cpus = [], []
    for _ in range(repeats):
        t, c0 = time.perf_counter(), time.process_time()
        c, its = step()
        walls.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c0)
    s = torch.full((grid.n_cells,), 1e-9 + 0.027 * (1 - 1e-9))
    setups = []
    for _ in range(repeats):  # the hierarchy alone (Galerkin levels, bounds, coarse factor)
        t = time.perf_counter()
        mg = model.grid_multigrid(s)
        setups.append(time.perf_counter() - t)
    setup = statistics.median(setups)
    wall = statistics.median(walls)
    out = {
        "grid": "x".join(map(str, shape)),
        "cells": grid.n_cells,
        "dofs": grid.n_dofs,
        "wall": wall,
        "walls": walls,
        "cpu": statistics.median(cpus),
        "ns_per_cell": wall / grid.n_cells * 1e9,
        "iterations": its,
        "setup": setup,
        "compliance": c,
        "levels": len(mg.levels),
        "shapes": ["x".join(map(str, lvl.shape)) for lvl in mg.levels],
        "coarse_dofs": mg.levels[-1].n_dofs,
        "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "load": os.getloadavg(),
    }
    if levels:
        r = torch.randn(grid.n_dofs, 1) * (~model.fixed)[:, None]
        out["vcycle"] = _vcycle_parts(mg, r, repeats=3)
        t = time.perf_counter()
        mg.matvec(r)
        out["matvec_f64"] = time.perf_counter() - t
    return out


def _vcycle_parts(mg, r, repeats):
    """Seconds per V-cycle, per level and part: the cycle of ``GridMultigrid._vcycle`` with a
    timer around each part (the median of ``repeats`` cycles)."""
    import statistics
    import time
    from collections import defaultdict

    import torch

    from torchfem.linalg.multigrid.smoother import chebyshev_smooth

    def timed(parts, key, f):
        t = time.perf_counter()
        y = f()
        parts[key] += time.perf_counter() - t
        return y

    def cycle(parts, i, b):
        lvl = mg.levels[i]
        if i == len(mg.levels) - 1:
            k = b.shape[-1]
            solve = lambda: torch.cholesky_solve(b.reshape(-1, k), lvl.chol)  # noqa: E731
            return timed(parts, (i, "coarse"), solve).reshape(b.shape)
        x = timed(parts, (i, "smooth"), lambda: chebyshev_smooth(lvl, b, None, mg.degree))
        res = timed(parts, (i, "residual"), lambda: b - lvl.apply(x))
        coarse = mg.levels[i + 1]
        bc = timed(parts, (i, "restrict"), lambda: mg._restrict(lvl, coarse, res))
        xc = cycle(parts, i + 1, bc)
        x = timed(parts, (i, "prolong"), lambda: x + mg._prolong(lvl, xc))
        return timed(parts, (i, "smooth"), lambda: chebyshev_smooth(lvl, b, x, mg.degree))

    b = mg._as_nodes(r).to(mg.precision)
    runs = []
    for _ in range(repeats + 1):
        parts = defaultdict(float)
        cycle(parts, 0, b)
        runs.append(parts)
    runs = runs[1:]  # the first one warms up
    rows = []
    for i, lvl in enumerate(mg.levels):
        row = {"level": i, "shape": "x".join(map(str, lvl.shape))}
        for part in ("smooth", "residual", "restrict", "prolong", "coarse"):
            if (i, part) in runs[0]:
                row[part] = statistics.median(run[(i, part)] for run in runs)
        rows.append(row)
    return rows


def mg_scaling(args):
    """The ``--mg-scaling`` tables: one subprocess per grid (its own peak memory)."""
    rows = []
    for g in args.grids or MG_SCALING:
        reps = args.repeat or (2 if _dofs(g) > 1_000_000 else 3)
        cmd = [sys.executable, __file__, "--mg-case", g, "--threads", str(args.threads)]
        cmd += ["--repeat", str(reps)] + (["--levels"] if args.levels else [])
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout)
        if res.returncode != 0:
            print(f"{g}: failed: {(res.stderr.strip().splitlines() or ['?'])[-1]}", flush=True)
            continue
        rows.append(json.loads(res.stdout.strip().splitlines()[-1]))
    base = next((r for r in rows if r["grid"] == "80x40x40"), rows[0] if rows else None)
    print(
        "| grid | cells | dofs | step s (median) | CPU s | CG its | (step − setup)/its s "
        "| setup s | ns/cell "
        "| vs 80x40x40 | peak RSS MiB | levels | coarsest (dofs) | load avg |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    )
    for r in rows:
        print(
            f"| {r['grid']} | {r['cells']:,} | {r['dofs']:,} | {r['wall']:.2f} | {r['cpu']:.2f} "
            f"| {r['iterations']} | {(r['wall'] - r['setup']) / r['iterations']:.3f} "
            f"| {r['setup']:.2f} | {r['ns_per_cell']:,.0f} "
            f"| {r['ns_per_cell'] / base['ns_per_cell']:.2f} | {r['peak_mib']:,.0f} "
            f"| {r['levels']} | {r['shapes'][-1]} ({r['coarse_dofs']:,}) "
            f"| {', '.join(f'{v:.2f}' for v in r['load'])} |"
        )
    for r in rows if args.levels else []:
        print(f"\nV-cycle at {r['grid']} (ms; fine matvec, float64: {1e3 * r['matvec_f64']:.1f})")
        print("\n| level | shape | smooth | residual | restrict | prolong | coarse |")
        print("|---|---|---|---|---|---|---|")
        for lv in r["vcycle"]:

            def ms(k, lv=lv):
                return f"{1e3 * lv[k]:.1f}" if k in lv else "—"

            print(
                f"| {lv['level']} | {lv['shape']} | {ms('smooth')} | {ms('residual')} | "
                f"{ms('restrict')} | {ms('prolong')} | {ms('coarse')} |"
            )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description="torchfem core benchmark")
    ap.add_argument("--full", action="store_true", help="the full size sweep")
    ap.add_argument("--compare", action="store_true", help="compare the CPU backends")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per case")
    ap.add_argument("--json", metavar="FILE", help="also write all rows as JSON")
    ap.add_argument("--case", nargs=2, metavar=("GRID", "BACKEND"), help=argparse.SUPPRESS)
    ap.add_argument(
        "--loop2d",
        action="store_true",
        help="only the 2D design-loop table (appearance sizes): per-solve wall and CPU time",
    )
    ap.add_argument(
        "--mg-scaling",
        action="store_true",
        help="only the matrix-free multigrid scaling table (3D, 16k to 1M cells)",
    )
    ap.add_argument("--levels", action="store_true", help="with --mg-scaling: V-cycle per level")
    ap.add_argument("--grids", nargs="+", help="with --mg-scaling: grids instead of the default")
    ap.add_argument("--repeat", type=int, help="with --mg-scaling: timed steps per grid")
    ap.add_argument("--mg-case", metavar="GRID", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.mg_case:
        shape = tuple(int(v) for v in args.mg_case.split("x"))
        out = mg_scaling_case(shape, args.threads, args.repeat or 3, args.levels)
        print(json.dumps(out))
        return 0
    if args.mg_scaling:
        return mg_scaling(args)
    if args.loop2d:
        print("| grid | dofs | backend | first solve s | wall s/solve | CPU s/solve | CG its |")
        print("|---|---|---|---|---|---|---|")
        for g in LOOP_2D:
            shape = tuple(int(v) for v in g.split("x"))
            for r in design_loop_2d(shape, args.threads):
                its = "—" if r["iterations"][0] is None else ", ".join(map(str, r["iterations"]))
                print(
                    f"| {r['grid']} | {r['dofs']:,} | {r['backend']} | {r['first']:.2f} | "
                    f"{r['wall']:.2f} | {r['cpu']:.2f} | {its} |",
                    flush=True,
                )
        return 0
    if args.case:
        shape = tuple(int(v) for v in args.case[0].split("x"))
        print(json.dumps(run_case(shape, args.case[1], args.threads)))
        return 0
    rows = []
    print("## Size sweep (backend 'auto')\n", flush=True)
    print(HEADER, flush=True)
    for shape in (FULL_2D + FULL_3D) if args.full else (DEFAULT_2D + DEFAULT_3D):
        backend = _auto(shape)
        rows.append(subprocess_case(shape, backend, args.threads, args.timeout))
        print(fmt(rows[-1]), flush=True)
    if args.compare:
        print("\n## CPU backends\n", flush=True)
        print(HEADER, flush=True)
        for shape in COMPARE_FULL if args.full else COMPARE:
            dofs = _dofs(shape)
            for backend in BACKENDS:
                if backend == "splu" and dofs > SPLU_MAX_DOFS:
                    continue
                rows.append(subprocess_case(shape, backend, args.threads, args.timeout))
                print(fmt(rows[-1]), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


def _dofs(shape: str) -> int:
    n = [int(v) + 1 for v in shape.split("x")]
    out = len(n)
    for v in n:
        out *= v
    return out


def _auto(shape: str) -> str:
    """What ``backend="auto"`` picks for this grid (the benchmark names it explicitly)."""
    sys.path.insert(0, str(ROOT))
    from torchfem.linalg.backends import default_backend

    d = len(shape.split("x"))
    return default_backend(_dofs(shape), dim=d, device="cpu", structured=True)


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "2")
    sys.exit(main())
