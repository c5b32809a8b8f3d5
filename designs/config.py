"""The one validation layer of the design methods' problems and settings.

A method's ``Problem`` and ``Settings`` are dataclasses that derive from :class:`Config`. Each
field's declared type is its specification: pydantic checks every value against it when the
object is built (from Python, a TOML file or the command line), so a field cannot be added
without validation. Ranges live in the type (``volfrac: Fraction``, ``max_iter: PositiveInt``),
choices in a ``Literal``; rules that tie several fields together go in :meth:`Config.check`.
Every failure is a :class:`~torchfem.errors.TorchFEMError` that names the key, the value and what
would be valid::

    >>> from designs.compliance import Problem
    >>> Problem(volfrac="half")
    Traceback (most recent call last):
    ...
    torchfem.errors.TorchFEMError: volfrac = 'half': Input should be a valid number

Values are checked strictly (a bool is not a number, a string not a list); tuples and lists are
interchangeable, NaN and infinity are refused.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import re
import tomllib
import types
import typing
from pathlib import Path
from typing import Annotated, Any

from pydantic import (
    ConfigDict,
    Field,
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    TypeAdapter,
    ValidationError,
)

from torchfem.errors import TorchFEMError

__all__ = [
    "Config",
    "Fraction",
    "Iterations",
    "IterationsOrZero",
    "NonNegativeFloat",
    "NonNegativeInt",
    "PoissonRatio",
    "PositiveFloat",
    "PositiveInt",
    "Seed",
    "UnitInterval",
    "field_help",
    "load_toml",
    "resolve_file",
]

#: A fraction in (0, 1] (volume bounds, move limits).
Fraction = Annotated[float, Field(gt=0, le=1)]
#: A value in [0, 1] (densities).
UnitInterval = Annotated[float, Field(ge=0, le=1)]
#: Poisson's ratio of an isotropic solid, in (−1, 0.5).
PoissonRatio = Annotated[float, Field(gt=-1, lt=0.5)]
#: An iteration or evaluation cap. Runs stop on their own tolerances first; the upper bound
#: turns a mistyped cap (10^9 for 10^3) into an error instead of a run that never ends.
Iterations = Annotated[int, Field(ge=1, le=10**6)]
IterationsOrZero = Annotated[int, Field(ge=0, le=10**6)]
#: A random seed: torch's generators take a signed 64-bit one.
Seed = Annotated[int, Field(ge=0, lt=2**63)]

_STRICT = ConfigDict(strict=True, allow_inf_nan=False)


class Config:
    """Base of the dataclasses that describe a design problem or its settings.

    Subclasses are ``@dataclass`` classes; building one checks every field (see the module
    docstring), then calls :meth:`check` for the rules between fields.
    """

    __pydantic_config__ = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)

    def __post_init__(self):
        check_fields(self)
        self.check()

    def check(self) -> None:
        """Rules between fields; raise :class:`~torchfem.errors.TorchFEMError` naming the value."""

    # ------------------------------------------------------------------ dict and TOML
    def to_dict(self) -> dict:
        """Plain dict with the keys of the TOML file (None entries dropped)."""
        return _drop_none(dataclasses.asdict(self))

    def replace(self, **changes):
        """A copy with some fields changed (checked again)."""
        return self.from_dict({**self.to_dict(), **changes})

    @classmethod
    def from_dict(cls, data: dict, *, source: str | None = None):
        """Build from a mapping (TOML tables, JSON objects); unknown keys are errors."""
        if not isinstance(data, dict):
            raise TorchFEMError(_where(source) + f"expected a table of keys, got {data!r}")
        unknown = sorted(set(data) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise TorchFEMError(
                _where(source) + f"unknown key {unknown[0]!r}; valid keys: {_keys(cls)}"
            )
        try:
            return cls(**data)
        except TorchFEMError as exc:
            if source is None:
                raise
            raise type(exc)(_where(source) + str(exc)) from None

    @classmethod
    def from_toml(cls, path):
        """Read from a TOML file whose top-level keys are the fields."""
        return cls.from_dict(load_toml(path), source=str(path))

    @classmethod
    def field_names(cls) -> list[str]:
        return [f.name for f in dataclasses.fields(cls)]


def load_toml(path) -> dict:
    """The tables of a TOML file, with a clear error for a missing, unreadable or broken file."""
    path = Path(path)
    if not path.is_file():
        what = "is a directory" if path.is_dir() else "does not exist"
        raise FileNotFoundError(f"config file {str(path)!r} {what}")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise TorchFEMError(f"{str(path)!r} is not a UTF-8 text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise TorchFEMError(f"{str(path)!r} is not valid TOML: {exc}") from None


def problem_from_base(cls, data: dict, path, builtin, sizes) -> Any:
    """The problem a TOML file's ``data`` describes: ``cls.from_dict(data)``, or, with a
    ``base = NAME`` key, the built-in problem ``builtin(NAME, **sizes(data))`` with the file's
    other keys over it. ``sizes`` pops the keys that size the built-in (only when there is a
    base); a bad name or size is one line naming the file."""
    base = data.pop("base", None)
    if base is None:
        return cls.from_dict(data, source=str(path))
    kwargs = sizes(data)
    try:
        problem = builtin(base, **kwargs)
    except (TorchFEMError, TypeError) as exc:
        raise TorchFEMError(f"{str(path)!r}: {exc}") from None
    return cls.from_dict({**problem.to_dict(), **data}, source=str(path))


def size_keys(*keys: str):
    """A ``sizes`` for :func:`problem_from_base`: pops the given top-level keys."""
    return lambda data: {k: data.pop(k) for k in keys if k in data}


def shape_sizes(path, axes=("nelx", "nely", "nelz")):
    """A ``sizes`` for :func:`problem_from_base`: pops ``shape = [nx, ny(, nz)]`` and names
    its entries by ``axes``."""

    def sizes(data: dict) -> dict:
        shape = data.pop("shape", None)
        if shape is not None and not isinstance(shape, list):
            raise TorchFEMError(f"{str(path)!r}: shape = {shape!r}: Input should be a valid list")
        return {} if shape is None else dict(zip(axes, shape, strict=False))

    return sizes


def resolve_file(data: dict, key: str, toml_path, keep=()) -> dict:
    """``data`` (a TOML file's tables) with the file named by ``data[key]`` found relative to
    the TOML file's folder, as a user expects; a name in ``keep`` (a built-in shape, a
    procedural exemplar) and an absolute path stay as they are."""
    name = data.get(key)
    if isinstance(name, str) and name not in keep and not Path(name).is_absolute():
        data = {**data, key: str((Path(toml_path).parent / name).resolve())}
    return data


# ---------------------------------------------------------------------------------------------
def check_fields(obj) -> None:
    """Check (and normalize: tuples/lists as declared, numpy scalars to Python) every field of
    the dataclass instance ``obj`` against its declared type."""
    cls = type(obj)
    for name, adapter in _adapters(cls).items():
        value = getattr(obj, name)
        try:
            new = _validate(adapter, value)
        except ValidationError as exc:
            raise _error(exc, name, value, _hints(cls)[name]) from None
        if new is not value:
            object.__setattr__(obj, name, new)


def _validate(adapter: TypeAdapter, value):
    """JSON-mode validation where the value is plain data (so a list may fill a tuple field and a
    bool never counts as a number); Python-mode for objects JSON cannot carry (arrays)."""
    try:
        text = json.dumps(value, default=_plain, allow_nan=True)
    except (TypeError, ValueError):
        return adapter.validate_python(value, strict=False)
    return adapter.validate_json(text)


def _plain(value):
    if hasattr(value, "item") and getattr(value, "ndim", 1) == 0:  # numpy / torch scalars
        return value.item()
    if isinstance(value, Path):
        return str(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    raise TypeError(type(value).__name__)


@functools.cache
def _hints(cls) -> dict:
    return typing.get_type_hints(cls, include_extras=True)


@functools.cache
def _adapters(cls) -> dict[str, TypeAdapter]:
    hints = _hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if tp is Any or tp is object:
            continue  # free-form (arrays, paths): the class checks it in check()
        config = None if _contains_dataclass(tp) else _STRICT
        out[f.name] = TypeAdapter(tp, config=config)
    return out


def _contains_dataclass(tp) -> bool:
    if dataclasses.is_dataclass(tp):
        return True
    return any(_contains_dataclass(a) for a in typing.get_args(tp) if not isinstance(a, str))


def _error(exc: ValidationError, name: str, value, tp) -> TorchFEMError:
    """One line for the first problem pydantic found: key, value, what is valid."""
    err = exc.errors(include_url=False)[0]
    original = (err.get("ctx") or {}).get("error")
    if isinstance(original, TorchFEMError):  # raised by a nested Config's own checks
        return type(original)(f"{_path(name, err['loc'])}: {original}")
    loc = err["loc"]
    key = _path(name, loc)
    if err["type"] in ("unexpected_keyword_argument", "extra_forbidden"):
        nested = _nested_class(tp, loc[:-1])
        valid = f"; valid keys: {_keys(nested)}" if nested is not None else ""
        return TorchFEMError(f"unknown key {key!r}{valid}")
    if err["type"] == "missing_argument" or err["type"] == "missing":
        return TorchFEMError(f"{key} is missing")
    shown = err.get("input", value)
    msg = err["msg"].replace("valid array", "valid list")  # JSON's word for it
    if err["type"] == "finite_number" or (isinstance(shown, float) and not math.isfinite(shown)):
        msg = "Input should be a finite number"
    return TorchFEMError(f"{key} = {_short(shown)}: {msg}")


def _path(name: str, loc) -> str:
    out = name
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif "[" not in part:  # pydantic names union members like 'list[float]': not a key
            out += f".{part}"
    return out


def _nested_class(tp, loc):
    """The dataclass that location ``loc`` inside a field of type ``tp`` points into."""
    tp = _unwrap(tp)
    for part in loc:
        if isinstance(part, int):  # an item of a list or tuple
            args = typing.get_args(tp)
            tp = _unwrap(args[0]) if args else Any
        elif dataclasses.is_dataclass(tp):
            tp = _unwrap(_hints(tp).get(part, Any))
    return tp if dataclasses.is_dataclass(tp) else None


def _unwrap(tp):
    """``tp`` without ``Annotated`` and ``Optional``, a union narrowed to its dataclass member."""
    return strip_type(tp, prefer=_contains_dataclass)


def strip_type(tp, prefer=None):
    """A field type without ``Annotated`` and ``Optional`` (``X | None`` becomes ``X``). A union
    of several types stays as it is, unless ``prefer`` picks one of them (or then the first)."""
    while True:
        origin = typing.get_origin(tp)
        if origin is Annotated:
            tp = typing.get_args(tp)[0]
        elif origin in (typing.Union, types.UnionType):
            options = [a for a in typing.get_args(tp) if a is not type(None)]
            if len(options) > 1 and prefer is None:
                return tp
            tp = next((a for a in options if prefer(a)), options[0]) if prefer else options[0]
        else:
            return tp


def _keys(cls) -> str:
    return ", ".join(f.name for f in dataclasses.fields(cls))


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _where(source) -> str:
    return f"{source}: " if source else ""


def _drop_none(value):
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list | tuple):
        return [_drop_none(v) for v in value]
    return value


# ---------------------------------------------------------------------------------------------
def field_help(cls) -> dict[str, str]:
    """One help line per field, from the ``Attributes`` section of the class docstring
    (``name : text`` or ``a, b : text`` entries with indented continuation lines)."""
    doc = (cls.__doc__ or "").expandtabs()
    lines = doc.splitlines()
    try:
        start = next(i for i, ln in enumerate(lines) if ln.strip() == "Attributes")
    except StopIteration:
        return {}
    out: dict[str, str] = {}
    current: list[str] = []
    names: list[str] = []
    indent = None
    for line in lines[start + 2 :]:
        if not line.strip():
            continue
        width = len(line) - len(line.lstrip())
        if indent is None:
            indent = width
        if width < indent:
            break
        match = re.fullmatch(r"\s*([\w, ]+?)\s+:\s*(.*)", line) if width == indent else None
        if match:
            for n in names:
                out[n] = " ".join(current)
            names = [n.strip() for n in match.group(1).split(",")]
            current = [match.group(2).strip()]
        elif width == indent and re.fullmatch(r"\s*[A-Z][a-z]+\s*", line):
            break  # the next section
        else:
            current.append(line.strip())
    for n in names:
        out[n] = " ".join(current)
    return {k: _plain_text(v) for k, v in out.items() if v}


def _plain_text(text: str) -> str:
    """reStructuredText markup off: ``x`` and :class:`X` become x and X."""
    text = re.sub(r":\w+:`~?([^`]+)`", r"\1", text)
    return text.replace("``", "").rstrip(".")
