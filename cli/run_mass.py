"""``torchfem run mass``: hollow a closed surface to stand, float or spin (paper 002, §6.2)."""

from __future__ import annotations

from .output import emit


def register(sub):
    p = sub.add_parser(
        "mass",
        help="hollow a shape so it stands, floats upright or spins (mass properties)",
        description="Optimize the wall thickness of a hollowed closed surface (offset-surface "
        "model, manifold harmonics) for static stability, buoyancy or spinning (Musialski et "
        "al. 2016, Spin-It). Writes the result directory and shape.stl.",
    )
    p.add_argument("--objective", choices=("stand", "float", "spin"), required=True)
    p.add_argument(
        "--shape",
        required=True,
        help="a closed surface file (STL, OBJ, PLY, …) or built-in: leaning, egg",
    )
    p.add_argument("--harmonics", type=int, default=72, help="design parameters (harmonics)")
    p.add_argument("--min-wall", type=float, help="smallest wall (model units; default 1%%)")
    p.add_argument("--density", type=float, default=1240.0, help="material density (kg/m³)")
    p.add_argument("--fluid-density", type=float, default=1000.0, help="fluid density (kg/m³)")
    p.add_argument(
        "--margin",
        type=float,
        default=2.0,
        help="float: centre of buoyancy above the centre of mass by (model units)",
    )
    p.add_argument("--full", action="store_true", help="optimize in the full space (no subspace)")
    p.add_argument("--max-evals", type=int, default=300, help="evaluation budget")
    p.add_argument("--out", required=True, help="result directory")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    import trimesh

    from designs.mass import MassProblem, egg, leaning_shape
    from designs.mass import run as solve
    from designs.mass.io import save
    from fabrication.exporters import export

    builtin = {"leaning": leaning_shape, "egg": egg}
    shape = builtin[args.shape]() if args.shape in builtin else args.shape
    problem = MassProblem(
        objective=args.objective,
        n_harmonics=args.harmonics,
        min_wall=args.min_wall,
        density=args.density,
        fluid_density=args.fluid_density,
        margin=args.margin,
        subspace=not args.full,
        max_evals=args.max_evals,
    )
    result = solve(problem, shape)
    out = save(args.out, result)
    V, F = result.surfaces()
    stl = Path(out) / "shape.stl"
    export(trimesh.Trimesh(V, F, process=False), stl)
    s = result.summary()
    report = {k: v for k, v in s.items() if k != "initial"}
    report["initial_properties"] = s["initial"]["properties"]
    report["achieved_properties"] = result.properties.tolist()
    report["files"] = {"result": str(out), "stl": str(stl)}
    emit(report, args.json, title=f"torchfem run mass: {args.objective}")
    return 0
