"""``torchfem run compliance``: classic minimum-compliance topology optimization (SIMP)."""

from __future__ import annotations

from .output import emit


def register(sub):
    p = sub.add_parser(
        "compliance",
        help="minimum-compliance topology optimization (MBB, cantilever, L-bracket, bridge)",
        description="Optimize densities for minimum compliance under a volume bound (SIMP, "
        "density or sensitivity filter, OC / MMA / GCMMA). Start from a built-in --problem or "
        "--config FILE.toml; options given here override the problem's values.",
    )
    p.add_argument("--problem", default="mbb", help="mbb, cantilever, lbracket or bridge")
    p.add_argument("--config", help="problem TOML file (see docs/compliance.md)")
    p.add_argument("--nelx", type=int, help="cells along x")
    p.add_argument("--nely", type=int, help="cells along y")
    p.add_argument("--nelz", type=int, help="cells along z (3D)")
    p.add_argument("--volfrac", type=float, help="volume fraction bound")
    p.add_argument("--penal", type=float, help="SIMP penalization")
    p.add_argument("--rmin", type=float, help="filter radius (cells)")
    p.add_argument("--filter", choices=("sensitivity", "density", "none"))
    p.add_argument("--optimizer", choices=("oc", "mma", "gcmma"))
    p.add_argument("--max-iter", type=int, dest="max_iter", help="iteration cap")
    p.add_argument("--move", type=float, help="move limit")
    p.add_argument("--checkpoint-every", type=int, default=10, help="0 disables checkpoints")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    p.add_argument("--device", default=None, help="torch device, e.g. cuda")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--out", required=True, help="result directory")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def problem_from_args(args):
    """The problem the arguments describe (built-in or TOML, then overrides)."""
    from designs.compliance import Problem, builtin

    size = {k: getattr(args, k) for k in ("nelx", "nely", "nelz") if getattr(args, k) is not None}
    if args.config:
        problem = Problem.from_toml(args.config)
        if size:
            from torchfem.errors import TorchFEMError

            raise TorchFEMError("--nelx/--nely/--nelz do not apply to --config (set shape there)")
    else:
        problem = builtin(args.problem, **size)
    keys = ("volfrac", "penal", "rmin", "filter", "optimizer", "max_iter", "move")
    overrides = {k: getattr(args, k) for k in keys if getattr(args, k) is not None}
    return problem.replace(**overrides) if overrides else problem


def run(args) -> int:
    from designs.compliance import run as optimize

    problem = problem_from_args(args)
    result = optimize(
        problem,
        out=args.out,
        progress=not args.no_progress,
        checkpoint_every=max(0, args.checkpoint_every),
        resume=args.resume,
        device=args.device,
    )
    report = {
        "problem": problem.name,
        "shape": problem.shape,
        "iterations": result.summary["iterations"],
        "converged": result.summary["converged"],
        "compliance": result.summary["compliance"],
        "volume_fraction": result.summary["volume_fraction"],
        "history": result.history["compliance"],
        "time_s": result.timings["total_s"],
        "out": str(result.path),
    }
    emit(report, args.json, title=f"torchfem run compliance: {problem.name}")
    return 0
