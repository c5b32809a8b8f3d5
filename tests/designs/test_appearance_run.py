"""End-to-end checks of designs.appearance: the α sweep of paper 001 (Fig. 6), the result
directory and its files, the CLI and the docs example."""

import json
import re
from dataclasses import replace

import numpy as np
import pytest
from helpers import run_example

from cli.main import main
from designs.appearance import Settings, builtin, compliance_reference, run

# two levels of 8x4 and 16x8 cells, N = 5: the whole flow in seconds
TINY = Settings(delta=2, levels=2, iterations=[4, 2], copt_iterations=[10, 5], progress=False)


@pytest.mark.slow
def test_alpha_sweep_respects_the_bound_and_trades_compliance_for_appearance():
    """Paper Fig. 6: α = 1.0, 1.2, 1.5, 2.0 on one bridge. Every result satisfies
    C <= α C_opt (1 + 1e-3), and the appearance energy decreases strictly as α grows.
    Measured: C/C_opt 0.996, 1.195, 1.472, 1.975; A = 942, 687, 648, 574; C_opt shape 1539.
    (With the barrier subproblem solver the α = 1.5 run stopped at C/C_opt = 1.44 and α = 2
    came out 1 % worse; with the exact dual subproblem solution each run uses its budget. The
    values are path dependent at the 10 % level, the ordering is not.)"""
    problem = builtin(
        "bridge", nelx=48, nely=24, exemplar="cells", exemplar_size=64, exemplar_feature=10
    )
    settings = Settings(
        delta=2, iterations=[20, 10, 5], copt_iterations=[40, 20, 10], progress=False
    )
    ref = compliance_reference(problem, settings)
    runs = []
    for alpha in (1.0, 1.2, 1.5, 2.0):
        res = run(problem, replace(settings, alpha=alpha), reference=ref)
        assert res.compliance <= alpha * res.c_opt * (1 + 1e-3), (alpha, res.compliance_ratio)
        assert res.volume_fraction <= problem.volfrac * (1 + 2e-3)
        runs.append(res)
    energies = [r.appearance_energy for r in runs]
    assert all(b < a for a, b in zip(energies, energies[1:], strict=False)), energies
    assert energies[-1] < 0.8 * energies[0], energies
    assert energies[1] < runs[0].appearance_energy_c_opt, energies


@pytest.mark.slow
def test_small_run_writes_result_directory_panel_and_cut_files(tmp_path):
    problem = builtin(
        "bridge", nelx=16, nely=8, exemplar="cells", exemplar_size=24, exemplar_feature=6
    )
    res = run(problem, TINY, out=tmp_path / "r")
    assert res.compliance <= res.c_max * (1 + 1e-3)
    assert res.density.shape == (16, 8) and res.matches.shape == (16, 8, 2)
    assert len(res.history["appearance"]) == sum(res.iterations_per_level)
    meta = json.loads((tmp_path / "r" / "result.json").read_text())
    assert meta["design"] == "appearance" and meta["format_version"] == 1
    for key in ("compliance", "c_opt", "c_max", "appearance_energy", "volume_fraction"):
        assert key in meta["summary"]
    npz = np.load(tmp_path / "r" / "result.npz")
    assert npz["density"].shape == (16, 8) and npz["matches"].shape == (16, 8, 2)
    assert (tmp_path / "r" / "panel.png").read_bytes()[:4] == b"\x89PNG"
    from fabrication import cut_paths

    assert cut_paths(res.density, res.anchors).n_contours >= 1
    assert "<svg" in (tmp_path / "r" / "shape.svg").read_text()
    assert (tmp_path / "r" / "shape.dxf").exists()
    assert set(res.files) == {"result.npz", "result.json", "panel.png", "shape.svg", "shape.dxf"}


class _Stop(Exception):
    pass


