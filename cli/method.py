"""``torchfem run METHOD``: one command per design method, generated from the method's contract.

A design package (``designs.compliance`` …) provides ``Problem`` and ``Settings`` (dataclasses
derived from :class:`designs.config.Config`), ``run(problem, settings, *, out=, resume=,
callback=, device=)`` returning a result with ``summary()``, and optionally ``builtin(name,
**sizes)`` with a ``BUILTINS`` tuple. A :class:`DesignCommand` turns that into a subcommand: the
problem comes from ``--problem NAME`` (a built-in) or ``--config FILE.toml``, every field of the
problem and of the settings can be overridden by its own option, and the CLI only parses, calls
and prints.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass

from .options import add_aliases, add_fields, cli_fields, given, option_name
from .output import emit

__all__ = ["DesignCommand"]


@dataclass(frozen=True)
class DesignCommand:
    """The subcommand of one design method.

    Attributes
    ----------
    name : the command (``torchfem run NAME``).
    module : the design package, e.g. ``"designs.compliance"``.
    help, description : one line for ``torchfem run --help``; the paragraph of ``--help``.
    builtins : the built-in problems ``--problem`` chooses from (empty: ``--config`` only).
    problem_files : ``--problem`` also takes a problem TOML file (a path ending in ``.toml``),
        as ``--config`` does.
    default : the built-in used when neither ``--problem`` nor ``--config`` is given.
    sizes : integer keywords of ``builtin()`` offered as options (``nelx`` …).
    skip : problem fields kept off the command line (tables, masks: TOML only).
    aliases : extra option names of problem or settings fields, ``(("--harmonics",
        "n_harmonics"), …)``, parsed like the field's own option.
    options : adds method-specific options to the parser.
    changes : ``args -> dict`` of problem fields set by those options; applied with the
        generated options in one step, so the problem is checked once, with everything given.
    report : ``(result, args) -> dict`` for the printed summary (default ``result.summary()``).
    """

    name: str
    module: str
    help: str
    description: str
    builtins: tuple[str, ...] = ()
    problem_files: bool = False
    default: str | None = None
    sizes: tuple[str, ...] = ()
    skip: tuple[str, ...] = ()
    aliases: tuple[tuple[str, str], ...] = ()
    options: Callable | None = None
    changes: Callable | None = None
    report: Callable | None = None

    def register(self, sub, *, full: bool = True) -> None:
        """Add the subcommand; ``full=False`` adds only its name and help (cheap: no design
        module imported), for parsers that will not run it."""
        p = sub.add_parser(self.name, help=self.help, description=self.description)
        p.set_defaults(func=self.run)
        if not full:
            return
        design = importlib.import_module(self.module)
        source = p.add_argument_group("problem")
        if self.builtins:
            names = "|".join(self.builtins) + ("|FILE.toml" if self.problem_files else "")
            source.add_argument(
                "--problem",
                choices=None if self.problem_files else self.builtins,
                metavar=names if self.problem_files else None,
                help=(f"a built-in problem{' or a problem TOML file' * self.problem_files}"
                      + (f" (default: {self.default})" if self.default else "")),
            )  # fmt: skip
        source.add_argument("--config", help="a problem TOML file (its keys: the options below)")
        for size in self.sizes:
            source.add_argument(
                option_name(size), dest=size, type=int, metavar="N", help="built-in size"
            )
        if self.aliases:
            add_aliases(p, self.aliases, design.Problem, design.Settings)
        if self.options is not None:
            self.options(p)
        add_fields(
            p,
            design.Problem,
            skip=self.skip,
            group="problem fields (override the problem's)",
            show_defaults=not self.builtins,
        )
        add_fields(p, design.Settings, group="settings")
        run = p.add_argument_group("run")
        run.add_argument("--out", required=True, help="result directory")
        run.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
        run.add_argument("--device", help="torch device, e.g. cuda (default: cpu)")
        run.add_argument("--json", action="store_true", help="print one JSON object on stdout")

    def problem(self, args):
        """The problem the arguments describe: built-in or TOML, then the field options."""
        from torchfem.errors import TorchFEMError

        design = importlib.import_module(self.module)
        sizes = given(args, self.sizes)
        name = getattr(args, "problem", None)
        if self.problem_files and name is not None and name not in self.builtins:
            if not name.endswith(".toml"):
                raise TorchFEMError(
                    f"--problem {name!r}: choose one of {', '.join(self.builtins)} or a .toml file"
                )
            if args.config:
                raise TorchFEMError("give --problem or --config, not both")
            args.config, args.problem = name, None
        if args.config and getattr(args, "problem", None):
            raise TorchFEMError("give --problem or --config, not both")
        if args.config:
            if sizes:
                names = ", ".join(option_name(s) for s in sizes)
                raise TorchFEMError(f"{names} apply to built-in problems; set the size in --config")
            problem = design.Problem.from_toml(args.config)
        elif self.builtins:
            problem = design.builtin(getattr(args, "problem", None) or self.default, **sizes)
        else:
            problem = design.Problem()
        changes = given(args, cli_fields(design.Problem, self.skip))
        if self.changes is not None:
            changes.update(self.changes(args))
        return problem.replace(**changes) if changes else problem

    def run(self, args) -> int:
        design = importlib.import_module(self.module)
        problem = self.problem(args)
        settings = design.Settings(**given(args, cli_fields(design.Settings)))
        result = design.run(problem, settings, out=args.out, resume=args.resume, device=args.device)
        report = self.report(result, args) if self.report is not None else result.summary()
        report = {**report, "out": str(args.out)}
        files = getattr(result, "files", None)
        if files:
            report["files"] = {k: str(v) for k, v in files.items()}
        emit(report, args.json, title=f"torchfem run {self.name}")
        return 0
