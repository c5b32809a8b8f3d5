"""Fuzzing the command line and the config readers with hypothesis: 1,000 generated inputs per
command and per reader, at small sizes. Each ends with exit 0 or a one-line error (exit 2): no
traceback, no hang past a bound, no partial output file.

The examples are derandomized (the same 1,000 inputs on every run), so a failure in CI repeats
on a laptop. ``TORCHFEM_FUZZ_SEED=N pytest tests/cli/test_fuzz.py`` draws other inputs, from
seed N (``--hypothesis-seed`` cannot: derandomized tests ignore it).
"""

from __future__ import annotations

import collections
import importlib
import itertools
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st
from PIL import Image

from .fuzz import (
    bad_folders,
    call,
    check_outcome,
    command_lines,
    config_keys,
    configs,
    corrupt_files,
    to_toml,
)

EXAMPLES = 1000
SEED = os.environ.get("TORCHFEM_FUZZ_SEED")
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=SEED is None,
    database=None,
    suppress_health_check=list(HealthCheck),
    # no shrinking: a failing example is reported as drawn, since shrinking a hang would rerun
    # it (up to its bound each time) for many minutes
    phases=(Phase.explicit, Phase.generate),
)
SEEDED = seed(int(SEED)) if SEED is not None else (lambda test: test)


def cases(paths) -> dict:
    """command -> (fixed words or word strategies, options left out, seconds bound, how the
    output folder is drawn, chance of a stray word). The fixed words keep a valid run small;
    fuzzed options override them. Commands whose valid run is long (demo, verify, info) are
    fuzzed on their mistakes only: stray words and unusable folders (their valid runs have
    their own tests)."""
    labels = ("result", "missing", "empty_dir", "corrupt_result", "binary", "unicode_dir")
    results = st.sampled_from([paths[k] for k in labels])
    return {
        "run compliance": (
            ["run", "compliance", "--nelx", "6", "--nely", "3", "--max-iter", "2", "--no-plot"],
            ("--json", "--out"),
            60.0,
            "fresh",
            0.1,
        ),
        "run material": (
            [
                "run",
                "material",
                "--problem",
                "bar",
                "--max-iterations",
                "1",
                "--inner-iterations",
                "2",
                "--refit-iterations",
                "2",
                "--no-vtu",
            ],
            ("--json", "--out", "--height"),
            120.0,
            "fresh",
            0.1,
        ),  # fmt: skip
        "run appearance": (
            [
                "run",
                "appearance",
                "--problem",
                "bridge",
                "--nelx",
                "16",
                "--nely",
                "8",
                "--levels",
                "1",
                "--iterations",
                "2",
                "--copt-iterations",
                "2",
                "--exemplar-size",
                "32",
                "--no-plot",
                "--no-cut",
            ],
            ("--json", "--out"),
            120.0,
            "fresh",
            0.1,
        ),  # fmt: skip
        "run frequency": (
            [
                "run",
                "frequency",
                "--mesh-size",
                "0.03",
                "--harmonics",
                "8",
                "--max-evals",
                "1",
                "--no-sound",
            ],
            ("--json", "--out"),
            120.0,
            "fresh",
            0.1,
        ),  # fmt: skip
        "run mass": (
            [
                "run",
                "mass",
                "--objective",
                "stand",
                "--harmonics",
                "8",
                "--max-evals",
                "1",
                "--max-outer",
                "1",
            ],
            ("--json", "--out"),
            120.0,
            "fresh",
            0.1,
        ),  # fmt: skip
        "run stress": (
            [
                "run",
                "stress",
                "--nelx",
                "10",
                "--max-steps",
                "1",
                "--mma-per-step",
                "2",
                "--corrections",
                "0",
                "--no-plot",
            ],
            ("--json", "--out"),
            60.0,
            "fresh",
            0.1,
        ),  # fmt: skip
        "run twoscale": (
            [
                "run",
                "twoscale",
                "--gamut",
                "analytic",
                "--nelx",
                "8",
                "--nely",
                "4",
                "--max-steps",
                "1",
                "--mma-per-step",
                "2",
                "--no-plot",
            ],
            ("--json", "--out"),
            60.0,
            "fresh",
            0.1,
        ),  # fmt: skip
        "homogenize": (
            [
                "homogenize",
                st.sampled_from(
                    [
                        paths[k]
                        for k in (
                            "cell_npy",
                            "cell_png",
                            "cell_3d",
                            "missing",
                            "binary",
                            "png",
                            "directory",
                            "unicode",
                        )
                    ]
                ),
            ],
            ("--json",),
            60.0,
            None,
            0.1,
        ),  # fmt: skip
        "export": (["export", results, "--svg", "part.svg"], ("--json",), 120.0, None, 0.1),
        "render": (["render", results, "--png", "view.png"], ("--json",), 60.0, None, 0.1),
        "demo": (["demo"], ("--json", "--out"), 30.0, "bad", 0.5),
        "verify": (["verify"], ("--json",), 30.0, None, 1.0),
        "info": (["info"], ("--json",), 30.0, None, 1.0),
    }


