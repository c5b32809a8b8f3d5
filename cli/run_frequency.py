"""``torchfem run frequency``: tune a metallophone bar's natural frequencies (paper 002)."""

from __future__ import annotations

from .output import emit


def _floats(text: str) -> tuple[float, ...]:
    from torchfem.errors import TorchFEMError

    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise TorchFEMError(
            f"--targets must be comma-separated numbers in Hz, got {text!r}"
        ) from None


def register(sub):
    p = sub.add_parser(
        "frequency",
        help="tune a bar's natural frequencies (pitch and overtones) by its thickness",
        description="Shape a bar cut from aluminium plate so its first vertical bending modes "
        "(or all modes) sound the target frequencies (Musialski et al. 2016). Writes the result "
        "directory, bar.stl, spectrum.json, spectrum.png and sound.wav.",
    )
    p.add_argument(
        "--shape",
        default="bar",
        help="bar, fish, star, or an outline file (.csv/.txt x y rows, .svg)",
    )
    p.add_argument("--targets", default="440,1760,4400", help="target frequencies in Hz")
    p.add_argument(
        "--modes",
        choices=("vertical", "all"),
        help="modes that count (default: vertical for bar, all otherwise)",
    )
    p.add_argument(
        "--param",
        choices=("thickness", "cage"),
        default="thickness",
        help="thickness field from harmonics (outline kept) or a deformation cage (constant "
        "thickness, outline moves)",
    )
    p.add_argument("--harmonics", type=int, default=16, help="design parameters (harmonics)")
    p.add_argument("--cage-points", type=int, default=9, help="control points of the cage")
    p.add_argument("--mesh-size", type=float, default=0.01, help="triangle edge (m)")
    p.add_argument("--length", type=float, default=0.24, help="bar / outline length (m)")
    p.add_argument("--width", type=float, default=0.04, help="bar width (m)")
    p.add_argument("--thickness", type=float, default=0.01, help="initial thickness (m)")
    p.add_argument("--bounds", default="0.0015,0.014", help="thickness bounds t_min,t_max (m)")
    p.add_argument("--outline-scale", type=float, default=1.0, help="outline file units to m")
    p.add_argument(
        "--lock",
        action="append",
        default=[],
        help="i,j: lock counted modes i and j (neighbours) to one frequency",
    )
    p.add_argument("--method", choices=("lm", "qn"), default="lm", help="local optimizer")
    p.add_argument("--full", action="store_true", help="optimize in the full space (no subspace)")
    p.add_argument("--max-evals", type=int, default=200, help="evaluation budget")
    p.add_argument("--no-sound", action="store_true", help="skip sound.wav and the plot")
    p.add_argument("--out", required=True, help="result directory")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from designs.frequency import FrequencyProblem, write_outputs
    from designs.frequency import run as solve
    from designs.frequency.io import save

    lock = tuple(tuple(int(v) for v in s.split(",")) for s in args.lock)
    modes = args.modes or ("vertical" if args.shape == "bar" else "all")
    problem = FrequencyProblem(
        shape=args.shape,
        targets=_floats(args.targets),
        modes=modes,
        n_harmonics=args.harmonics,
        param=args.param,
        cage_points=args.cage_points,
        mesh_size=args.mesh_size,
        length=args.length,
        width=args.width,
        thickness=args.thickness,
        bounds=_floats(args.bounds),
        outline_scale=args.outline_scale,
        lock=lock,
        method=args.method,
        subspace=not args.full,
        max_evals=args.max_evals,
    )
    result = solve(problem)
    out = save(args.out, result)
    files = {"result": str(out), "stl": str(_write_stl(Path(out) / "bar.stl", result))}
    if not args.no_sound:
        files.update(write_outputs(out, result))
    s = result.summary()
    report = {
        k: s[k]
        for k in (
            "targets_hz",
            "achieved_hz",
            "rel_errors",
            "max_rel_error",
            "converged",
            "iterations",
            "outer_iterations",
            "n_full_evaluations",
            "n_subspace_evaluations",
            "time_s",
        )
    }
    report.update(
        {"modes": modes, "param": args.param, "n_params": result.bar.n_params, "files": files}
    )
    emit(report, args.json, title=f"torchfem run frequency: {args.shape}")
    return 0


def _write_stl(path, result):
    """The bar's closed surface as STL in millimetres (through fabrication's writer)."""
    import trimesh

    from fabrication.exporters import export

    V, F = result.bar.surface(result.alpha)
    export(trimesh.Trimesh(V * 1000.0, F, process=False), path)
    return path
