"""``torchfem run strength``: the least mass of a hollowed closed surface whose von Mises stress
stays below yield under a load (Musialski et al. 2016, §6.3)."""

from __future__ import annotations

from .method import DesignCommand
from .run_frequency import full_option


def _options(parser) -> None:
    full_option(parser)
    parser.add_argument(
        "--shape",
        help="the closed surface: a file (STL, OBJ, PLY, …) or built-in: egg, tube (default: egg)",
    )


def _shape(args) -> dict:
    return {} if args.shape is None else {"shape": args.shape}


COMMAND = DesignCommand(
    name="strength",
    module="designs.strength",
    help="hollow a shape for the least mass that stays below yield under a load (strength)",
    description="Optimize the wall thickness of a hollowed closed surface (offset-surface "
    "model, manifold harmonics, one layer of quadratic wedges) for the least mass whose "
    "J2 = sigma_vm^2/3 stays below (1 - epsilon) kappa^2 at every node under a load spread "
    "around a point (or over a box) with the vertices near the bottom (or in a box) clamped "
    "(Musialski et al. 2016, §6.3). Lengths in model units (--unit metres each, mm by "
    "default), forces in N, stresses in Pa. Start from --config FILE.toml (see "
    "docs/strength.md) or the options below. Writes the result directory, shape.stl and "
    "stress.png.",
    skip=("shape",),
    aliases=(
        ("--harmonics", "n_harmonics"),
        ("--youngs-modulus", "E"),
        ("--poisson-ratio", "nu"),
    ),  # fmt: skip
    options=_options,
    changes=_shape,
)
