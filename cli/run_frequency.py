"""``torchfem run frequency``: tune a metallophone bar's or a bell's natural frequencies
(Musialski et al. 2016)."""

from __future__ import annotations

from .method import DesignCommand

#: Short option names kept beside the generated ones (``--harmonics`` for ``--n-harmonics`` …).
ALIASES = (
    ("--harmonics", "n_harmonics"),
    ("--around", "n_around"),
    ("--rings", "n_profile"),
    ("--youngs-modulus", "E"),
    ("--poisson-ratio", "nu"),
)


def full_option(parser) -> None:
    """``--full``: the same as ``--no-subspace`` (optimize all parameters at once)."""
    parser.add_argument(
        "--full", dest="subspace", action="store_false", default=None,
        help="same as --no-subspace: optimize all parameters",
    )  # fmt: skip


def _options(parser) -> None:
    full_option(parser)
    parser.add_argument(
        "--lock",
        action="append",
        metavar="I,J",
        help="lock counted modes I and I+1 to one tone (repeatable; default: every pair of "
        "neighbouring equal targets)",
    )


def _lock(args) -> dict:
    """``--lock i,j`` (repeatable) as the problem's lock pairs."""
    from torchfem.errors import TorchFEMError

    if not args.lock:
        return {}
    pairs = []
    for text in args.lock:
        try:
            i, j = (int(v) for v in text.split(","))
        except ValueError:
            raise TorchFEMError(f"--lock must be two mode indices i,j, got {text!r}") from None
        pairs.append([i, j])
    return {"lock": pairs}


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
    aliases=ALIASES,
    options=_options,
    changes=_lock,
)
