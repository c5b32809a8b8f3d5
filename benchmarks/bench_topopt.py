"""Time per iteration of the compliance design against the NumPy/SciPy ports of top88/top3d.

    python benchmarks/bench_topopt.py [--iterations N] [--cases mbb60 mbb300 ...] [--no-numpy]

Both codes run the same problem (MBB beam with top88's settings in 2D, top3d's cantilever in
3D, rmin = 1.5 cells, OC) for N iterations in the same process. Per-iteration time is the mean
over iterations 2..N (the first one includes one-time work: imports, symbolic analysis); total
time is the whole call (setup included). Prints a Markdown table. The NumPy ports use SciPy's
SuperLU (``spsolve``), as a straight port would; ``--numpy-max-dofs`` skips them where SuperLU
would take too long or run out of memory.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from top3d_numpy import top3d  # noqa: E402
from top88_numpy import top88  # noqa: E402

from designs.compliance import Settings, cantilever, mbb, run  # noqa: E402

CASES = {
    "mbb60": (60, 20),
    "mbb300": (300, 100),
    "mbb1200": (1200, 400),
    "cant60": (60, 20, 10),
    "cant120": (120, 40, 20),
}


def dofs(shape):
    return len(shape) * int(np.prod([n + 1 for n in shape]))


def time_ours(shape, iterations, device):
    stamps = []
    problem = mbb(*shape) if len(shape) == 2 else cantilever(*shape)
    t0 = time.perf_counter()
    run(
        problem.replace(max_iter=iterations),
        Settings(progress=False, plot=False),
        device=device,
        callback=lambda it, x, info: stamps.append(time.perf_counter()),
    )
    total = time.perf_counter() - t0
    return float(np.mean(np.diff(stamps))) if len(stamps) > 1 else total, total


def time_numpy(shape, iterations):
    times = []
    t0 = time.perf_counter()
    if len(shape) == 2:
        top88(*shape, 0.5, 3.0, 1.5, 1, max_iter=iterations, timings=times)
    else:
        top3d(*shape, 0.3, 3.0, 1.5, maxloop=iterations, timings=times)
    total = time.perf_counter() - t0
    return float(np.mean(times[1:])) if len(times) > 1 else total, total


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--no-numpy", action="store_true", help="time only torchfem")
    ap.add_argument("--numpy-max-dofs", type=int, default=1_000_000)
    ap.add_argument("--device", default=None)
    args = ap.parse_args(argv)
    rows = []
    print(
        "| case | cells | dofs | torchfem s/it | NumPy s/it | speed-up | torchfem total s | "
        "NumPy total s |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for name in args.cases:
        shape = CASES[name]
        cells = int(np.prod(shape))
        ours_it, ours_total = time_ours(shape, args.iterations, args.device)
        if args.no_numpy or dofs(shape) > args.numpy_max_dofs:
            np_it = np_total = float("nan")
        else:
            np_it, np_total = time_numpy(shape, args.iterations)
        rows.append((name, cells, ours_it))
        label = "MBB " if len(shape) == 2 else "cantilever "
        print(
            f"| {label}{'x'.join(map(str, shape))} | {cells} | {dofs(shape)} | {ours_it:.3f} | "
            f"{np_it:.3f} | {np_it / ours_it:.1f}x | {ours_total:.1f} | {np_total:.1f} |",
            flush=True,
        )
    for dim in (2, 3):
        sel = [r for r in rows if len(CASES[r[0]]) == dim]
        if len(sel) > 1:
            slope = np.polyfit(np.log([r[1] for r in sel]), np.log([r[2] for r in sel]), 1)[0]
            print(f"\n{dim}D: time per iteration grows like cells^{slope:.2f}")


if __name__ == "__main__":
    main()
