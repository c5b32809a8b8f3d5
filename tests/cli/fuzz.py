"""Hypothesis strategies and a runner for fuzzing the ``torchfem`` command line.

The strategies draw command lines from a parser's own options (so a new option is fuzzed without
a new test) with values a user might type by mistake: NaN, infinities, negatives, zero, huge
numbers, wrong types, empty strings, unicode, missing or corrupt files. :func:`call` runs one
command line in-process and returns what happened; :func:`check_outcome` holds the promise of
the README: exit 0, or exit 2 with one line on stderr, never a traceback, and no partial files.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import io
import json
import re
import signal
import time
from dataclasses import dataclass
from pathlib import Path

from hypothesis import strategies as st

NASTY_NUMBERS = [
    "nan", "NaN", "inf", "-inf", "-1", "0", "-0", "1e308", "1e-320", "1e400", "2.5", "abc", "",
    " ", "1,2", "0x10", "½", "١", "1_000", "10" * 30,
]  # fmt: skip
NASTY_TEXT = ["", " ", "\x00", "é", "日本", "../../etc", "-", "--", "nan", "a" * 300, "\u202e"]


def numbers(kind: str) -> st.SearchStrategy[str]:
    """Text for an int or float option: mostly plausible, often hostile."""
    plausible = (
        st.integers(-3, 12).map(str)
        if kind == "int"
        else st.floats(-2, 5, allow_nan=False).map(lambda v: f"{v:.3g}")
    )
    # sizes are small, or so large that the run must refuse them before allocating
    huge = st.integers(10**7, 10**30) | st.integers(-(10**30), -(10**7))
    return st.one_of(
        plausible,
        st.sampled_from(NASTY_NUMBERS),
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
        huge.map(str),
    )


def text() -> st.SearchStrategy[str]:
    return st.one_of(st.sampled_from(NASTY_TEXT), st.text(max_size=12))


@dataclass(frozen=True)
class Option:
    flag: str
    kind: str  # "int", "float", "str", "list", "choice", "bool", "path", "count"
    choices: tuple = ()


def options_of(parser: argparse.ArgumentParser, skip=()) -> list[Option]:
    """The optional arguments of ``parser`` with the kind of value each takes."""
    out = []
    for action in parser._actions:
        flags = [s for s in action.option_strings if s.startswith("--")]
        if not flags or flags[0] in skip or isinstance(action, argparse._HelpAction):
            continue
        flag = flags[0]
        if isinstance(action, argparse.BooleanOptionalAction | argparse._StoreConstAction):
            out.append(Option(flag, "bool"))
        elif action.choices is not None:
            out.append(Option(flag, "choice", tuple(str(c) for c in action.choices)))
        elif action.nargs in ("+", "*"):
            out.append(Option(flag, "nargs"))
        else:
            name = getattr(action.type, "__name__", "str")
            kind = {"int": "int", "float": "float", "list": "list"}.get(name, "str")
            if action.metavar == "PATH" or flag in ("--config", "--shape", "--exemplar"):
                kind = "path"
            out.append(Option(flag, kind))
    return out


def value(option: Option, files: dict) -> st.SearchStrategy[list[str]]:
    """The words after ``option.flag`` (empty for a flag)."""
    if option.kind == "bool":
        return st.just([])
    if option.kind == "choice":
        return st.one_of(st.sampled_from(option.choices), text()).map(lambda v: [v])
    if option.kind in ("int", "float"):
        return numbers(option.kind).map(lambda v: [v])
    if option.kind == "list":
        item = st.one_of(numbers("float"), text())
        return st.lists(item, max_size=5).map(lambda vs: [",".join(vs)])
    if option.kind == "nargs":
        return st.lists(numbers("float"), min_size=1, max_size=4)
    if option.kind == "path":
        return st.one_of(st.sampled_from(sorted(files.values())), text()).map(lambda v: [v])
    return text().map(lambda v: [v])


GARBAGE = st.one_of(
    st.sampled_from(["--bogus", "-x", "--", "-", "--json=1", "--out"]),
    text().filter(lambda t: not t.startswith("--")),
)


@st.composite
def command_lines(draw, parser, fixed, files, skip=(), garbage: float = 0.1):
    """``fixed`` (words, or strategies drawing a word) plus a random subset of the parser's
    options with fuzzed values, and with probability ``garbage`` a stray word somewhere."""
    opts = options_of(parser, skip=skip)
    chosen = (
        draw(st.lists(st.sampled_from(opts), max_size=6, unique_by=lambda o: o.flag))
        if opts
        else []
    )
    argv = [draw(w) if isinstance(w, st.SearchStrategy) else w for w in fixed]
    for opt in chosen:
        flag = opt.flag
        if opt.kind == "bool" and flag.startswith("--") and draw(st.booleans()):
            flag = "--no-" + flag[2:] if not flag.startswith("--no-") else flag
        argv += [flag, *draw(value(opt, files))]
    if draw(st.floats(0, 1)) < garbage:
        at = draw(st.integers(1, len(argv)))
        argv.insert(at, draw(GARBAGE))
    return argv


def bad_folders(folder: Path) -> dict[str, str]:
    """Output folders no one can use: under a file, a name too long, with a NUL, a file."""
    folder.mkdir(parents=True, exist_ok=True)
    blocker = folder / "a_file"
    blocker.write_text("x")
    return {
        "under_a_file": str(blocker / "sub"),
        "is_a_file": str(blocker),
        "too_long": str(folder / ("n" * 300)),
        "nul": str(folder / "a\x00b"),
        "proc": "/proc/1/torchfem_out",
    }


@dataclass
class Outcome:
    code: int
    stdout: str
    stderr: str
    seconds: float
    error: BaseException | None = None


class Hang(BaseException):
    """Raised in a command that runs past its bound (a BaseException, so that no handler of the
    command catches it)."""


_CALLS = 0


def call(argv: list[str], max_seconds: float) -> Outcome:
    """Run ``torchfem ARGV`` in-process; an exception other than SystemExit is kept. A command
    still running after ``max_seconds`` is stopped with :class:`Hang`, so a hang fails the
    example at once instead of stalling the suite."""
    from cli.main import main

    def stop(signum, frame):
        raise Hang(f"still running after {max_seconds:g} s")

    out, err = io.StringIO(), io.StringIO()
    previous = signal.signal(signal.SIGALRM, stop)
    signal.setitimer(signal.ITIMER_REAL, max_seconds)
    t0 = time.perf_counter()
    code, error = 0, None
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 1
            except BaseException as exc:  # a traceback or a hang: the bugs the fuzzer looks for
                code, error = -1, exc
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    # a run's tensors may sit in reference cycles, which Python's collector (counting objects,
    # not bytes) frees late: a CI worker once grew past 20 GiB in a fuzz loop and was killed
    global _CALLS
    _CALLS += 1
    if _CALLS % 20 == 0:
        gc.collect()
    return Outcome(code, out.getvalue(), err.getvalue(), time.perf_counter() - t0, error)


def check_outcome(outcome: Outcome, argv, out_dir: Path | None, max_seconds: float) -> None:
    """Exit 0 with one JSON object, or exit 2 with one line; no leftovers; within the bound."""
    if isinstance(outcome.error, Hang):
        raise AssertionError(f"{outcome.error} (the bound): {argv}")
    if outcome.error is not None:
        raise AssertionError(f"traceback for {argv}") from outcome.error
    assert outcome.code in (0, 2), (argv, outcome.code, outcome.stderr[-500:])
    assert outcome.seconds < max_seconds, (argv, outcome.seconds)
    if outcome.code == 2:
        # what a terminal shows: a progress bar's carriage returns start a new line too
        lines = [ln for ln in re.split(r"[\r\n]+", outcome.stderr) if ln.strip()]
        assert len(lines) >= 1 and lines[-1].startswith("torchfem: error: "), (argv, lines)
        assert "Traceback" not in outcome.stderr, (argv, outcome.stderr)
    elif "--json" in argv and outcome.stdout:
        assert outcome.stdout.count("\n") == 1, (argv, outcome.stdout[:300])
        json.loads(outcome.stdout)
    if out_dir is not None and out_dir.is_dir():
        leftovers = [p.name for p in out_dir.rglob(".*") if p.is_file()]
        assert not leftovers, (argv, leftovers)  # temporary files of an interrupted write
        if (out_dir / "result.json").exists():
            assert (out_dir / "result.npz").exists(), argv
            json.loads((out_dir / "result.json").read_text())


def corrupt_files(folder: Path) -> dict[str, str]:
    """Files a user might pass by mistake, by label: missing, a directory, empty, binary,
    broken TOML, a CSV with a header, an image that is not one, a unicode name."""
    folder.mkdir(parents=True, exist_ok=True)
    files = {
        "missing": folder / "missing.toml",
        "directory": folder,
        "empty": folder / "empty.toml",
        "binary": folder / "binary.toml",
        "broken": folder / "broken.toml",
        "wrong_types": folder / "wrong_types.toml",
        "csv": folder / "outline.csv",
        "png": folder / "fake.png",
        "unicode": folder / "日本 é.toml",
    }
    files["empty"].write_bytes(b"")
    files["binary"].write_bytes(bytes(range(256)))
    files["broken"].write_text("volfrac = [\n")
    files["wrong_types"].write_text('volfrac = "half"\nshape = "abc"\n[[loads]]\nforce = 3\n')
    files["csv"].write_text("x,y\n0,0\n1,0\n1,1\n")
    files["png"].write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    files["unicode"].write_text("volfrac = 0.4\n")
    return {k: str(v) for k, v in files.items()}


# ---------------------------------------------------------------------------------------------
def _toml_key(key: str) -> str:
    bare = key and all(c.isascii() and (c.isalnum() or c in "_-") for c in key)
    return key if bare else json.dumps(key)


def to_toml(value, top: bool = True) -> str:
    """TOML text of plain data (tables written inline, so any nesting serializes)."""
    if top:
        return "".join(f"{_toml_key(k)} = {to_toml(v, False)}\n" for k, v in value.items())
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if value != value:
            return "nan"
        if value in (float("inf"), float("-inf")):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(to_toml(v, False) for v in value) + "]"
    if isinstance(value, dict):
        return (
            "{" + ", ".join(f"{_toml_key(k)} = {to_toml(v, False)}" for k, v in value.items()) + "}"
        )
    raise TypeError(type(value))


def toml_values(depth: int = 2) -> st.SearchStrategy:
    scalars = st.one_of(
        st.integers(-(10**20), 10**20),
        st.sampled_from([0, 1, -1, 2, 3]),
        st.floats(allow_nan=True, allow_infinity=True),
        st.sampled_from([0.0, 0.5, 1.0, 1.5, -0.5, 1e-9]),
        st.booleans(),
        st.text(max_size=8),
    )
    if depth == 0:
        return scalars
    inner = toml_values(depth - 1)
    return st.one_of(
        scalars,
        st.lists(inner, max_size=4),
        st.dictionaries(st.text(max_size=6), inner, max_size=3),
    )


@st.composite
def configs(draw, keys):
    """A table over the config's own keys (and a few unknown ones) with arbitrary values; for
    nested tables (loads, supports …) often lists of tables over the nested keys."""
    names = draw(st.lists(st.sampled_from(sorted(keys)), max_size=6, unique=True))
    data = {}
    for name in names:
        nested = keys[name]
        if nested and draw(st.booleans()):
            data[name] = draw(st.lists(configs(nested), max_size=3))
        else:
            data[name] = draw(toml_values())
    if draw(st.integers(0, 9)) == 0:
        data[draw(st.text(min_size=1, max_size=8))] = draw(toml_values(0))
    return data


def config_keys(cls) -> dict:
    """Field names of a Config dataclass, each with the keys of a nested Config it holds."""
    import dataclasses
    import typing

    hints = typing.get_type_hints(cls, include_extras=True)
    out = {}
    for f in dataclasses.fields(cls):
        nested = {}
        for arg in _type_args(hints[f.name]):
            if dataclasses.is_dataclass(arg):
                nested = config_keys(arg)
        out[f.name] = nested
    return out


def _type_args(tp):
    import typing

    yield tp
    for a in typing.get_args(tp):
        if not isinstance(a, str | int | float):
            yield from _type_args(a)
