"""Compliance design features: passive regions, symmetry, self-weight, load cases, masks,
TOML problems, checkpoints and the result directory."""

import json

import numpy as np
import pytest
import torch

from designs.compliance import (
    ComplianceModel,
    Load,
    Problem,
    Settings,
    Support,
    bridge,
    builtin,
    cantilever,
    lbracket,
    mbb,
    run,
)
from torchfem import Elasticity, Grid, Isotropic, TorchFEMError

QUIET = Settings(progress=False, plot=False)


def test_passive_regions_stay_fixed():
    r = run(lbracket(20, 20).replace(max_iter=8), QUIET)
    void = np.zeros((20, 20), bool)
    void[8:, 8:] = True
    assert np.all(r.density[void] == 0.0)
    assert np.array_equal(r.passive_void, void)
    assert r.density[~void].max() > 0.5
    b = run(bridge(24, 8).replace(max_iter=8), QUIET)
    assert np.all(b.density[:, -1] == 1.0) and b.passive_solid[:, -1].all()


def test_symmetry_reduction_is_exact_and_matches_the_full_run():
    half = run(bridge(24, 8, symmetry=["x"]).replace(max_iter=12), QUIET)
    full = run(bridge(24, 8).replace(max_iter=12), QUIET)
    assert half.summary()["n_design_variables"] == 12 * 7  # the deck row is passive
    np.testing.assert_allclose(half.density, half.density[::-1], rtol=0, atol=1e-14)
    # the symmetric full problem stays symmetric to round-off and follows the same path
    np.testing.assert_allclose(full.density, full.density[::-1], atol=1e-9)
    np.testing.assert_allclose(full.history["compliance"], half.history["compliance"], rtol=1e-9)
    np.testing.assert_allclose(full.density, half.density, atol=1e-8)


def test_quarter_symmetry_3d():
    p = Problem(
        shape=[6, 4, 6],
        loads=[Load(force=[0, -1, 0], box=[[3, 4, 3], [3, 4, 3]])],
        supports=[Support(box=[[0, 0, 0], [6, 0, 6]], dofs="xyz")],
        symmetry=["x", "z"],
        filter="density",
        volfrac=0.3,
    )
    r = run(p.replace(max_iter=3), QUIET)
    d = r.density
    assert r.summary()["n_design_variables"] == 3 * 4 * 3
    np.testing.assert_allclose(d, d[::-1], rtol=0, atol=1e-14)
    np.testing.assert_allclose(d, d[:, :, ::-1], rtol=0, atol=1e-14)


def self_weight_problem(**kw):
    return Problem(
        shape=[8, 4],
        supports=[Support(box=[[0, 0], [0, 0]], dofs="xy"), Support(box=[[8, 0], [8, 0]])],
        loads=[Load(force=[0.0, -0.2], box=[[4, 4], [4, 4]])],
        self_weight=0.5,
        interpolation="pedersen",
        filter="density",
        rmin=1.5,
        optimizer="mma",
        vmin=0.2,
        volfrac=0.6,
        **kw,
    )


def test_self_weight_gradient_gradcheck():
    """Design-dependent loads: dc/dx includes 2 uᵀ ∂f/∂x (checked against finite differences)."""
    model = ComplianceModel(self_weight_problem())
    x = (torch.rand(model.n_vars) * 0.8 + 0.1).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda v: model.evaluate(v)["compliance"], (x,))
    # the self-weight is −g x_e V_e spread over the cell's nodes, along −y
    f = model.forces(model.physical(x.detach())[0])
    total = f.reshape(-1, 2).sum(0)
    expected_y = -0.2 - 0.5 * float(model.physical(x.detach())[0].sum())
    torch.testing.assert_close(total, torch.tensor([0.0, expected_y]))


def test_self_weight_run_respects_both_volume_bounds():
    r = run(self_weight_problem(max_iter=7), QUIET)
    v = r.history["volume_fraction"][-1]
    assert 0.2 - 1e-4 <= v <= 0.6 + 1e-4
    assert r.history["compliance"][-1] < r.history["compliance"][0]


