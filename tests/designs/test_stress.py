"""designs.stress: PolyStress's L-bracket at reduced size against its published volume, the
thresholded check by a fresh solve, the aggregate's gradient against finite differences,
compliance with a stress limit, 3D, resume, the command line and the example."""

import json

import numpy as np
import pytest
import torch
from helpers import EXAMPLES, run_example, usage_error

from cli.main import main
from designs.stress import Problem, Settings, StressFunctions, StressModel, lbracket, lshape, run
from torchfem.errors import TorchFEMError

QUIET = Settings(progress=False, plot=False)
POLYSTRESS_VOLUME = 0.33  # 50,176 Q4, Giraldo-Londoño & Paulino 2021, Fig. 8


@pytest.fixture(scope="module")
def bracket():
    """PolyStress's L-bracket on 48 × 48 cells (1,475 in the L), their settings throughout."""
    return run(lbracket(48), QUIET)


def test_lbracket_reaches_polystress_volume_at_the_limit(bracket):
    """PolyStress's own criterion, on the relaxed design: every cell within 1 % of the limit, at
    their volume (within 5 % here: 48 cells per side, not 280). The thresholded design's stress
    (a fresh solve) is reported beside it, and held to what it is now."""
    s = bracket.summary()
    assert s["max_von_mises"] <= 101.0
    assert abs(s["volume_fraction"] - POLYSTRESS_VOLUME) <= 0.05 * POLYSTRESS_VOLUME
    assert abs(s["volume_fraction_thresholded"] - s["volume_fraction"]) < 0.02
    assert s["max_von_mises_thresholded"] <= 112.0
    assert s["corrections"] == 0 and s["lowest_limit"] == 100.0
    assert float(np.nanmax(np.where(bracket.outside, bracket.density, 0.0))) == 0.0


def test_corrections_bring_the_outline_to_the_limit():
    """Lowering the limits where the design's smooth outline (a fresh solve) is over σ_lim
    brings it within 1 % of the limit at 100 cells per side, for 6 % more volume (0.337
    against PolyStress's 0.33); the outline's stress is reported beside the thresholded
    voxels' (a staircase reads more, see test_stress_checks.py)."""
    corrected = run(lbracket(100, corrections=6), QUIET)
    s = corrected.summary()
    assert corrected.corrections[0]["max_von_mises_contour"] >= 1.05 * 100.0  # before any
    assert s["max_von_mises_contour"] <= 1.01 * 100.0 and s["contour_within_limit"]
    assert abs(s["volume_fraction"] - POLYSTRESS_VOLUME) <= 0.025 * POLYSTRESS_VOLUME
    assert 0 < len(corrected.corrections) <= 6 and s["lowest_limit"] < 100.0


def test_aggregate_gradient_matches_finite_differences():
    """d(p-norm of relaxed stresses)/dx through filter, projection and the adjoint solve, against
    central differences for a few cells."""
    problem = lbracket(16, formulation="compliance", method="pnorm", beta_start=2.0)
    model = StressModel(problem)
    x0 = 0.3 + 0.5 * torch.rand(model.n_vars, dtype=torch.float64, generator=torch.Generator())
    x = x0.clone().requires_grad_(True)
    f = StressFunctions(model, x)

    def aggregate(z):
        with torch.no_grad():
            x.copy_(z)
        f0, g = f.closure()
        return g[1]

    value = aggregate(x0)
    (grad,) = torch.autograd.grad(value, x)
    h = 1e-6
    for i in (3, 40, 77, 120):
        e = torch.zeros_like(x0)
        e[i] = h
        fd = (float(aggregate(x0 + e).detach()) - float(aggregate(x0 - e).detach())) / (2 * h)
        assert abs(float(grad[i]) - fd) <= 1e-6 * max(1.0, abs(fd)), (i, float(grad[i]), fd)


@pytest.fixture(scope="module")
def stiffest():
    """The stiffest L-bracket at 35 % volume, no stress limit (an aggregate far above it)."""
    problem = lbracket(40, formulation="compliance", volfrac=0.35, method="pnorm",
                       sigma_allow=1e6, max_steps=40)  # fmt: skip
    return run(problem, QUIET)


def test_a_stress_limit_removes_the_corner_peak(stiffest):
    """The stiffest design concentrates its stress at the re-entrant corner; with a limit 20 %
    under that peak, the thresholded design (a fresh solve) stays within 1 % of the limit at the
    same volume."""
    limit = 0.8 * stiffest.max_von_mises_thresholded
    common = dict(formulation="compliance", volfrac=0.35, method="pnorm", max_steps=40,
                  corrections=4)  # fmt: skip
    limited = run(lbracket(40, sigma_allow=limit, **common), QUIET)
    assert limited.max_von_mises_thresholded <= 1.01 * limit
    assert abs(limited.volume_fraction - 0.35) < 0.01


