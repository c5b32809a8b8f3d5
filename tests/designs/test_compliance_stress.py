"""A stress limit in the compliance design (``sigma_allow`` and the stress design's keys): the
L-bracket under a limit below its unconstrained stress, the unchanged default, the refusals,
the checkpoint, the CLI and TOML."""

import json

import pytest
import torch
from helpers import usage_error

from cli.main import main
from designs.compliance import ComplianceModel, Load, Problem, Settings, lbracket, mbb, run
from designs.stress import StressConstraint, thresholded_stress
from torchfem.errors import TorchFEMError

N = 30
QUIET = Settings(progress=False, plot=False)


def bracket(**overrides) -> Problem:
    """The 30x30 L-bracket with its tip load spread over the arm's end (4 nodes, total 1): a
    point load's cell carries a stress no design can lower (measured 2.04 at the node of the
    built-in, above every other cell), so a limit below it would be infeasible."""
    ay = round(0.4 * N)
    load = Load(force=[0.0, -1.0], box=[[N, ay - 3], [N, ay]], total=True)
    return lbracket(N, N, optimizer="mma", filter="density", max_iter=80, loads=[load],
                    **overrides)  # fmt: skip


def design_stress(problem: Problem, density) -> tuple[float, float]:
    """The largest relaxed stress of a result's physical density (η and σ depend on x_phys
    only, so a filter-free domain at x = x_phys measures it) and its thresholded stress."""
    domain = ComplianceModel(problem.replace(filter="none", sigma_allow=None))
    x_phys = torch.as_tensor(density.reshape(-1))
    relaxed = StressConstraint(domain, 1.0).max_stress(domain.design(x_phys))
    return relaxed, thresholded_stress(domain, x_phys)["max_von_mises"]


@pytest.fixture(scope="module")
def free():
    result = run(bracket(), QUIET)
    return result, *design_stress(bracket(), result.density)


def test_the_limit_holds_and_costs_compliance(free):
    """Measured (30x30, 80 MMA iterations): unconstrained max relaxed stress 1.815, thresholded
    1.59, compliance 175.6; under σ_allow = 0.85 x 1.815 = 1.543 the final max relaxed stress is
    1.014 σ_allow, thresholded 0.85 σ_allow, compliance 191.8 (+9 %). (σ_allow = 0.7 x 1.815
    ends 1.20 σ_allow above: the re-entrant corner's cell, capped at density 0.85 by the filter
    across the passive void, keeps the largest stress.)"""
    res0, relaxed0, thresholded0 = free
    sigma = 0.85 * relaxed0
    res = run(bracket(sigma_allow=sigma), QUIET)
    s = res.summary()
    assert s["sigma_allow"] == sigma
    assert s["max_stress"] <= 1.05 * sigma, s["max_stress"] / sigma
    # the constraint acts: the unconstrained design is 1/0.85 = 1.18 σ_allow
    assert relaxed0 > 1.15 * sigma
    assert s["max_stress_thresholded"] <= 0.95 * sigma, s["max_stress_thresholded"] / sigma
    assert thresholded0 > s["max_stress_thresholded"] * 1.1
    # the reported numbers are the design's own
    relaxed, thresholded = design_stress(res.problem, res.density)
    assert s["max_stress"] == pytest.approx(relaxed, rel=1e-9)
    assert s["max_stress_thresholded"] == pytest.approx(thresholded, rel=1e-9)
    assert s["compliance"] > 1.05 * res0.summary()["compliance"]
    assert abs(s["volume_fraction"] - 0.4) < 2e-3
    h = res.history["max_stress"]
    assert len(h) == res.iterations and h[0] > 3 * sigma  # the grey start is far over


def test_default_problems_are_unchanged(free):
    res0 = free[0]
    assert "max_stress" not in res0.history and "max_stress" not in res0.summary()
    assert res0.stress is None
    record = res0.to_result()
    assert not {"sigma_allow", "stress_method", "pnorm_p"} & set(record.problem)
    # a stress key away from its default is kept (so replace() keeps it)
    p = bracket(stress_method="ks")
    assert p.to_dict()["stress_method"] == "ks"
    assert p.replace(sigma_allow=1.0).stress_method == "ks"


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"optimizer": "oc", "filter": "density"}, "OC cannot take"),
        ({"optimizer": "mma", "filter": "sensitivity"}, "sensitivity filter"),
    ],
)
def test_refusals(overrides, message):
    with pytest.raises(TorchFEMError, match=message):
        mbb(12, 4, sigma_allow=1.0, **overrides)
    mbb(12, 4, **overrides)  # fine without a limit


