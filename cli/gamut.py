"""``torchfem gamut build|show``: microstructure databases and their property gamuts."""

from __future__ import annotations

from pathlib import Path

from .output import emit, fail

SUPPORTED = "2D cubic (square-symmetric) cells"


def register(sub):
    p = sub.add_parser(
        "gamut",
        help="build a microstructure database (the material property gamut) or plot one",
        description="Microstructure databases by the discrete-continuous sampling of Zhu et al. "
        "2017 (section 5) and the gamut of their homogenized properties.",
    )
    gsub = p.add_subparsers(dest="gamut_command", required=True, metavar="ACTION")
    b = gsub.add_parser(
        "build",
        help="sample a database of periodic microstructures and write it as .npz",
        description="Sample 2D square-symmetric voxel cells of two base materials (or one and "
        "void) towards the boundary of their property gamut [density, E, nu, G]: stochastic "
        "resampling near the boundary, then MMA inverse homogenization beyond it, cycle after "
        "cycle until the gamut stops growing.",
    )
    b.add_argument("--dim", type=int, default=2, help="spatial dimension (2)")
    b.add_argument("--symmetry", default="cubic", help="symmetry class of the cells (cubic)")
    b.add_argument(
        "--materials",
        default="void,1",
        help="soft,stiff moduli: 'void,1' or e.g. '0.001,1' (the paper's 1000x)",
    )
    b.add_argument("--nu", type=float, default=0.3, help="Poisson's ratio of both materials")
    b.add_argument("--resolution", type=int, default=16, help="voxels per cell side (even)")
    b.add_argument("--cycles", type=int, default=8, help="most sampling cycles")
    b.add_argument("--initial", type=int, default=1000, help="random cells to start from")
    b.add_argument("--samples", type=int, default=500, help="resampled cells per cycle")
    b.add_argument("--continuous", type=int, default=24,
                   help="inverse homogenizations per cycle")  # fmt: skip
    b.add_argument("--mma-steps", type=int, default=40, help="MMA steps per inverse design")
    b.add_argument("--tol", type=float, default=0.01,
                   help="stop when the gamut volume grows by less than this fraction")  # fmt: skip
    b.add_argument("--seed", type=int, default=0, help="random seed")
    b.add_argument("--out", required=True, help="database file to write (.npz)")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.set_defaults(func=run_build)
    s = gsub.add_parser(
        "show",
        help="summary of a database and its gamut plot (E against nu)",
        description="Summarize a database file (or the shipped '2d-cubic') and, with --png, "
        "write its gamut plot: Young's modulus against Poisson's ratio coloured by density.",
    )
    s.add_argument("database", metavar="DB", help="a database .npz file or '2d-cubic'")
    s.add_argument("--png", help="write the gamut plot here")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=run_show)


def _check_build(args):
    from designs.twoscale.database import parse_materials

    if args.dim != 2:
        fail(f"--dim {args.dim}: only {SUPPORTED} are sampled (use --dim 2)")
    if args.symmetry != "cubic":
        fail(f"--symmetry {args.symmetry!r}: only {SUPPORTED} are sampled (use --symmetry cubic)")
    if args.resolution < 4 or args.resolution % 2 or args.resolution > 32:
        fail(f"--resolution must be even, from 4 to 32, got {args.resolution}")
    if not -1 < args.nu < 0.5:
        fail(f"--nu: Poisson's ratio must lie in (-1, 0.5), got {args.nu}")
    for name in ("cycles", "samples", "continuous", "mma_steps"):
        if getattr(args, name) < 0:
            fail(f"--{name.replace('_', '-')} must be >= 0, got {getattr(args, name)}")
    if args.initial < 1:
        fail(f"--initial must be >= 1, got {args.initial}")
    if not args.out.endswith(".npz"):
        fail(f"--out {args.out!r}: a database is written as .npz")
    return parse_materials(args.materials)


def run_build(args) -> int:
    from torchfem.io import check_writable

    materials = _check_build(args)
    check_writable(args.out)  # before hours of sampling, not after

    from designs.twoscale.sampling import build_database

    db = build_database(
        resolution=args.resolution,
        materials=materials,
        nu=args.nu,
        initial=args.initial,
        samples=args.samples,
        continuous=args.continuous,
        mma_steps=args.mma_steps,
        cycles=args.cycles,
        tol=args.tol,
        seed=args.seed,
        progress=not args.json,
    )
    path = db.save(args.out)
    emit({**_summary(db), "out": str(path)}, args.json, title=f"database {path}")
    return 0


def _summary(db) -> dict:
    import numpy as np

    origins, counts = np.unique(db.provenance["origin"], return_counts=True)
    lo, hi = db.box
    history = db.info.get("history", [])
    return {
        "cells": len(db),
        "resolution": db.resolution,
        "symmetry": db.symmetry,
        "materials": list(db.materials),
        "nu": db.nu,
        "origins": {str(o): int(c) for o, c in zip(origins, counts, strict=True)},
        "cycles": max(len(history) - 1, 0),
        "seconds": db.info.get("seconds"),
        "lower": dict(zip(db.names, lo.tolist(), strict=True)),
        "upper": dict(zip(db.names, hi.tolist(), strict=True)),
        "volume": history[-1]["volume"] if history else None,
    }


def run_show(args) -> int:
    from designs.twoscale.database import SHIPPED, load_database

    if args.database not in SHIPPED and not Path(args.database).is_file():
        fail(f"{args.database}: no such database file (or a shipped name: {', '.join(SHIPPED)})")
    db = load_database(args.database)
    result = _summary(db)
    if args.png:
        from designs.twoscale.plots import gamut_png
        from designs.twoscale.sdf import load_gamut

        result["png"] = str(gamut_png(db, args.png, load_gamut(args.database)))
    if args.json:
        emit(result, True)
    else:
        emit(result, False, title=f"database {args.database}")
    return 0
