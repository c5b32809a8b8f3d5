"""``torchfem run mass``: hollow a closed surface to stand, float or spin (Musialski et al. 2016,
§6.2)."""

from __future__ import annotations

from .method import DesignCommand
from .run_frequency import add_short_options


def _options(parser) -> None:
    from designs.mass import Problem

    add_short_options(parser, Problem, {"--harmonics": "n_harmonics"})
    parser.add_argument(
        "--shape",
        help="the closed surface: a file (STL, OBJ, PLY, …) or built-in: leaning, egg, top "
        "(default: leaning)",
    )


def _adjust(args, problem):
    return problem if args.shape is None else problem.replace(shape=args.shape)


COMMAND = DesignCommand(
    name="mass",
    module="designs.mass",
    help="hollow a shape so it stands, floats upright or spins (mass properties)",
    description="Optimize the wall thickness of a hollowed closed surface (offset-surface "
    "model, manifold harmonics) for static stability, buoyancy or spinning (Musialski et al. "
    "2016; Bächer et al. 2014, Spin-It). Start from --config FILE.toml (see docs/mass.md) or "
    "the options below. Writes the result directory and shape.stl.",
    skip=("shape",),
    options=_options,
    adjust=_adjust,
)
