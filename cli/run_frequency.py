"""``torchfem run frequency``: tune a metallophone bar's or a bell's natural frequencies
(paper 002)."""

from __future__ import annotations

from .output import emit

#: Bar defaults (aluminium plate, A4 with marimba overtones) and bell defaults (bronze, D6 and
#: F♯7 as locked pairs); the CLI fills what the user leaves out from these.
BAR_TARGETS = "440,1760,4400"
BELL_TARGETS = "1174.66,1174.66,2959.96,2959.96"


def _floats(text: str, what: str = "--targets", unit: str = "Hz") -> tuple[float, ...]:
    from torchfem.errors import TorchFEMError

    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise TorchFEMError(
            f"{what} must be comma-separated numbers in {unit}, got {text!r}"
        ) from None


def _locks(items: list[str]) -> tuple[tuple[int, int], ...]:
    from torchfem.errors import TorchFEMError

    out = []
    for s in items:
        try:
            i, j = (int(v) for v in s.split(","))
        except ValueError:
            raise TorchFEMError(f"--lock must be two mode indices i,j, got {s!r}") from None
        out.append((i, j))
    return tuple(out)


def register(sub):
    p = sub.add_parser(
        "frequency",
        help="tune a bar's or a bell's natural frequencies (pitch and overtones)",
        description="Shape a bar cut from aluminium plate (by its thickness, or its outline with "
        "a cage) so its first vertical bending modes (or all modes) sound the target "
        "frequencies, or tune a bronze handbell by its wall thickness with degenerate mode "
        "pairs locked to one tone (Musialski et al. 2016). Writes the result directory, "
        "bar.stl or bell.stl, spectrum.json, spectrum.png and sound.wav.",
    )
    p.add_argument(
        "--shape",
        default="bar",
        help="bar, fish, star, an outline file (.csv/.txt x y rows, .svg), or bell",
    )
    p.add_argument(
        "--targets",
        help=f"target frequencies in Hz (default {BAR_TARGETS} for bars; {BELL_TARGETS} for "
        "the bell: a locked pair repeats its value)",
    )
    p.add_argument(
        "--modes",
        choices=("vertical", "all"),
        help="modes that count (default: vertical for bar, all otherwise; a bell counts all)",
    )
    p.add_argument(
        "--param",
        choices=("thickness", "cage"),
        default="thickness",
        help="bars: thickness field from harmonics (outline kept) or a deformation cage "
        "(constant thickness, outline moves)",
    )
    p.add_argument("--harmonics", type=int, default=16, help="design parameters (harmonics)")
    p.add_argument("--cage-points", type=int, default=9, help="control points of the cage")
    p.add_argument("--mesh-size", type=float, default=0.01, help="bars: triangle edge (m)")
    p.add_argument("--length", type=float, default=0.24, help="bar / outline length (m)")
    p.add_argument("--width", type=float, default=0.04, help="bar width (m)")
    p.add_argument(
        "--thickness",
        type=float,
        help="initial thickness, or the bell's wall (m; default 0.01 bars, 0.003 bell)",
    )
    p.add_argument(
        "--bounds",
        help="thickness (wall) bounds lo,hi in m (default 0.0015,0.014 bars; 0.001,0.008 bell)",
    )
    p.add_argument("--outline-scale", type=float, default=1.0, help="outline file units to m")
    p.add_argument("--height", type=float, default=0.08, help="bell: height (m)")
    p.add_argument("--mouth-radius", type=float, default=0.05, help="bell: mouth radius (m)")
    p.add_argument(
        "--around", type=int, default=24, help="bell: vertices per ring (symmetry order)"
    )
    p.add_argument("--rings", type=int, default=8, help="bell: rings from crown to mouth")
    p.add_argument("--youngs-modulus", type=float, help="E in Pa (default aluminium / bronze)")
    p.add_argument("--poisson-ratio", type=float, help="ν (default aluminium / bronze)")
    p.add_argument("--density", type=float, help="ρ in kg/m³ (default aluminium / bronze)")
    p.add_argument(
        "--lock",
        action="append",
        default=[],
        help="i,j: lock counted modes i and j (neighbours) to one frequency (repeatable; for "
        "the bell, neighbouring equal targets are locked when no --lock is given)",
    )
    p.add_argument("--method", choices=("lm", "qn"), default="lm", help="local optimizer")
    p.add_argument("--full", action="store_true", help="optimize in the full space (no subspace)")
    p.add_argument("--max-evals", type=int, default=200, help="evaluation budget")
    p.add_argument("--no-sound", action="store_true", help="skip sound.wav and the plot")
    p.add_argument("--out", required=True, help="result directory")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _material(args, defaults: dict) -> dict:
    from torchfem.errors import TorchFEMError

    out = {
        "E": defaults["E"] if args.youngs_modulus is None else args.youngs_modulus,
        "nu": defaults["nu"] if args.poisson_ratio is None else args.poisson_ratio,
        "density": defaults["density"] if args.density is None else args.density,
    }
    if not (out["E"] > 0 and out["density"] > 0 and -1 < out["nu"] < 0.5):
        raise TorchFEMError(
            f"the material needs E > 0, ρ > 0 and −1 < ν < 0.5, got E={out['E']:g}, "
            f"ν={out['nu']:g}, ρ={out['density']:g}"
        )
    return out


