"""Benchmark of material design (Li & Zheng 2022): the bar with 0, 1, 2 extra vertex sets and the
~12k-hex figure with 0 and 2 extra sets, at full settings (``figure_l2``: the figure's one-set
data with L2 smoothing instead, not in the paper). Prints one table row per case: ε_u
(ours vs the paper), ε_E (eq. 16, a maximum) and the median relative error of E, regions, ADMM
iterations, fidelity evaluations, numeric factorizations, CG iterations / CG-solved systems of
the factorization reuse, time and time per factorization.

    .venv/bin/python benchmarks/bench_material.py [--cases bar0 bar1 bar2 figure] [--json]
        [--reuse auto|on|off] [--observability] [--out DIR] [--plot PNG]

``--targets fine`` fits targets from an independent solve instead of the model's own: the mesh
with every hexahedron split 2 × 2 × 2, ``--noise`` Gaussian noise of that relative level (σ per
component over the largest displacement; 0.01 = 1 %) drawn with ``--seed``; ``--mu discrepancy``
chooses μ by the discrepancy principle (misfit ≤ τ · noise, Problem.tau = 1.05) instead of the
default μ. Such rows also print ε_u against the noise-free fine targets (``eps_u_clean``), the
chosen μ and the μ search's trials. docs/reproducing.md lists the commands of its rows:

    .venv/bin/python benchmarks/bench_material.py --cases bar0 bar1 bar2 --targets fine \
        --noise 0.01 --mu discrepancy

``--observability`` instead measures how well the bar's data see each element (docs/material.md,
"Why ε_E is large"): the ε_u of the ground truth with one element's (or one cross-section's)
modulus multiplied by 1.7, i.e. a 70 % error in E there.

The paper's times are its C++ implementation on a Xeon W-2133 (Table 1).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from designs.material import (  # noqa: E402
    Settings,
    bar_problem,
    direct,
    figure_problem,
    middle_slice,
    run,
)

PAPER = {  # eps_u, time_s
    "bar0": (0.0248, 1049.0),
    "bar1": (0.0061, 1748.0),
    "bar2": (0.0053, 1179.0),
    "figure": (0.0197, 12952.8),
    "figure2": (0.0112, 26025.3),  # the paper's Fig. 4(b) has one extra set; ours has two
}
# ours only: the figure's data (one set) with L2 smoothing (μ = 2e-5, as the docs example)
EXTRA_CASES = ("figure_l2",)


def case(name: str, height: int, targets: str = "model", noise: float = 0.0, seed: int = 0):
    """The problem of a case with the default weights (μ, r_p per observed component and per
    adjacent pair, ``Problem.weights = "mean"``); the bar's targets from ``targets`` ("model" or
    "fine") with ``noise``."""
    if name.startswith("bar"):
        return bar_problem(int(name[3:]), targets=targets, noise=noise, seed=seed)
    if targets != "model" or noise:
        raise SystemExit("--targets fine and --noise are implemented for the bar cases")
    if name == "figure_l2":
        return figure_problem(height, regularization="l2", mu=2e-5)
    return figure_problem(height, extra_sets=2 if name == "figure2" else 0)


def eps_u_clean(problem, result, name: str, args) -> float:
    """ε_u of the result against the same targets without noise (the data's own ε_u for a
    noise-free run)."""
    from designs.material.fidelity import Fidelity
    from designs.material.metrics import displacement_errors

    if not args.noise:
        return result.eps_u_max
    clean = case(name, args.height, args.targets, 0.0)
    fid = Fidelity(clean)
    u = fid.displacements(result.E / clean.e_ref)
    return max(displacement_errors(fid.observed(u), fid.targets))


def observability(extra: int, factor: float = 1.7) -> dict:
    """ε_u of the bar's ground truth with one element's (or one cross-section's) E times
    ``factor``: how far that element's E can be off while the data still match to this ε_u."""
    import numpy as np

    from designs.material.fidelity import Fidelity
    from designs.material.metrics import displacement_errors

    problem = bar_problem(extra)
    fid = Fidelity(problem)
    x_true = (problem.E_true / problem.e_ref).numpy()
    section = np.arange(problem.mesh.n_cells) // 16  # 4 x 4 cells per cross-section, x first

    def eps_u(x):
        u = fid.displacements(torch.as_tensor(x))
        return max(displacement_errors(fid.observed(u), fid.targets))

    def scaled(mask):
        x = x_true.copy()
        x[mask] *= factor
        return eps_u(x)

    cells = np.array([scaled(np.arange(len(x_true)) == e) for e in range(len(x_true))])
    sections = np.array([scaled(section == s) for s in range(32)])
    paper = PAPER[f"bar{extra}"][0]
    return {
        "case": f"bar{extra}",
        "factor": factor,
        "eps_u_paper": paper,
        "cells_below_paper_eps_u": int((cells < paper).sum()),
        "cells_below_0.05%": int((cells < 5e-4).sum()),
        "n_cells": len(cells),
        "eps_u_cell_max_per_section": [float(v) for v in cells.reshape(32, 16).max(axis=1)],
        "eps_u_section": [float(v) for v in sections],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=list(PAPER), choices=[*PAPER, *EXTRA_CASES])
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
    ap.add_argument(
        "--observability",
        action="store_true",
        help="per-element sensitivity of the bar's data instead of the runs",
    )
    ap.add_argument("--targets", choices=("model", "fine"), default="model")
    ap.add_argument("--noise", type=float, default=0.0, help="relative noise level (0.01: 1 %%)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mu", default=None, help="a number, or 'discrepancy' (needs --noise)")
    ap.add_argument("--penalty-growth", type=float, default=None, help="Settings.penalty_growth")
    ap.add_argument("--out", help="also save each case's E (Pa) as OUT/<case>_E.npy")
    ap.add_argument(
        "--plot",
        metavar="PNG",
        help="also draw the middle slice of the ground truth and of each figure case's E",
    )
    args = ap.parse_args(argv)
    if args.reuse != "auto":
        direct.REUSE_ABOVE = 0 if args.reuse == "on" else sys.maxsize
    torch.set_default_dtype(torch.float64)
    warnings.simplefilter("ignore")
    if args.observability:
        rows = [observability(extra) for extra in (0, 1, 2)]
        if args.json:
            print(json.dumps(rows))
        for row in rows if not args.json else ():
            sec = row["eps_u_cell_max_per_section"]
            print(
                f"{row['case']}: one element's E x{row['factor']} keeps eps_u below the paper's "
                f"{row['eps_u_paper']:.2%} for {row['cells_below_paper_eps_u']}/{row['n_cells']} "
                f"elements, below 0.05 % for {row['cells_below_0.05%']}; largest eps_u per "
                f"cross-section (clamp -> free end): " + " ".join(f"{v:.2%}" for v in sec[::4])
            )
        return 0
    rows, figures = [], []
    for name in args.cases:
        problem = case(name, args.height, args.targets, args.noise, args.seed)
        if args.mu == "discrepancy":
            problem = problem.replace(mu_rule="discrepancy")
        elif args.mu is not None:
            problem = problem.replace(mu=float(args.mu))
        extra = {} if args.penalty_growth is None else {"penalty_growth": args.penalty_growth}
        r = run(problem, Settings(progress=False, **extra))
        h = r.history
        if problem.grid is not None:
            figures.append((name, r))
        paper_eps, paper_t = PAPER.get(name, (None, None))
        if args.out:
            Path(args.out).mkdir(parents=True, exist_ok=True)
            np.save(Path(args.out) / f"{name}_E.npy", r.E.cpu().numpy())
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
                "mu_sum": r.summary()["mu_sum"],
                "r_p_sum": r.summary()["r_p_sum"],
                "load_average": os.getloadavg()[0],
                "targets": args.targets,
                "noise": args.noise,
                "eps_u_clean": eps_u_clean(problem, r, name, args),
                "mu": h.get("mu_chosen", [problem.mu])[0],
                "misfit": h.get("misfit", [None])[0],
                "mu_trials": h.get("mu_trials"),
                "misfit_trials": h.get("misfit_trials"),
                "iterations_trials": h.get("iterations_trials"),
            }
        )
        if not args.json:
            row = rows[-1]
            print(
                f"{name:7s} cells={row['n_cells']:6d} eps_u={row['eps_u']:.4%} "
                f"(paper {'-' if paper_eps is None else f'{paper_eps:.2%}'}) "
                f"eps_E={row['eps_E']:.2%} "
                f"median={row['median_rel_E']:.1%} regions={row['n_regions']:4d} "
                f"it={row['iterations']:3d} evals={row['evaluations']:5d} "
                f"fact={row['factorizations']:5d} cg={row['cg_iterations']:5d}/"
                f"{row['cg_solves']:d} time={row['time_s']:7.1f}s "
                f"(paper {'-' if paper_t is None else f'{paper_t:g} s'}) "
                f"{row['time_per_factorization_s'] * 1e3:.0f} ms/fact "
                f"(mu, r_p summed: {row['mu_sum']:.2g}, {row['r_p_sum']:.2g}; "
                f"load {row['load_average']:.1f})",
                flush=True,
            )
            if args.targets != "model" or args.noise:
                print(
                    f"        {args.targets} targets, noise {args.noise:.2%}: eps_u against the "
                    f"noise-free targets {row['eps_u_clean']:.3%}, mu {row['mu']:.3g}"
                    + (
                        ""
                        if row["mu_trials"] is None
                        else f", misfit {row['misfit']:.3%} (level {1.05 * args.noise:.3%}); "
                        "trials mu/misfit/iterations: "
                        + ", ".join(
                            f"{m:.2g}/{f:.2%}/{i}"
                            for m, f, i in zip(
                                row["mu_trials"],
                                row["misfit_trials"],
                                row["iterations_trials"],
                                strict=True,
                            )
                        )
                    ),
                    flush=True,
                )
    if args.json:
        print(json.dumps(rows))
    if args.plot and figures:
        plot_slices(figures, args.plot)
    return 0


def plot_slices(results, path) -> None:
    """Ground truth and each result's E on the middle y-slice of the figure's grid, one panel
    each, titled with ε_u and the region count."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first = results[0][1].problem
    panels = [("ground truth", middle_slice(first, first.E_true.numpy() / 1e7))] + [
        (
            f"{name} ({r.problem.regularization.upper()}): {r.n_regions} regions,\n"
            f"ε_u = {100 * r.eps_u_max:.2g} %",
            middle_slice(r.problem, r.E.cpu().numpy() / 1e7),
        )
        for name, r in results
    ]
    fig, axes = plt.subplots(
        1, len(panels), figsize=(3.2 * len(panels), 5), constrained_layout=True, squeeze=False
    )
    for ax, (title, img) in zip(axes[0], panels, strict=True):
        im = ax.imshow(img, origin="lower", cmap="viridis", vmin=0, vmax=10)
        ax.set_title(title, fontsize=9)
        ax.set_axis_off()
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.8, label="E (1e7 Pa), middle slice")
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


if __name__ == "__main__":
    sys.exit(main())
