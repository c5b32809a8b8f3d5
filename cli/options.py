"""Command-line options generated from a design's ``Problem`` and ``Settings`` dataclasses.

Every field whose type a command line can carry (numbers, strings, booleans, choices, and lists
of those as comma-separated values) becomes ``--field-name``, with the help line of the class
docstring and the field's default. The values go through the same validation as a TOML file
(:mod:`designs.config`), so the CLI restates no type, range or default.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from typing import Literal

__all__ = ["add_aliases", "add_fields", "cli_fields", "given", "option_name"]

_SCALARS = (int, float, str)


def option_name(field: str) -> str:
    return "--" + field.replace("_", "-")


def cli_fields(cls, skip=()) -> dict[str, dict]:
    """The fields of dataclass ``cls`` a command line can carry (except ``skip``), with their
    argparse keywords."""
    hints = typing.get_type_hints(cls, include_extras=True)
    out = {}
    for f in dataclasses.fields(cls):
        if f.name not in skip:
            spec = _spec(hints[f.name])
            if spec is not None:
                out[f.name] = spec
    return out


def add_fields(
    parser, cls, *, skip=(), group: str | None = None, show_defaults: bool = True
) -> None:
    """Add one option per field of :func:`cli_fields`. Options default to None: unset means
    "the problem's (or the settings') own value"; ``show_defaults`` puts the dataclass default
    in the help (off where a built-in problem sets its own values)."""
    from designs.config import field_help

    helps = field_help(cls)
    defaults = {f.name: _default(f) for f in dataclasses.fields(cls)}
    target = parser.add_argument_group(group) if group else parser
    for name, spec in cli_fields(cls, skip).items():
        text = helps.get(name, "")
        default = defaults[name] if show_defaults else None
        if default is not None:
            text = f"{text} (default: {_show(default)})" if text else f"default: {_show(default)}"
        target.add_argument(
            option_name(name), dest=name, default=None, help=text.replace("%", "%%"), **spec
        )


def add_aliases(parser, aliases, *classes) -> None:
    """Extra option names for fields of ``classes`` (``{"--harmonics": "n_harmonics"}``), each
    parsed like the field's own option and stored in the same place."""
    specs = {}
    for cls in classes:
        specs.update(cli_fields(cls))
    group = parser.add_argument_group("short names")
    for alias, name in dict(aliases).items():
        group.add_argument(
            alias, dest=name, default=None, help=f"same as {option_name(name)}", **specs[name]
        )


def given(args, names) -> dict:
    """The options among ``names`` that the user set (not None)."""
    return {n: getattr(args, n) for n in names if getattr(args, n, None) is not None}


def _spec(tp) -> dict | None:
    """argparse keywords for a field type, or None if the command line cannot carry it."""
    tp = _strip(tp)
    if tp is bool:
        return {"action": argparse.BooleanOptionalAction}
    choices = _choices(tp)
    if choices is not None:
        return {"choices": choices}
    if tp in _SCALARS:
        return {"type": _scalar(tp), "metavar": tp.__name__.upper()}
    if isinstance(tp, type) and hasattr(tp, "__get_pydantic_core_schema__"):
        # pydantic's own types (ByteSize: "8GB") parse the text themselves
        return {
            "type": str,
            "metavar": "SIZE" if tp.__name__ == "ByteSize" else tp.__name__.upper(),
        }
    origin = typing.get_origin(tp)
    if origin in (list, tuple):
        args = [a for a in typing.get_args(tp) if a is not Ellipsis]
        item = _strip(args[0]) if args else str
        if any(_strip(a) != item for a in args):
            return None
        if item in _SCALARS or _choices(item) is not None:
            return {"type": _listed(item), "metavar": "A,B,..."}
    return None


def _strip(tp):
    """Without ``Annotated`` and ``Optional`` (the validation layer's rule)."""
    from designs.config import strip_type

    return strip_type(tp)


def _choices(tp):
    if typing.get_origin(tp) is Literal:
        return list(typing.get_args(tp))
    return None


def _scalar(tp):
    """Parse one value: the field's type for numbers (a clear argparse error otherwise)."""

    def parse(text: str):
        try:
            return tp(text)
        except ValueError:
            kind = {int: "a whole number", float: "a number"}.get(tp, tp.__name__)
            raise argparse.ArgumentTypeError(f"{text!r} is not {kind}") from None

    parse.__name__ = tp.__name__
    return parse


def _listed(item):
    """Parse ``a,b,c`` into a list (empty text: an empty list, which validation may refuse)."""
    one = _scalar(item) if item in _SCALARS else str

    def parse(text: str):
        return [one(v.strip()) for v in text.split(",") if v.strip()]

    parse.__name__ = "list"
    return parse


def _default(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def _show(value) -> str:
    if isinstance(value, list | tuple):
        return ",".join(str(v) for v in value) if value else "none"
    if isinstance(value, bool):
        return "on" if value else "off"
    return str(value)
