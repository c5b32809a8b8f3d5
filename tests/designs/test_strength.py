"""designs.strength: J₂ of a cantilevered tube against beam theory, the stress penalty's gradient,
a run from an overstressed start to a valid design lighter than the valid uniform wall, the
command line and its errors."""

import json

import numpy as np
import pytest
import torch
import trimesh
from helpers import usage_error

from cli.main import main
from designs.strength import Problem, Settings, StrengthProperties, build, run, tube

L, R = 100.0, 10.0
CANTILEVER = {
    "support_box": [-1.0, -11.0, -11.0, R, 11.0, 11.0],  # the cap at x = 0, clamped
    "load_box": [L - R, -11.0, -11.0, L + 1, 11.0, 11.0],  # the cap at x = L, loaded
}


def _polygon_inertia(r: float, n: int) -> float:
    """I_yy of the regular n-gon with circumradius r and a vertex on the z axis (mm⁴)."""
    a = 2 * np.pi * np.arange(n) / n
    y, z = r * np.cos(a), r * np.sin(a)
    y2, z2 = np.roll(y, -1), np.roll(z, -1)
    return float(np.sum((z * z + z * z2 + z2 * z2) * (y * z2 - y2 * z)) / 12)


def test_tube_in_bending_matches_beam_theory():
    """A 100 mm tube (R = 10 mm, 1 mm wall, 16 vertices around) clamped at one end, 10 N at the
    other: J₂ at the top outer fibre over the middle fifth is (M c / I)²/3 of beam theory,
    within 0.3 % averaged over the cells at a node (measured 0.15 %) and 1 % in each, with M
    from the applied nodal forces and I of the faceted annulus."""
    n_around, t = 16, 1.0
    p = Problem(shape=tube(L, R, n_around, 16), wall=t, n_harmonics=4, force=[0.0, 0.0, -10.0],
                **CANTILEVER)  # fmt: skip
    model, w0 = build(p)
    np.testing.assert_allclose(w0.numpy(), t, rtol=1e-12)
    with torch.no_grad():
        ratio = model.stress_ratio(w0).numpy()
    J2 = ratio * model.kappa2
    V = model.shell.outer.numpy()
    x_nodes = model.elasticity.mesh.nodes.numpy()
    fz = model.elasticity.forces.view(-1, 3)[:, 2].numpy()
    assert fz.sum() == pytest.approx(-10.0, rel=1e-12)
    I = (_polygon_inertia(R, n_around) - _polygon_inertia(R - t, n_around)) * 1e-12  # m⁴
    cells = model.layer.cells.numpy()
    top = np.flatnonzero((np.abs(V[:, 1]) < 1e-9) & (V[:, 2] > 0) & (np.abs(V[:, 0] - L / 2) < 12))
    assert len(top) >= 4
    for k in top:
        x = V[k, 0] * 1e-3
        beyond = x_nodes[:, 0] > x
        M = float((fz[beyond] * (x_nodes[beyond, 0] - x)).sum())  # N m, sagging
        sigma = M * R * 1e-3 / I
        node = len(V) + k  # the outer corner above vertex k
        values = J2[cells == node]
        # the cells around a node disagree by their discretization error (±0.6 %); their mean
        # is the recovered nodal value
        np.testing.assert_allclose(values, sigma**2 / 3, rtol=1e-2)
        assert values.mean() == pytest.approx(sigma**2 / 3, rel=3e-3)


def _small(**kw) -> Problem:
    base = {"shape": tube(L, R, 10, 6), "n_harmonics": 6, "wall": 0.5,
            "force": [0.0, 0.0, -100.0], **CANTILEVER}  # fmt: skip
    return Problem(**{**base, **kw})


