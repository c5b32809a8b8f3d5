"""Entry point of the ``torchfem`` console script.

Each command lives in its own module exposing ``register(subparsers)``; ``torchfem run`` gathers
the design modules listed in ``RUNNERS`` the same way. Errors a user can cause end with a one-line
message on stderr and exit code 2; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = ("cli.info", "cli.verify", "cli.demo", "cli.export", "cli.render")
RUNNERS: tuple[str, ...] = (
    "cli.run_material",
    "cli.run_compliance",
    "cli.run_frequency",
    "cli.run_mass",
    "cli.run_appearance",
)


def _import_all(names):
    mods = []
    for name in names:
        try:
            mods.append(importlib.import_module(name))
        except ModuleNotFoundError as exc:
            if exc.name != name:  # a missing dependency inside an existing module is a real error
                raise
    return mods


def build_parser() -> argparse.ArgumentParser:
    from torchfem import __version__

    parser = argparse.ArgumentParser(
        prog="torchfem",
        description="Differentiable finite elements and design methods for fabrication.",
    )
    parser.add_argument("--version", action="version", version=f"torchfem {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    runners = _import_all(RUNNERS)
    if runners:
        run = sub.add_parser("run", help="run a design method and write a result directory")
        run_sub = run.add_subparsers(dest="design", required=True, metavar="PROBLEM")
        for mod in runners:
            mod.register(run_sub)
    for mod in _import_all(COMMANDS):
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from torchfem.errors import TorchFEMError

    from .output import fail

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (TorchFEMError, FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        fail(str(exc))
    except KeyboardInterrupt:
        fail("interrupted", code=130)
    return 0


if __name__ == "__main__":
    sys.exit(main())