def test_load_cases_sum_of_separate_compliances():
    p = cantilever(
        12,
        4,
        loads=[
            Load(force=[0, -1], box=[[12, 0], [12, 0]], case=0),
            Load(force=[1, 0], box=[[12, 4], [12, 4]], case=1),
        ],
        case_weights=[1.0, 2.0],
    )
    model = ComplianceModel(p)
    x = torch.rand(model.n_vars) * 0.5 + 0.3
    ev = model.evaluate(x)
    E = model.stiffness(model.physical(x)[1])
    refs = []
    for force, at in (([0, -1], [12, 0]), ([1, 0], [12, 4])):
        el = Elasticity(Grid((12, 4)), Isotropic(E=1.0, nu=0.3))
        el.fix(box=([0, 0], [0, 4]))
        el.add_force(box=(at, at), force=force)
        refs.append(float(el.solve(E).compliance()))
    np.testing.assert_allclose(ev["cases"], refs, rtol=1e-12)
    assert float(ev["compliance"]) == pytest.approx(refs[0] + 2 * refs[1], rel=1e-12)
    r = run(p.replace(max_iter=3), QUIET)
    assert np.array(r.history["case_compliance"]).shape == (3, 2)


def test_supports_and_loads_from_masks(tmp_path):
    nodes = np.zeros((13, 5), bool)
    nodes[0, :] = True
    np.save(tmp_path / "support.npy", nodes)
    by_box = run(cantilever(12, 4).replace(max_iter=4), QUIET)
    by_mask = run(
        cantilever(
            12, 4, supports=[Support(mask=str(tmp_path / "support.npy"), dofs="xy")], max_iter=4
        ),
        QUIET,
    )
    np.testing.assert_allclose(by_mask.history["compliance"], by_box.history["compliance"])
    # a cell mask fixes every node of the masked cells: a support that follows a drawn region
    cells = np.zeros((12, 4), bool)
    cells[0, :] = True
    model = ComplianceModel(cantilever(12, 4, supports=[Support(mask=cells, dofs="xy")]))
    fixed_nodes = model.elasticity.fixed.reshape(-1, 2).all(1).reshape(13, 5)
    assert fixed_nodes[:2].all() and not fixed_nodes[2:].any()
    with pytest.raises(TorchFEMError, match="mask of supports has shape"):
        ComplianceModel(cantilever(12, 4, supports=[Support(mask=np.ones((3, 3)))]))


def test_toml_problems(tmp_path):
    (tmp_path / "a.toml").write_text(
        'base = "mbb"\nshape = [30, 10]\nvolfrac = 0.4\nfilter = "density"\n'
    )
    a = Problem.from_toml(tmp_path / "a.toml")
    assert a == mbb(30, 10, volfrac=0.4, filter="density")
    (tmp_path / "b.toml").write_text(
        """
name = "beam"
shape = [20, 5]
volfrac = 0.45
optimizer = "mma"
symmetry = ["x"]

[[loads]]
force = [0.0, -1.0]
box = [[10, 5], [10, 5]]

[[supports]]
box = [[0, 0], [0, 0]]
dofs = "xy"

[[supports]]
box = [[20, 0], [20, 0]]
dofs = "y"

[[passive]]
box = [[9, 4], [11, 5]]
value = 1.0
"""
    )
    b = Problem.from_toml(tmp_path / "b.toml")
    assert b.optimizer == "mma" and b.passive[0].value == 1.0 and b.supports[1].dofs == "y"
    assert Problem.from_dict(b.to_dict()) == b
    (tmp_path / "c.toml").write_text("volfrac = 0.4\nvolume = 3\n")
    with pytest.raises(TorchFEMError, match="unknown key .volume.; valid keys: name, shape"):
        Problem.from_toml(tmp_path / "c.toml")
    (tmp_path / "d.toml").write_text("volfrac = [\n")
    with pytest.raises(TorchFEMError, match="not valid TOML"):
        Problem.from_toml(tmp_path / "d.toml")


