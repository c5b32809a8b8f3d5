"""``torchfem run material``: per-element Young's moduli from force–displacement pairs (L0/L2)."""

from __future__ import annotations

from .output import emit


def register(sub):
    p = sub.add_parser(
        "material",
        help="material design from force-displacement pairs (L0 or L2 regularization)",
        description="Find per-element Young's moduli of a hex mesh so that the simulated "
        "displacements match the targets (Li & Zheng 2022). Give --config FILE.toml or a built-in "
        "--problem.",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--config", help="problem TOML file (see docs/material.md)")
    src.add_argument("--problem", choices=("bar", "figure"), help="a built-in problem")
    p.add_argument(
        "--extra-sets",
        type=int,
        default=0,
        choices=(0, 1, 2),
        help="built-in problems: extra observed vertex sets with zero force (paper Fig. 2)",
    )
    p.add_argument(
        "--height", type=int, default=80, help="figure: height in cells (80: ~12k hexes)"
    )
    p.add_argument("--regularization", choices=("l0", "l2"), help="override the problem's")
    p.add_argument("--mu", type=float, help="override the regularization weight mu")
    p.add_argument("--r-p", type=float, dest="r_p", help="override the ADMM penalty r_p")
    p.add_argument(
        "--weights",
        choices=("mean", "sum"),
        help="mu and r_p per observed component and adjacent pair (mean) or the paper's sums",
    )
    p.add_argument("--max-iterations", type=int, default=300, help="ADMM iterations (L0)")
    p.add_argument("--inner-iterations", type=int, default=30, help="L-BFGS-B steps per E-step")
    p.add_argument("--palette", type=float, nargs="+", help="printable moduli (Pa) to snap to")
    p.add_argument("--stl", action="store_true", help="also write one STL per material region")
    p.add_argument("--out", required=True, help="result directory")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    from designs.material import Settings, bar_problem, figure_problem, load_problem, write_result
    from designs.material import run as solve

    overrides = {
        k: getattr(args, k)
        for k in ("regularization", "mu", "r_p", "weights")
        if getattr(args, k) is not None
    }
    if args.config:
        problem = load_problem(args.config, **overrides)
    elif args.problem == "bar":
        problem = bar_problem(args.extra_sets, **overrides)
    else:
        problem = figure_problem(args.height, extra_sets=args.extra_sets, **overrides)
    settings = Settings(
        max_iterations=args.max_iterations,
        inner_iterations=args.inner_iterations,
        palette=tuple(args.palette) if args.palette else None,
    )
    result = solve(problem, settings)
    out = write_result(args.out, result, stl=args.stl)
    s = result.summary()
    report = {
        "eps_u": s["eps_u"],
        "eps_E": s["eps_E"],
        "n_regions": s["n_regions"],
        "iterations": s["iterations"],
        "time_s": s["time_s"],
        "n_values": s["n_values"],
        "evaluations": s["evaluations"],
        "factorizations": s["factorizations"],
        "cg_iterations": s["cg_iterations"],
        "converged": s["converged"],
        "out": str(out),
    }
    if "eps_u_snapped" in s:
        report["eps_u_snapped"] = s["eps_u_snapped"]
    emit(report, args.json, title=f"torchfem run material: {problem.name}")
    return 0