#: design packages whose Problem reads TOML files
READERS = (
    "designs.compliance",
    "designs.material",
    "designs.appearance",
    "designs.frequency",
    "designs.mass",
    "designs.stress",
    "designs.twoscale",
)


def _subparser(words):
    """The argparse parser of the command ``words`` (e.g. ["run", "compliance"])."""
    from cli.main import build_parser

    parser = build_parser(words)
    for word in words:
        sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
        parser = sub.choices[word]
    return parser


@pytest.fixture(scope="module")
def paths(tmp_path_factory):
    """Inputs: corrupt files, unusable folders, and result directories good and bad."""
    from cli.main import main

    root = tmp_path_factory.mktemp("inputs")
    out = corrupt_files(root / "files")
    out.update(bad_folders(root / "folders"))
    good = root / "result"
    argv = ["run", "compliance", "--nelx", "12", "--nely", "4", "--max-iter", "3"]
    assert main([*argv, "--no-progress", "--no-plot", "--out", str(good)]) == 0
    corrupt = root / "corrupt"
    corrupt.mkdir()
    (corrupt / "result.json").write_text('{"format_version": 1')
    (corrupt / "result.npz").write_bytes(b"PK\x03\x04 broken")
    cells = np.random.default_rng(0).random((6, 5))  # solid fractions, and an image of them
    np.save(root / "cell.npy", cells)
    np.save(root / "cell3d.npy", np.random.default_rng(1).random((3, 3, 3)))
    Image.fromarray((255 * (1 - cells.T)).astype(np.uint8)).save(root / "cell.png")
    out.update(cell_npy=str(root / "cell.npy"), cell_png=str(root / "cell.png"),
               cell_3d=str(root / "cell3d.npy"))  # fmt: skip
    (root / "empty").mkdir()
    (root / "日本 é").mkdir()
    out.update(
        result=str(good),
        corrupt_result=str(corrupt),
        empty_dir=str(root / "empty"),
        unicode_dir=str(root / "日本 é"),
    )
    return out


@pytest.mark.slow
@pytest.mark.parametrize(
    "command",
    [
        "run compliance",
        "run material",
        "run appearance",
        pytest.param(
            "run frequency",
            # under pytest-xdist in CI a worker running this case grew to 19-23 GB and was
            # OOM-killed (twice in three runs); alone (-n 0) the same inputs stay under 0.4 GB.
            # Run it alone until the allocation is found: pytest -n 0 -k "fuzz and frequency"
            marks=pytest.mark.skipif(
                "PYTEST_XDIST_WORKER" in os.environ, reason="OOM under xdist; run it with -n 0"
            ),
        ),
        "run mass",
        "run stress",
        "run twoscale",
        "homogenize",
        "export",
        "render",
        "demo",
        "verify",
        "info",
    ],  # fmt: skip
)
def test_command_line_fuzz(command, paths, tmp_path, monkeypatch):
    """Each example: exit 0 with one JSON object, or exit 2 with one line (check_outcome). Over
    the run: all 1,000 examples ran, mistakes were drawn, and for the commands that have a valid
    small run the fuzzer reached it too (so the inputs do not all stop at the parser)."""
    fixed, skip, bound, out_kind, garbage = cases(paths)[command]
    words = [w for w in fixed if isinstance(w, str)][: 2 if command.startswith("run") else 1]
    parser = _subparser(words)
    monkeypatch.chdir(tmp_path)  # relative output names land here
    counter = itertools.count()
    codes = collections.Counter()
    names = st.one_of(st.just("out"), st.text(min_size=1, max_size=8), st.just("a/b/c"))

    @SEEDED
    @FUZZ
    @given(
        argv=command_lines(parser, fixed, paths, skip=skip, garbage=garbage),
        name=names,
        unusable=st.sampled_from(
            [paths[k] for k in ("under_a_file", "is_a_file", "too_long", "nul", "proc")]
        ),
    )
    def one(argv, name, unusable):
        base = tmp_path / f"case{next(counter)}"
        base.mkdir()
        out = None
        full = list(argv)
        if out_kind == "fresh":
            bad_name = "/" in name or "\x00" in name or name in (".", "..")
            out = base / ("out" if bad_name else name)
            full += ["--out", str(out)]
        elif out_kind == "bad":
            full += ["--out", unusable]
        full.append("--json")
        outcome = call(full, bound)
        check_outcome(outcome, full, out, bound)
        codes[outcome.code] += 1

    one()
    assert sum(codes.values()) == EXAMPLES, codes
    assert codes[2] > 0, codes
    if out_kind == "fresh" or command in ("export", "render", "homogenize"):
        assert codes[0] > 0, codes


