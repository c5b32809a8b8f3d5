"""``torchfem run frequency``: tune a metallophone bar's or a bell's natural frequencies
(Musialski et al. 2016)."""

from __future__ import annotations

from .method import DesignCommand

#: Short option names kept beside the generated ones (``--harmonics`` for ``--n-harmonics`` …).
ALIASES = {
    "--harmonics": "n_harmonics",
    "--around": "n_around",
    "--rings": "n_profile",
    "--youngs-modulus": "E",
    "--poisson-ratio": "nu",
}


def add_short_options(parser, problem_class, aliases: dict) -> None:
    """The ``aliases`` (option -> field of ``problem_class``) with the field's own parsing, and
    ``--full`` for ``--no-subspace``."""
    from .options import cli_fields, option_name

    specs = cli_fields(problem_class)
    group = parser.add_argument_group("short names")
    for alias, name in aliases.items():
        help_ = f"same as {option_name(name)}"
        group.add_argument(alias, dest=name, default=None, help=help_, **specs[name])
    group.add_argument(
        "--full", dest="subspace", action="store_false", default=None,
        help="same as --no-subspace: optimize all parameters",
    )  # fmt: skip


def _options(parser) -> None:
    from designs.frequency import Problem

    add_short_options(parser, Problem, ALIASES)
    parser.add_argument(
        "--lock",
        action="append",
        metavar="I,J",
        help="lock counted modes I and I+1 to one tone (repeatable; default: every pair of "
        "neighbouring equal targets)",
    )


def _adjust(args, problem):
    """``--lock i,j`` (repeatable) as the problem's lock pairs. The other field options are
    applied with them (the command applies them again after this hook): locked pairs are checked
    against the targets, which may come from ``--targets``."""
    from designs.frequency import Problem
    from torchfem.errors import TorchFEMError

    from .options import cli_fields, given

    if not args.lock:
        return problem
    pairs = []
    for text in args.lock:
        try:
            i, j = (int(v) for v in text.split(","))
        except ValueError:
            raise TorchFEMError(f"--lock must be two mode indices i,j, got {text!r}") from None
        pairs.append([i, j])
    return problem.replace(lock=pairs, **given(args, cli_fields(Problem, ("lock",))))


COMMAND = DesignCommand(
    name="frequency",
    module="designs.frequency",
    help="tune a bar's or a bell's natural frequencies (pitch and overtones)",
    description="Shape a bar cut from aluminium plate (by its thickness, or its outline with a "
    "cage) so its first vertical bending modes (or all modes) sound the target frequencies, "
    "or tune a bronze handbell (--shape bell) by its wall thickness with degenerate mode pairs "
    "locked to one tone (Musialski et al. 2016). Start from --config FILE.toml (see "
    "docs/frequency.md) or the options below. Writes the result directory, bar.stl or "
    "bell.stl, spectrum.json, spectrum.png and sound.wav.",
    skip=("lock",),
    options=_options,
    adjust=_adjust,
)