def test_least_maximum_stress_at_a_volume(stiffest):
    """At the stiffest design's volume, the least maximum stress (bisection on the volume
    formulation's limit) removes the corner's peak: its thresholded stress is well under the
    stiffest design's."""
    strong = run(lbracket(40, formulation="stress", volfrac=0.35), QUIET)
    assert abs(strong.volume_fraction - 0.35) <= 0.005
    assert strong.max_von_mises <= 1.01 * strong.problem.sigma_allow
    assert strong.max_von_mises_thresholded < 0.85 * stiffest.max_von_mises_thresholded
    assert strong.problem.formulation == "stress" and strong.history["bisection"]


def test_bisection_brackets_the_volume(tmp_path):
    """From a first guess far off, the limit is bracketed by factors of two and bisected; the
    trials' volumes fall as the limit grows, and the pick is the least limit within volfrac."""
    problem = lbracket(24, formulation="stress", volfrac=0.3, sigma_allow=400.0,
                       bisection_runs=5, max_steps=40)  # fmt: skip
    result = run(problem, QUIET, out=tmp_path)
    trials = result.history["bisection"]
    assert trials[0]["sigma_allow"] == 400.0 and trials[1]["sigma_allow"] == 200.0
    by_sigma = sorted(trials, key=lambda t: t["sigma_allow"])
    assert by_sigma[0]["volume_fraction"] > by_sigma[-1]["volume_fraction"]
    fits = [t for t in trials if t["volume_fraction"] <= 0.3 + 0.005]
    assert result.problem.sigma_allow == min(t["sigma_allow"] for t in fits)
    assert (tmp_path / "result.json").is_file()


def test_3d_lbracket_runs_on_the_grid():
    result = run(lbracket(12, nelz=3, max_steps=2), QUIET)
    assert result.density.shape == (12, 12, 3) and result.iterations == 10
    assert np.isfinite(result.max_von_mises) and result.max_von_mises_thresholded > 0


def test_resume_repeats_an_uninterrupted_run(tmp_path):
    problem = lbracket(16, max_steps=6)
    straight = run(problem, QUIET)
    settings = Settings(progress=False, plot=False, checkpoint_every=1)
    run(problem.replace(max_steps=3), settings, out=tmp_path)
    resumed = run(problem, settings, out=tmp_path, resume=True)
    assert resumed.resumed_from == 15  # three steps of five MMA iterations
    np.testing.assert_array_equal(resumed.density, straight.density)
    assert resumed.history == straight.history


def test_problem_errors():
    with pytest.raises(TorchFEMError, match="met by void"):
        lbracket(16, method="pnorm")
    with pytest.raises(TorchFEMError, match="met by void"):
        lbracket(16, formulation="stress", method="ks")
    with pytest.raises(TorchFEMError, match="sigma_allow"):
        lbracket(16, sigma_allow=-1.0)
    with pytest.raises(TorchFEMError, match="nelx"):
        lbracket(3)
    with pytest.raises(TorchFEMError, match="no supports"):
        Problem(loads=lshape(10).loads)


def test_cli_json_and_toml(tmp_path, capsys):
    toml = tmp_path / "p.toml"
    toml.write_text('base = "lshape"\nnelx = 24\nmax_steps = 12\n')
    argv = ["run", "stress", "--problem", str(toml), "--sigma-allow", "50", "--out"]
    assert main([*argv, str(tmp_path / "out"), "--json", "--no-progress"]) == 0
    report = json.loads(capsys.readouterr().out)
    for key in ("volume_fraction", "max_von_mises", "max_von_mises_thresholded", "sigma_allow",
                "max_von_mises_contour", "iterations", "converged", "time_s"):  # fmt: skip
        assert key in report
    assert report["sigma_allow"] == 50 and report["problem"] == "lshape"
    meta = json.loads((tmp_path / "out" / "result.json").read_text())
    assert meta["design"] == "stress" and "thresholded_von_mises" in meta["fields"]
    assert "contour_von_mises" in meta["fields"]
    assert (tmp_path / "out" / "stress.png").stat().st_size > 10_000
    assert main(["export", str(tmp_path / "out"), "--svg", str(tmp_path / "part.svg")]) == 0


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--problem", "bracket"], "choose one of lbracket, lshape or a .toml file"),
        (["--sigma-allow", "-5"], "sigma_allow"),
        (["--method", "nope"], "invalid choice"),
        (["--problem", "missing.toml"], "missing.toml"),
    ],
)
def test_cli_mistakes_end_in_one_line(capsys, tmp_path, argv, words):
    err = usage_error(capsys, ["run", "stress", *argv, "--out", str(tmp_path / "o")])
    assert words in err and len(err.strip().splitlines()) == 1


def test_example_script(tmp_path):
    """docs/examples/plot_stress_lbracket.py: PolyStress's loop written by a user (and its
    picture), under 40 lines."""
    source = (EXAMPLES / "plot_stress_lbracket.py").read_text().split('"""', 2)[2]
    lines = [ln for ln in source.splitlines() if ln.strip() and not ln.strip().startswith("#")]
    assert len(lines) < 40
    proc = run_example("plot_stress_lbracket.py", tmp_path)
    line = proc.stdout.strip().splitlines()[-1]
    volume = float(line.split("volume fraction ")[1].split(",")[0])
    peak = float(line.split("von Mises ")[1].split(" MPa")[0])
    assert 0.25 < volume < 0.4 and peak < 102
