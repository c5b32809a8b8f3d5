"""``torchfem run mass``: hollow a closed surface to stand, float or spin (Musialski et al. 2016,
§6.2)."""

from __future__ import annotations

from .method import DesignCommand
from .run_frequency import full_option


def _options(parser) -> None:
    full_option(parser)
    parser.add_argument(
        "--shape",
        help="the closed surface: a file (STL, OBJ, PLY, …) or built-in: leaning, egg, top "
        "(default: leaning)",
    )


def _shape(args) -> dict:
    return {} if args.shape is None else {"shape": args.shape}


COMMAND = DesignCommand(
    name="mass",
    module="designs.mass",
    help="hollow a shape so it stands, floats upright or spins (mass properties)",
    description="Optimize the wall thickness of a hollowed closed surface (offset-surface "
    "model, manifold harmonics) for static stability, buoyancy or spinning (Musialski et al. "
    "2016; Bächer et al. 2014, Spin-It). Start from --config FILE.toml (see docs/mass.md) or "
    "the options below. Writes the result directory and shape.stl.",
    skip=("shape",),
    aliases=(("--harmonics", "n_harmonics"),),
    options=_options,
    changes=_shape,
)