def test_ks_epsilon_gcmma_and_several_load_cases_run():
    """Every key reaches the constraint: KS with ε-relaxation under GCMMA, two load cases (the
    limit binds the larger stress of both)."""
    loads = [
        Load(force=[0.0, -1.0], box=[[12, 4], [12, 4]]),
        Load(force=[0.0, 1.0], box=[[12, 0], [12, 0]], case=1),
    ]
    p = mbb(12, 4, optimizer="gcmma", filter="density", max_iter=6, sigma_allow=2.0,
            stress_method="ks", ks_rho=30.0, stress_relaxation="epsilon", loads=loads)  # fmt: skip
    res = run(p, QUIET)
    assert len(res.history["max_stress"]) == 6 and len(res.history["case_compliance"]) == 6
    domain = ComplianceModel(p)
    limit = StressConstraint(domain, 2.0, method="ks", rho=30.0, relaxation="epsilon")
    assert limit.measure(domain.initial()).shape == (2 * domain.mesh.n_cells,)
    assert res.summary()["max_stress"] > 0


def test_a_resumed_run_ends_where_an_uninterrupted_one_ends(tmp_path):
    load = Load(force=[0.0, -1.0], box=[[16, 4], [16, 6]], total=True)
    p = lbracket(16, 16, optimizer="mma", filter="density", max_iter=8, loads=[load],
                 sigma_allow=1.6)  # fmt: skip
    settings = Settings(progress=False, plot=False, checkpoint_every=1)
    full = run(p, settings)

    class Stop(Exception):
        """Ends the run at a chosen iteration, as a kill would."""

    def stop(it, x, info):
        if it == 4:
            raise Stop

    with pytest.raises(Stop):
        run(p, settings, out=tmp_path / "r", callback=stop)
    resumed = run(p, settings, out=tmp_path / "r", resume=True)
    assert resumed.resumed_from == 3  # the callback of iteration 4 stopped it before its save
    assert resumed.history["max_stress"] == full.history["max_stress"]
    assert resumed.summary()["max_stress"] == full.summary()["max_stress"]


def test_cli_and_toml(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["run", "compliance", "--help"])
    assert "--sigma-allow" in capsys.readouterr().out
    args = ["run", "compliance", "--problem", "lbracket", "--nelx", "16", "--nely", "16",
            "--optimizer", "mma", "--filter", "density", "--max-iter", "6",
            "--sigma-allow", "3.0", "--stress-method", "ks", "--out", str(tmp_path / "c"),
            "--no-progress", "--no-plot", "--json"]  # fmt: skip
    assert main(args) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["sigma_allow"] == 3.0 and report["max_stress"] > 0
    assert report["max_stress_thresholded"] > 0
    meta = json.loads((tmp_path / "c" / "result.json").read_text())
    assert meta["problem"]["sigma_allow"] == 3.0 and meta["problem"]["stress_method"] == "ks"
    assert len(meta["history"]["max_stress"]) == 6
    toml = tmp_path / "p.toml"
    toml.write_text(
        'base = "lbracket"\nshape = [16, 16]\noptimizer = "mma"\nfilter = "density"\n'
        'sigma_allow = 2.5\nstress_relaxation = "stiffness"\npnorm_p = 12\n'
    )
    p = Problem.from_toml(toml)
    assert (p.sigma_allow, p.stress_relaxation, p.pnorm_p) == (2.5, "stiffness", 12.0)
    err = usage_error(capsys, ["run", "compliance", "--config", str(toml), "--optimizer", "oc",
                               "--out", str(tmp_path / "e")])  # fmt: skip
    assert "OC cannot take" in err and "Traceback" not in err and len(err.splitlines()) == 1