def valid_table(module) -> dict:
    """A small valid problem table of the design ``module``, which the drawn keys override (so a
    mistake in one key is met beside valid others)."""
    if module == "designs.compliance":
        from designs.compliance import mbb

        table = mbb(nelx=12, nely=4).to_dict()
    elif module == "designs.appearance":
        from designs.appearance import builtin

        table = builtin("bridge", nelx=16, nely=8).to_dict()
    elif module == "designs.material":
        end = {"box": [[4, 0, 0], [4, 1, 1]]}
        table = {
            "mesh": {"grid": {"shape": [4, 1, 1], "cell_size": 1.0}},
            "material": {"nu": 0.3, "E_min": 0.1, "E_max": 10.0, "E_ref": 1.0},
            "fixed": {"vertices": {"box": [[0, 0, 0], [0, 1, 1]]}},
            "load_cases": [{"force_vertices": end, "force": [0, 0, -1.0], "target_vertices": end}],
            "ground_truth": {"E": [3.0, 3.0, 1.0, 1.0]},
        }
    elif module == "designs.stress":
        from designs.stress import lbracket

        table = lbracket(10).to_dict()
    elif module == "designs.twoscale":
        from designs.twoscale import cantilever

        table = cantilever(8, 4, gamut="analytic").to_dict()
    else:  # frequency and mass: every key has a default
        table = {}
    return {k: v for k, v in table.items() if v is not None}  # TOML has no null


@pytest.mark.slow
@pytest.mark.parametrize("module", READERS)
def test_config_reader_fuzz(module, tmp_path):
    """Problem.from_toml on a valid table with generated keys over the problem's own (wrong
    types, NaN, nesting, unknown keys): a Problem, or a TorchFEMError naming the key."""
    from torchfem.errors import TorchFEMError

    design = importlib.import_module(module)
    keys = config_keys(design.Problem)
    base = valid_table(module)
    path = tmp_path / "p.toml"
    outcomes = collections.Counter()

    @SEEDED
    @FUZZ
    @given(data=configs(keys))
    def one(data):
        path.write_text(to_toml({**base, **data}), encoding="utf-8")
        try:
            problem = design.Problem.from_toml(path)
        except (TorchFEMError, OSError) as exc:  # OSError: a file the table names is missing
            message = str(exc)
            assert "\n" not in message.strip() and message, message
            outcomes["refused"] += 1
        else:
            assert isinstance(problem, design.Problem)
            outcomes["built"] += 1

    one()
    # every example ran, and the tables drawn include valid ones as well as mistakes
    assert sum(outcomes.values()) == EXAMPLES, outcomes
    assert outcomes["refused"] > 0 and outcomes["built"] > 0, outcomes


@pytest.mark.parametrize("module", READERS)
def test_config_reader_bad_files(module, paths):
    """Missing, directory, empty, binary and broken files: a clear error, never a traceback."""
    from torchfem.errors import TorchFEMError

    design = importlib.import_module(module)
    for label in ("missing", "directory", "binary", "broken", "wrong_types"):
        with pytest.raises((TorchFEMError, FileNotFoundError)) as exc:
            design.Problem.from_toml(paths[label])
        assert Path(paths[label]).name in str(exc.value) or label == "wrong_types", exc.value
