"""Entry point of the ``torchfem`` console script.

Each command lives in its own module exposing ``register(subparsers)``; ``torchfem run`` gathers
the design commands listed in ``RUNNERS`` (each a :class:`~cli.method.DesignCommand`). Only the
design that is run (or whose ``--help`` is asked for) is imported, so a call pays for one method.
Errors a user can cause end with a one-line message on stderr and exit code 2; anything else is a
bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings

COMMANDS = (
    "cli.info",
    "cli.verify",
    "cli.demo",
    "cli.export",
    "cli.render",
    "cli.homogenize",
    "cli.gamut",
)
RUNNERS: tuple[str, ...] = (
    "cli.run_material",
    "cli.run_compliance",
    "cli.run_frequency",
    "cli.run_mass",
    "cli.run_appearance",
    "cli.run_stress",
    "cli.run_strength",
    "cli.run_twoscale",
    "cli.run_shape_edit",
)


class Parser(argparse.ArgumentParser):
    """An argument parser whose mistakes end in one line on stderr (exit 2), not the usage."""

    def error(self, message):
        from .output import fail

        fail(f"{self.prog}: {message} (see --help)")


def _import_all(names):
    mods = []
    for name in names:
        try:
            mods.append(importlib.import_module(name))
        except ModuleNotFoundError as exc:
            if exc.name != name:  # a missing dependency inside an existing module is a real error
                raise
    return mods


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The whole command tree; the options of ``run METHOD`` only for the method in ``argv``
    (all of them when ``argv`` is None)."""
    from torchfem import __version__

    parser = Parser(
        prog="torchfem",
        description="Differentiable finite elements and design methods for fabrication.",
    )
    parser.add_argument("--version", action="version", version=f"torchfem {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    wanted = None
    if argv is not None:
        words = [a for a in argv if not a.startswith("-")]
        wanted = words[1] if len(words) > 1 and words[0] == "run" else ""
    runners = _import_all(RUNNERS)
    if runners:
        run = sub.add_parser("run", help="run a design method and write a result directory")
        run_sub = run.add_subparsers(dest="design", required=True, metavar="PROBLEM")
        for mod in runners:
            command = getattr(mod, "COMMAND", None)
            if command is None:  # a runner module with its own register()
                mod.register(run_sub)
            else:
                command.register(run_sub, full=wanted is None or wanted == command.name)
    for mod in _import_all(COMMANDS):
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from .output import fail, warn

    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = warn
            parser = build_parser(argv)
            args = parser.parse_args(argv)
            return int(args.func(args) or 0)
    except KeyboardInterrupt as exc:
        fail(str(exc) or "interrupted", code=130)
    except BrokenPipeError:  # the reader of stdout went away (| head): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except OSError as exc:  # missing, unreadable or unwritable paths, a full disk
        fail(_os_message(exc))
    except ValueError as exc:  # TorchFEMError and the validation layer's messages
        from torchfem.errors import TorchFEMError

        if "embedded null byte" in str(exc):  # os functions refuse such a path this way
            fail("a path contains a NUL character")
        if not isinstance(exc, TorchFEMError):
            raise
        fail(str(exc))
    except MemoryError:
        fail("out of memory: the problem is too large for this machine (see --max-memory)")
    return 0


def _os_message(exc: OSError) -> str:
    if exc.filename is not None and exc.strerror:
        return f"{exc.strerror}: {exc.filename!r}"
    return str(exc)


if __name__ == "__main__":
    sys.exit(main())