@pytest.mark.parametrize("stop", [1, 3, 6])  # after C_opt only, within level 0, on level 1
def test_a_resumed_run_ends_where_an_uninterrupted_one_ends(tmp_path, stop):
    """A run stopped after iteration ``stop - 1`` (its last checkpoint) and resumed repeats the
    straight run bit for bit: level 0 has 4 iterations, so stop 6 resumes on level 1."""
    problem = builtin(
        "bridge", nelx=16, nely=8, exemplar="cells", exemplar_size=24, exemplar_feature=6
    )
    settings = replace(TINY, checkpoint_every=1, plot=False, cut=False)
    straight = run(problem, settings)

    def interrupt(iteration, x, info):
        if iteration == stop:
            raise _Stop

    with pytest.raises(_Stop):
        run(problem, settings, out=tmp_path, callback=interrupt)
    resumed = run(problem, settings, out=tmp_path, resume=True)
    assert resumed.resumed_from == stop - 1
    assert resumed.history == straight.history
    np.testing.assert_array_equal(resumed.density, straight.density)
    np.testing.assert_array_equal(resumed.matches, straight.matches)
    assert resumed.summary()["appearance_energy"] == straight.summary()["appearance_energy"]
    assert resumed.c_opt_per_level == straight.c_opt_per_level


def _cli(capsys, *args):
    try:
        code = main(["run", "appearance", *args])
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


FAST = ["--nelx", "16", "--nely", "8", "--delta", "2", "--levels", "2", "--iterations", "3,2"]


@pytest.mark.slow
def test_cli_json(tmp_path, capsys):
    code, out, err = _cli(
        capsys, "--exemplar", "grid", "--exemplar-size", "24", *FAST,
        "--out", str(tmp_path / "o"), "--json",
    )  # fmt: skip
    assert code == 0, err
    d = json.loads(out)
    keys = {
        "compliance", "c_opt", "c_max", "alpha", "appearance_energy",
        "appearance_energy_c_opt", "volume_fraction", "iterations_per_level", "time_s",
    }  # fmt: skip
    assert keys <= set(d)
    assert d["c_max"] == pytest.approx(1.2 * d["c_opt"])
    assert d["compliance"] <= d["c_max"] * (1 + 1e-3)


def test_cli_errors(tmp_path, capsys):
    out = ["--out", str(tmp_path / "o")]
    code, _, err = _cli(capsys, "--exemplar", str(tmp_path / "nope.png"), *out)
    assert code == 2 and "neither a built-in pattern" in err
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"garbage")
    code, _, err = _cli(capsys, "--exemplar", str(bad), *out)
    assert code == 2 and "cannot read exemplar" in err
    code, _, err = _cli(capsys, "--exemplar-size", "40", *out)  # 40/4 = 10 < 15 at level 0
    assert code == 2 and "smaller than the 15x15 neighbourhood" in err
    code, _, err = _cli(capsys, "--alpha", "0.8", *out)
    assert code == 2 and "alpha must be >= 1" in err
    code, _, err = _cli(capsys, "--vmin", "0.5", "--volfrac", "0.3", *out)
    assert code == 2 and "must not exceed" in err
    cfg = tmp_path / "p.toml"
    cfg.write_text("shape = [32, 16]\n[[loads]]\nbox = [[0, 1], [1, 1]]\nforce = [0, -1]\n")
    code, _, err = _cli(capsys, "--config", str(cfg), *out)
    assert code == 2 and "no supports" in err


@pytest.mark.slow
def test_docs_example_runs_small(tmp_path):
    run_example("plot_appearance_bridge.py", tmp_path / "ex")
    for kind in ("cells", "sponge"):  # one result directory per exemplar
        assert (tmp_path / "ex" / kind / "shape.svg").exists()
        assert (tmp_path / "ex" / kind / "panel.png").exists()


@pytest.mark.slow
def test_weighted_sum_example_runs_small(tmp_path):
    """Paper Fig. 5 panel script: the blend A + λ C at several λ against the constrained form."""
    run_example("appearance_weighted_sum.py", tmp_path, timeout=900)
    assert (tmp_path / "appearance_weighted_sum.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_scenarios_example_runs_small(tmp_path):
    """Paper Figs. 7, 11, 12: shelf, phone stand and self-weight arch, two exemplars each; the
    script prints C/C_opt per run and writes the panel."""
    p = run_example("plot_appearance_scenarios.py", tmp_path, timeout=1200)
    assert (tmp_path / "appearance_scenarios.png").read_bytes()[:4] == b"\x89PNG"
    ratios = [float(v) for v in re.findall(r"C/C_opt ([0-9.]+)", p.stdout)]
    assert len(ratios) == 6 and max(ratios) <= 1.2 * (1 + 2e-3), p.stdout
