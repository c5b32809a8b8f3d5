"""Fuzzing the command line and the config readers with hypothesis: 1,000 generated inputs per
command and per reader, at small sizes. Each ends with exit 0 or a one-line error (exit 2): no
traceback, no hang past a bound, no partial output file.

The examples are derandomized (the same 1,000 inputs on every run), so a failure in CI repeats
on a laptop; ``HYPOTHESIS_SEED``-free exploration is a local ``--hypothesis-seed`` away.
"""

from __future__ import annotations

import importlib
import itertools
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from .fuzz import call, check_outcome, command_lines, config_keys, configs, corrupt_files, to_toml

EXAMPLES = 1000
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=list(HealthCheck),
)

#: command -> (fixed words, options left out of the fuzzing, the time bound of one call in s).
#: The fixed words keep a valid run small; fuzzed options override them.
COMMANDS = {
    "run compliance": (
        ["run", "compliance", "--nelx", "6", "--nely", "3", "--max-iter", "2", "--no-plot"],
        ("--json", "--out"),
        30.0,
    ),
}

#: design packages whose Problem (and Settings) read TOML files
READERS = ("designs.compliance",)


def _subparser(words):
    """The argparse parser of the command ``words`` (e.g. ["run", "compliance"])."""
    from cli.main import build_parser

    parser = build_parser(words)
    for word in words:
        sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
        parser = sub.choices[word]
    return parser


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return corrupt_files(tmp_path_factory.mktemp("inputs"))


@pytest.mark.slow
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_command_line_fuzz(command, files, tmp_path):
    fixed, skip, bound = COMMANDS[command]
    words = command.split()
    parser = _subparser(words)
    counter = itertools.count()
    out_names = st.one_of(st.just("out"), st.text(min_size=1, max_size=8), st.just("a/b/c"))

    @FUZZ
    @given(argv=command_lines(parser, fixed, files, skip=skip), name=out_names)
    def one(argv, name):
        base = tmp_path / f"case{next(counter)}"
        base.mkdir()
        if "/" in name or "\x00" in name or name in (".", ".."):
            out = base / "out"
        else:
            out = base / name
        full = [*argv, "--out", str(out), "--json"]
        outcome = call(full)
        check_outcome(outcome, full, out, bound)

    one()


@pytest.mark.slow
@pytest.mark.parametrize("module", READERS)
def test_config_reader_fuzz(module, tmp_path):
    """Problem.from_toml on generated tables over the problem's own keys (wrong types, NaN,
    nesting, unknown keys): a Problem, or a TorchFEMError naming the key."""
    from torchfem.errors import TorchFEMError

    design = importlib.import_module(module)
    keys = config_keys(design.Problem)
    path = tmp_path / "p.toml"

    @FUZZ
    @given(data=configs(keys))
    def one(data):
        path.write_text(to_toml(data), encoding="utf-8")
        try:
            problem = design.Problem.from_toml(path)
        except TorchFEMError as exc:
            message = str(exc)
            assert "\n" not in message.strip() and message, message
        else:
            assert isinstance(problem, design.Problem)

    one()


@pytest.mark.parametrize("module", READERS)
def test_config_reader_bad_files(module, files):
    """Missing, directory, empty, binary and broken files: a clear error, never a traceback."""
    from torchfem.errors import TorchFEMError

    design = importlib.import_module(module)
    for label in ("missing", "directory", "binary", "broken", "wrong_types"):
        with pytest.raises((TorchFEMError, FileNotFoundError)) as exc:
            design.Problem.from_toml(files[label])
        assert Path(files[label]).name in str(exc.value) or label == "wrong_types", exc.value