@pytest.mark.parametrize(
    "change, message",
    [
        ({"volfrac": 1.5}, "volfrac"),
        ({"filter": "gauss"}, "filter = .gauss.: Input should be .sensitivity., .density. or"),
        ({"vmin": 0.1}, "OC handles one volume bound"),
        ({"supports": []}, "no supports"),
        ({"symmetry": ["z"]}, "symmetry axes"),
        ({"filter": "density", "heaviside": True}, "Heaviside projection makes"),
    ],
)
def test_problem_validation(change, message):
    with pytest.raises(TorchFEMError, match=message):
        mbb(10, 5, **change)


def test_impossible_volume_with_passive_cells():
    with pytest.raises(TorchFEMError, match="impossible"):
        ComplianceModel(bridge(12, 4, volfrac=0.2)).initial()


@pytest.mark.parametrize("optimizer", ["oc", "mma"])
def test_checkpoint_and_resume(tmp_path, optimizer):
    p = mbb(24, 8, optimizer=optimizer)
    straight = run(p.replace(max_iter=8), QUIET)
    out = tmp_path / "run"
    every2 = Settings(progress=False, plot=False, checkpoint_every=2)
    first = run(p.replace(max_iter=4), every2, out=out)
    assert first.summary()["iterations"] == 4 and (out / "checkpoint.pt").is_file()
    resumed = run(p.replace(max_iter=8), every2, out=out, resume=True)
    assert resumed.summary()["iterations"] == 8
    # same process, same thread count, and every iteration assembles K through the same scale
    # map (``scale_map = "always"``): the resumed run repeats the straight one bit for bit
    np.testing.assert_array_equal(resumed.history["compliance"], straight.history["compliance"])
    np.testing.assert_array_equal(resumed.density, straight.density)
    with pytest.raises(TorchFEMError, match="different problem"):
        run(mbb(24, 8, volfrac=0.3), QUIET, out=out, resume=True)


def test_result_directory(tmp_path):
    r = run(mbb(20, 6, max_iter=3), Settings(progress=False), out=tmp_path / "res")
    meta = json.loads((tmp_path / "res" / "result.json").read_text())
    assert meta["format_version"] == 1 and meta["design"] == "compliance"
    assert meta["summary"]["iterations"] == 3 and len(meta["history"]["compliance"]) == 3
    assert set(meta["versions"]) == {"torchfem", "torch", "numpy", "python"}
    assert meta["problem"]["name"] == "mbb" and "total_s" in meta["timings"]
    with np.load(tmp_path / "res" / "result.npz") as npz:
        assert npz["density"].shape == (20, 6) and tuple(npz["grid_shape"]) == (20, 6)
        assert set(meta["fields"]) == set(npz.files)
        anchors = npz["anchors"]
    assert anchors[0, -1] and anchors[-1, 0] and not anchors[10, 3]
    for png in ("convergence.png", "design.png"):
        assert (tmp_path / "res" / png).read_bytes()[:4] == b"\x89PNG"
    assert not list((tmp_path / "res").glob(".*"))  # no temporary files left
    fabrication = pytest.importorskip("fabrication.results")
    back = fabrication.read_result(tmp_path / "res")
    np.testing.assert_array_equal(back.density, r.density)


def test_builtins_3d_build():
    for name in ("mbb", "cantilever", "lbracket", "bridge"):
        model = ComplianceModel(builtin(name, nelx=10, nely=6, nelz=2))
        assert model.grid.dim == 3
        model.elasticity.check_constraints()


def test_heaviside_continuation_with_mma():
    p = mbb(20, 6, filter="density", heaviside=True, optimizer="mma", beta_every=3, beta_max=4.0)
    r = run(p.replace(max_iter=9), QUIET)
    assert r.history["volume_fraction"][-1] <= 0.5 + 1e-3
    assert r.history["compliance"][-1] < r.history["compliance"][0]
    assert not r.summary()["converged"]  # beta was still rising: no early stop