def test_stress_penalty_gradcheck():
    """∂(m/m₀, f_J)/∂α through the solve's adjoint, against finite differences (float64), on
    an overstressed 8 × 4-ring tube with 3 harmonics."""
    p = _small(shape=tube(L, R, 8, 4), n_harmonics=3)
    model, w0 = build(p)
    props = StrengthProperties(model, 1.0)
    alpha = 0.05 * torch.randn(3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    phi = props(alpha)
    assert phi[1] > 1.0  # overstressed: the penalty is active at many nodes
    # eps = 1e-4: the thin wall's stiffness matrix is ill-conditioned enough that the forward
    # solve's round-off swamps central differences at 1e-6 (measured: 1.5 % apart there,
    # 6e-5 at 1e-4, the truncation error)
    assert torch.autograd.gradcheck(props, (alpha.requires_grad_(True),), eps=1e-4, atol=1e-9,
                                    rtol=1e-3)  # fmt: skip


def test_run_ends_valid_and_lighter_than_the_valid_uniform_wall():
    """From a 0.5 mm wall at 3× the yield's J₂ the subspace run ends valid, more than 40 %
    lighter than the thinnest valid uniform wall (measured 65 % after 15 evaluations)."""
    r = run(_small(), Settings(progress=False, max_evals=15))
    s = r.summary()
    assert s["max_ratio_initial"] > 3 * s["ratio_max"]
    assert s["valid"] and s["max_ratio"] <= s["ratio_max"] == pytest.approx(0.95)
    assert s["lighter_than_uniform"] and s["mass_kg"] < 0.6 * s["mass_uniform_kg"]
    assert s["n_full_evaluations"] + s["n_subspace_evaluations"] <= 15
    assert s["n_subspace_evaluations"] > 0
    # the uniform reference is valid and (by bisection) barely so
    assert s["uniform_wall"] > 0.5


def test_cli_json_full_space(tmp_path, capsys):
    """``torchfem run strength --shape FILE.stl --full --json``: the summary, the result
    directory, both surfaces in one watertight STL (mm) and the before/after picture."""
    stl = tmp_path / "tube.stl"
    tube(L, R, 10, 6).export(stl)
    out = tmp_path / "out"
    box = ",".join(str(v) for v in CANTILEVER["support_box"])
    load = ",".join(str(v) for v in CANTILEVER["load_box"])
    argv = ["run", "strength", "--shape", str(stl), "--harmonics", "6", "--wall", "0.5",
            "--force=0,0,-100", f"--support-box={box}", f"--load-box={load}", "--full",
            "--max-evals", "10", "--out", str(out), "--json", "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["valid"] and rep["mass_kg"] < rep["mass_uniform_kg"]
    assert rep["n_subspace_evaluations"] == 0 and 0 < rep["n_full_evaluations"] <= 10
    for key in ("mass_initial_kg", "max_ratio_initial", "max_ratio", "iterations", "time_s"):
        assert key in rep
    assert sorted(rep["files"]) == ["result.json", "result.npz", "shape.stl", "stress.png"]
    shape = trimesh.load_mesh(out / "shape.stl")
    assert shape.is_watertight and shape.body_count == 2
    assert shape.extents[0] == pytest.approx(L)  # mm
    meta = json.loads((out / "result.json").read_text())
    assert meta["design"] == "strength" and meta["summary"]["valid"]
    with np.load(out / "result.npz") as z:
        assert z["stress_ratio"].shape == (len(z["faces"]) // 2, 15)


@pytest.mark.parametrize(
    "argv,message",
    [
        (["--shape", "missing.stl"], "not found"),
        (["--shape", "OPEN"], "watertight"),
        (["--shape", "tube", "--force", "0,0,0"], "needs a load"),
        (["--shape", "tube", "--wall", "1", "--min-wall", "2"], "min_wall"),
    ],
)
def test_clear_errors(tmp_path, capsys, argv, message):
    if "OPEN" in argv:
        box = trimesh.creation.box()
        trimesh.Trimesh(box.vertices, box.faces[:-1], process=False).export(tmp_path / "o.stl")
        argv = [str(tmp_path / "o.stl") if a == "OPEN" else a for a in argv]
    argv = [str(tmp_path / a) if a.startswith("missing") else a for a in argv]
    err = usage_error(capsys, ["run", "strength", *argv, "--out", str(tmp_path / "x")])
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x" / "result.json").exists()


def test_resume_after_sigint_ends_where_the_uninterrupted_run_ends(tmp_path):
    """Stopped by SIGINT after outer iteration 2 and resumed, a run ends bit for bit where the
    uninterrupted one ends (the lightest valid design so far is part of the checkpoint)."""
    import os
    import signal

    p, s = _small(), Settings(progress=False, max_evals=12, max_outer=3)
    whole = run(p, s, out=tmp_path / "a").summary()

    def stop(iteration, alpha, info):
        if iteration == 2:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(KeyboardInterrupt, match="checkpoint at iteration 2"):
        run(p, s, out=tmp_path / "b", callback=stop)
    resumed = run(p, s, out=tmp_path / "b", resume=True)
    assert resumed.resumed_from == 2
    again = resumed.summary()
    for key in ("mass_kg", "max_ratio", "n_full_evaluations", "n_subspace_evaluations"):
        assert again[key] == whole[key]
