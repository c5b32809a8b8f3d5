"""``torchfem run appearance``: structure and appearance optimization by exemplar (paper 001)."""

from __future__ import annotations

import sys

from .output import emit


def register(sub):
    p = sub.add_parser(
        "appearance",
        help="a rigid shape that resembles an exemplar pattern (C <= alpha * C_opt)",
        description="Minimize the appearance energy of an exemplar under C <= alpha * C_opt and "
        "volume bounds (Martinez et al. 2015). Writes a result directory with panel.png, "
        "shape.svg and shape.dxf.",
    )
    p.add_argument(
        "--problem",
        default="bridge",
        help="bridge, bridge_symmetric, shelf, phone_stand or arch_selfweight",
    )
    p.add_argument("--config", help="problem TOML file (keys of AppearanceProblem)")
    p.add_argument(
        "--exemplar", default="cells", help="cells, grid, sponge, web, or a PNG/JPEG path"
    )
    p.add_argument("--invert", action="store_true", help="dark exemplar pixels are solid")
    p.add_argument("--exemplar-size", type=int, default=200, help="procedural exemplar pixels")
    p.add_argument("--alpha", type=float, default=1.2, help="C_max = alpha * C_opt (>= 1)")
    p.add_argument("--vmax", type=float, help="maximum volume fraction")
    p.add_argument("--vmin", type=float, help="minimum volume fraction")
    p.add_argument("--nelx", type=int, help="cells along x (finest level)")
    p.add_argument("--nely", type=int, help="cells along y (finest level)")
    p.add_argument("--delta", type=int, default=7, help="neighbourhood half-size (N = 2d+1)")
    p.add_argument("--levels", type=int, default=3, help="resolution levels")
    p.add_argument(
        "--iterations", type=int, nargs="+", help="iteration caps per level (default 40 20 10)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default=None, help="torch device, e.g. cuda")
    p.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")
    p.add_argument("--out", required=True, help="result directory")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    from designs.appearance import (
        AppearanceProblem,
        AppearanceSettings,
        builtin_problem,
        make_exemplar,
        save_result,
    )
    from designs.appearance import run as optimize
    from torchfem.errors import TorchFEMError

    if args.config:
        problem = AppearanceProblem.from_toml(args.config)
    else:
        problem = builtin_problem(args.problem)
    changes = {k: getattr(args, k) for k in ("nelx", "nely", "vmax", "vmin")}
    changes = {k: v for k, v in changes.items() if v is not None}
    if changes:
        vmin = changes.get("vmin", problem.vmin)
        vmax = changes.get("vmax", problem.vmax)
        if vmin > vmax:
            raise TorchFEMError(f"--vmin ({vmin}) must not exceed --vmax ({vmax})")
        problem = problem.with_size(**changes)
    levels = args.levels
    iterations = tuple(args.iterations) if args.iterations else (40, 20, 10)[-levels:]
    copt = ((100,) * levels + (50, 25))[-levels:] if levels > 1 else (100,)
    if len(iterations) != levels:
        raise TorchFEMError(f"--iterations needs {levels} counts, got {len(iterations)}")
    settings = AppearanceSettings(
        alpha=args.alpha,
        delta=args.delta,
        levels=levels,
        iterations=iterations,
        copt_iterations=copt,
        seed=args.seed,
    )
    size = (args.exemplar_size, args.exemplar_size)
    exemplar = make_exemplar(args.exemplar, size=size, seed=args.seed, invert=args.invert)

    def progress(d):
        if not args.no_progress:
            print(
                f"level {d['level']} iter {d['iteration']:3d}  A {d['appearance']:.5g}  "
                f"C/Cmax {d['compliance_ratio']:.4f}  V {d['volume']:.4f}",
                file=sys.stderr,
            )

    result = optimize(problem, exemplar, settings, device=args.device, progress=progress)
    written = save_result(result, args.out)
    report = result.summary()
    report.update(problem=problem.name, shape=[problem.nelx, problem.nely], out=args.out)
    report["files"] = {k: v["path"] if isinstance(v, dict) else v for k, v in written.items()}
    emit(report, args.json, title=f"torchfem run appearance: {problem.name}")
    return 0
