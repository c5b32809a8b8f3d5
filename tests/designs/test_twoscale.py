"""designs.twoscale: problems, gradients, the Fig. 8 comparison, the S-beam, mapping back, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from designs import compliance
from designs.twoscale import (
    AnalyticGamut,
    Problem,
    Settings,
    TwoScaleModel,
    beam_s,
    builtin,
    cantilever,
    map_back,
    run,
)
from designs.twoscale.database import Database
from designs.twoscale.problems import s_curve
from designs.twoscale.sdf import load_gamut
from torchfem.errors import TorchFEMError

QUIET = Settings(progress=False, plot=False, map_back=False)


# ------------------------------------------------------------------ problems
def test_builtins_and_toml(tmp_path):
    p = cantilever(8, 4)
    assert p.shape == [8, 4] and len(p.loads) == 8
    forces = [ld.force[1] for ld in p.loads]
    assert np.isclose(sum(forces), -1.0) and np.all(np.diff(forces) < 0)  # grows along x
    s = beam_s(8, 4)
    assert s.objective == "target" and len(s.targets) == 16
    assert s_curve(0.0) == 0 and abs(s_curve(0.5)) < 1e-12
    assert max(s_curve(i / 400) for i in range(401)) == pytest.approx(1.0, abs=1e-4)
    (tmp_path / "p.toml").write_text('base = "beam-s"\nnelx = 12\nnely = 4\ngamut = "analytic"\n')
    q = Problem.from_toml(tmp_path / "p.toml")
    assert q.shape == [12, 4] and q.gamut == "analytic" and q.optimizer == "gcmma"
    assert Problem.from_dict(q.to_dict()) == q  # the TOML keys round-trip
    (tmp_path / "db.toml").write_text('base = "cantilever"\ngamut = "mine.npz"\n')
    assert Problem.from_toml(tmp_path / "db.toml").gamut == str(tmp_path / "mine.npz")


@pytest.mark.parametrize(
    "change, words",
    [
        ({"gamut": "cubic"}, "gamut"),
        ({"objective": "target"}, "needs targets"),
        ({"supports": []}, "no supports"),
        ({"volfrac": 1.5}, "volfrac"),
        ({"mu0": 1e5}, "mu0"),
    ],
)
def test_problem_errors(change, words):
    with pytest.raises(TorchFEMError) as exc:
        cantilever(8, 4).replace(**change)
    assert words in str(exc.value) and "\n" not in str(exc.value)


def test_builtin_errors():
    with pytest.raises(TorchFEMError, match="unknown problem"):
        builtin("bridge")
    with pytest.raises(TorchFEMError, match="nelx"):
        cantilever(1, 4)
    with pytest.raises(TorchFEMError, match="amplitude"):
        beam_s(8, 4, amplitude=-1.0)


# ------------------------------------------------------------------ gradients
@pytest.mark.parametrize("make", [cantilever, beam_s])
def test_gradcheck_objective_in_p(make):
    """The objective's gradient in the cells' properties p (adjoint of the per-cell C solve)."""
    model = TwoScaleModel(make(4, 2, gamut="2d-cubic", rmin=0.0), load_gamut("2d-cubic"))
    torch.manual_seed(0)
    lo, hi = model.lower, model.upper
    p = lo + (0.3 + 0.4 * torch.rand(model.n_cells, 4, dtype=torch.float64)) * (hi - lo)
    start = {"compliance": 1.0, "target_error": 1.0}

    def f(p):
        u = model.displacements(p)
        state = {"compliance": model.compliance(u), "mass": model.mass(p)}
        if model.problem.objective == "target":
            state["target_error"] = model.target_error(u)
        return model.objective(state, start)

    assert torch.autograd.gradcheck(f, (p.requires_grad_(True),), eps=1e-6, atol=1e-8, rtol=1e-5)


@pytest.mark.parametrize("constraint", ["projection", "al"])
def test_gradcheck_design_chain(constraint):
    """x -> filter -> (retraction) -> solve -> objective; the cells lie inside the analytic
    gamut (E < ρ³), where the retraction is the identity."""
    problem = beam_s(4, 2, gamut="analytic", rmin=1.2, constraint=constraint)
    model = TwoScaleModel(problem, AnalyticGamut())
    torch.manual_seed(1)
    x = torch.empty(model.n_cells, 2, dtype=torch.float64)
    x[:, 0] = 0.6 + 0.3 * torch.rand(model.n_cells)
    x[:, 1] = 0.05 + 0.1 * torch.rand(model.n_cells)
    assert bool((model.evaluate(x)["outside"] == 0).all())

    def f(x):
        state = model.evaluate(x)
        return model.objective(state, {"compliance": 1.0, "target_error": 1.0})

    assert torch.autograd.gradcheck(f, (x.requires_grad_(True),), eps=1e-6, atol=1e-8, rtol=1e-5)


def test_retraction_lands_on_the_gamut():
    """Points outside end inside (Φ ≤ 0; E − ρ³ is no signed distance, so its Newton steps
    may overshoot into it), points inside stay; on the cubic gamut's signed distance field
    most end on its boundary, the rest near it (the box clips their steps), and
    TwoScaleModel.feasible brings every one inside."""
    model = TwoScaleModel(cantilever(4, 2, gamut="analytic"), AnalyticGamut())
    q = torch.tensor([[0.5, 0.9, 0.3], [0.8, 0.2, 0.3], [0.3, 0.5, 0.3]], dtype=torch.float64)
    p, outside = model.retract(q)
    phi = model.phi(p)
    assert outside[1] == 0 and torch.equal(p[1], q[1])
    assert float(phi.max()) <= 1e-9
    cubic = TwoScaleModel(cantilever(4, 2), load_gamut("2d-cubic"))
    torch.manual_seed(2)
    q = cubic.lower + torch.rand(64, 4, dtype=torch.float64) * (cubic.upper - cubic.lower)
    outside = cubic.phi(q) > 0.01
    phi = cubic.phi(cubic.retract(q)[0])[outside]
    assert int(outside.sum()) > 20 and float(phi.abs().median()) <= 1e-4
    assert float(phi.max()) <= 0.02 and float(cubic.phi(cubic.feasible(q)).max()) <= 0


# ------------------------------------------------------------------ Fig. 8 at reduced size
@pytest.fixture(scope="module")
def fig8():  # 5 s on two free cores (3 min when others load them)
    """SIMP p = 3 (the compliance design, an independent code) and the two-scale design with
    the analytic and the cubic gamut, on the same 24 × 12 cantilever at half the mass."""
    tw = cantilever(24, 12, max_steps=20)
    simp = compliance.Problem(name="simp", shape=tw.shape, loads=tw.loads, supports=tw.supports,
                              volfrac=0.5, penal=3.0, filter="density", rmin=tw.rmin,
                              optimizer="mma", max_iter=100, tol=0.001, nu=tw.nu)  # fmt: skip
    ref = compliance.run(simp, compliance.Settings(progress=False, plot=False))
    out = {"simp": (ref.summary()["compliance"], ref.summary()["volume_fraction"])}
    for gamut in ("analytic", "2d-cubic"):
        r = run(tw.replace(gamut=gamut), QUIET)
        assert r.max_phi <= 1e-9
        out[gamut] = (r.compliance, r.mass)
    return out


def test_fig8_analytic_gamut_matches_simp(fig8):
    (c_simp, m_simp), (c, m) = fig8["simp"], fig8["analytic"]
    assert abs(m - m_simp) < 2e-3
    assert abs(c / c_simp - 1) < 0.03, fig8


def test_fig8_cubic_gamut_beats_simp(fig8):
    (c_simp, m_simp), (c, m) = fig8["simp"], fig8["2d-cubic"]
    assert abs(m - m_simp) < 2e-3
    assert c < 0.99 * c_simp, fig8


# ------------------------------------------------------------------ Fig. 10 at reduced size
def test_beam_s_bends_towards_the_s():
    r = run(beam_s(24, 6, max_steps=4), QUIET)
    start = r.history["target_error"][0]
    assert r.target_error < 0.5 * start, r.history["target_error"]
    # the top edge rises over the first half and falls over the second, as the target
    uy = r.displacement[:, -1, 1]
    assert uy[6] > 0 > uy[18]


# ------------------------------------------------------------------ mapping back
def _database(r: int = 8) -> Database:
    """Cells of crosses of every bar width and their half shifts, with properties that grow
    with the density (E = ρ², G = ρ²/3): enough to map and tile."""
    from fabrication import builtin_library

    lib = builtin_library(dim=2, resolution=r, families=("cross", "box_frame"))
    rho = lib.tiles.reshape(len(lib), -1).mean(1)
    props = np.stack([rho, rho**2, np.full_like(rho, 0.3), rho**2 / 3], 1)
    return Database(lib.tiles, props)


def test_map_back_tiles_and_writes_stl(tmp_path):
    from designs.twoscale.sdf import GamutSDF

    db = _database()
    gamut = GamutSDF.from_database(db)
    rho = torch.linspace(0.3, 0.9, 6, dtype=torch.float64).repeat(3)
    p = torch.stack([rho, rho**2, torch.full_like(rho, 0.3), rho**2 / 3], 1)
    m = map_back(p, (6, 3), gamut, db, Settings(candidates=4, depth=2, voxel_size=0.5))
    assert m.voxels.shape == (48, 24) and m.voxel_count == 48 * 24
    assert m.mismatch_after <= m.mismatch_before
    assert m.stl_names() == ["stiff.stl"]
    report = m.write_stl(tmp_path / "stiff.stl", "stiff.stl")
    assert report["watertight"] and (tmp_path / "stiff.stl").stat().st_size > 0
    chosen = db.properties[m.database_index.ravel(), 0]
    assert np.abs(chosen - rho.numpy().reshape(6, 3).ravel()).max() < 0.2


def test_run_writes_the_result_directory(tmp_path):
    r = run(cantilever(8, 4, max_steps=2), Settings(progress=False, depth=2), out=tmp_path)
    names = {"result.npz", "result.json", "properties.png", "microstructure.png", "stiff.stl"}
    assert names <= set(r.files)
    meta = json.loads((tmp_path / "result.json").read_text())
    assert meta["design"] == "twoscale" and meta["summary"]["voxels"] == 8 * 4 * 16**2
    assert meta["summary"]["mismatch_after"] <= meta["summary"]["mismatch_before"]
    with np.load(tmp_path / "result.npz") as data:
        assert data["properties"].shape == (8, 4, 4) and data["tile_index"].shape == (8, 4)
    summary = r.summary()
    assert summary["max_phi"] <= 1e-9 and summary["iterations"] == 10


# ------------------------------------------------------------------ CLI
def test_cli_json(tmp_path, capsys):
    from cli.main import main

    argv = ["run", "twoscale", "--gamut", "analytic", "--problem", "beam-s", "--nelx", "8",
            "--nely", "4", "--max-steps", "1", "--no-progress", "--out", str(tmp_path),
            "--json"]  # fmt: skip
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    for key in ("objective", "max_phi", "mismatch_before", "mismatch_after", "voxels", "time_s"):
        assert key in report
    assert (tmp_path / "deformed.png").is_file()


@pytest.mark.parametrize(
    "extra",
    [
        ["--gamut", "nope"],
        ["--gamut", "missing.npz"],
        ["--problem", "bridge"],
        ["--nelx", "-3"],
        ["--volfrac", "nan"],
    ],
)
def test_cli_errors(tmp_path, capsys, extra):
    from cli.main import main

    with pytest.raises(SystemExit) as exc:
        main(["run", "twoscale", *extra, "--max-steps", "1", "--out", str(tmp_path / "o")])
    assert exc.value.code != 0
    err = capsys.readouterr().err.strip()
    assert err and "\n" not in err and "Traceback" not in err


# ------------------------------------------------------------------ the example
def test_example_writes_a_printable_beam(tmp_path):
    """docs/examples/plot_twoscale_beam.py at 16 × 4 cells: the loop lowers the target error,
    every cell lies in the gamut, the tiling lowers the mismatch, the STL is watertight."""
    from helpers import EXAMPLES, run_example

    source = (EXAMPLES / "plot_twoscale_beam.py").read_text().split('"""', 2)[2]
    lines = [ln for ln in source.splitlines() if ln.strip() and not ln.strip().startswith("#")]
    assert len(lines) < 50
    proc = run_example("plot_twoscale_beam.py", tmp_path, MPLBACKEND="Agg")
    first, second = proc.stdout.strip().splitlines()[-2:]
    assert float(first.split("target error ")[1].split(",")[0]) < 0.5
    assert float(first.split("max phi ")[1]) <= 1e-9
    before, after = (int(v) for v in second.split("mismatch ")[1].split(" voxels")[0].split(" -> "))
    assert after < before and "watertight True, 1 body" in second
    assert (tmp_path / "beam.stl").stat().st_size > 0


def test_resume_continues_the_run(tmp_path):
    """A run stopped after one step and resumed to two equals a run of two steps."""
    problem = cantilever(8, 4, gamut="analytic")
    run(problem.replace(max_steps=1), QUIET, out=tmp_path / "a")
    resumed = run(problem.replace(max_steps=2), QUIET, out=tmp_path / "a", resume=True)
    straight = run(problem.replace(max_steps=2), QUIET)
    assert resumed.resumed_from == 5 and resumed.iterations == 10
    assert resumed.history["compliance"] == pytest.approx(straight.history["compliance"])
    assert resumed.compliance == pytest.approx(straight.compliance, rel=1e-10)