def _bell_problem(args):
    from designs.frequency.bell import BRONZE, BellProblem
    from torchfem.errors import TorchFEMError

    if args.param != "thickness" or args.modes == "vertical":
        raise TorchFEMError(
            "the bell is tuned by its wall thickness with all modes counted: drop --param cage "
            "and --modes vertical"
        )
    targets = _floats(args.targets or BELL_TARGETS)
    lock = _locks(args.lock)
    if not args.lock:  # a round bell's modes come in pairs: lock neighbouring equal targets
        lock = tuple((i, i + 1) for i in range(len(targets) - 1) if targets[i] == targets[i + 1])
    bounds = (0.001, 0.008) if args.bounds is None else _floats(args.bounds, "--bounds", "m")
    if len(bounds) != 2:
        raise TorchFEMError(f"--bounds must be two values lo,hi in m, got {args.bounds!r}")
    return BellProblem(
        targets=targets,
        lock=lock,
        **_material(args, BRONZE),
        height=args.height,
        mouth_radius=args.mouth_radius,
        n_around=args.around,
        n_profile=args.rings,
        wall=0.003 if args.thickness is None else args.thickness,
        bounds=bounds,
        n_harmonics=args.harmonics,
        method=args.method,
        subspace=not args.full,
        max_evals=args.max_evals,
    )


def _bar_problem(args):
    from designs.frequency import ALUMINIUM, FrequencyProblem

    modes = args.modes or ("vertical" if args.shape == "bar" else "all")
    bounds = (0.0015, 0.014) if args.bounds is None else _floats(args.bounds, "--bounds", "m")
    return FrequencyProblem(
        shape=args.shape,
        targets=_floats(args.targets or BAR_TARGETS),
        modes=modes,
        **_material(args, ALUMINIUM),
        n_harmonics=args.harmonics,
        param=args.param,
        cage_points=args.cage_points,
        mesh_size=args.mesh_size,
        length=args.length,
        width=args.width,
        thickness=0.01 if args.thickness is None else args.thickness,
        bounds=bounds,
        outline_scale=args.outline_scale,
        lock=_locks(args.lock),
        method=args.method,
        subspace=not args.full,
        max_evals=args.max_evals,
    )


def run(args) -> int:
    from pathlib import Path

    from designs.frequency import write_outputs
    from designs.frequency.io import save

    bell = args.shape == "bell"
    if bell:
        from designs.frequency import run_bell as solve

        problem = _bell_problem(args)
    else:
        from designs.frequency import run as solve

        problem = _bar_problem(args)
    result = solve(problem)
    out = save(args.out, result)
    stl = _write_stl(Path(out) / ("bell.stl" if bell else "bar.stl"), result)
    files = {"result": str(out), "stl": str(stl)}
    if not args.no_sound:
        files.update(write_outputs(out, result, duration=3.0 if bell else 2.0))
    s = result.summary()
    report = {
        k: s[k]
        for k in (
            "targets_hz",
            "achieved_hz",
            "rel_errors",
            "max_rel_error",
            "converged",
            "reason",
            "iterations",
            "outer_iterations",
            "n_full_evaluations",
            "n_subspace_evaluations",
            "time_s",
            "mass_kg",
        )
    }
    report.update(
        {
            "shape": args.shape,
            "modes": problem.modes,
            "param": "wall" if bell else args.param,
            "lock": [list(p) for p in problem.lock],
            "n_params": result.bar.n_params,
            "files": files,
        }
    )
    if problem.lock:  # the split of each locked pair, Hz (0 when it sounds one tone)
        a = result.achieved
        report["locked_splits_hz"] = [float(a[j] - a[i]) for i, j in problem.lock]
    emit(report, args.json, title=f"torchfem run frequency: {args.shape}")
    return 0


def _write_stl(path, result):
    """The closed surface as STL in millimetres (through fabrication's writer)."""
    import trimesh

    from fabrication.exporters import export

    V, F = result.bar.surface(result.alpha)
    export(trimesh.Trimesh(V * 1000.0, F, process=False), path)
    return path
