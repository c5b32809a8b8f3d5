"""Mass-property design of hollowed shapes (Musialski et al. 2016, §6.2)."""

import json

import numpy as np
import pytest
import torch
import trimesh

from designs.mass import (
    OffsetShell,
    Problem,
    Settings,
    egg,
    leaning_shape,
    run,
    support_margin,
    support_polygon,
)
from torchfem.errors import TorchFEMError


def test_hollow_mass_properties_match_trimesh():
    """Outer minus inner solid, by the divergence theorem, against trimesh's mass properties of
    the two surfaces."""
    shell = OffsetShell(egg(subdivisions=2), n_harmonics=8)
    a = 0.3 * torch.randn(8)
    mp = shell.mass_properties(a)
    outer = trimesh.Trimesh(shell.outer.numpy(), shell.faces.numpy(), process=False)
    inner = trimesh.Trimesh(shell.inner(a).detach().numpy(), shell.faces.numpy(), process=False)
    assert inner.is_watertight and inner.volume > 0
    vol = outer.volume - inner.volume
    com = (outer.center_mass * outer.volume - inner.center_mass * inner.volume) / vol
    assert float(mp["volume"]) == pytest.approx(vol, rel=1e-12)
    np.testing.assert_allclose(mp["center"].detach().numpy(), com, atol=1e-10 * shell.size)

    def about_com(m):  # inertia of one body about the hollow solid's centre (parallel axes)
        d = m.center_mass - com
        return m.moment_inertia + m.volume * (d @ d * np.eye(3) - np.outer(d, d))

    inertia = about_com(outer) - about_com(inner)
    np.testing.assert_allclose(
        mp["inertia"].detach().numpy(), inertia, atol=1e-11 * np.abs(inertia).max()
    )
    assert float(mp["area"]) == pytest.approx(outer.area + inner.area, rel=1e-12)


def test_mass_property_gradient():
    shell = OffsetShell(egg(subdivisions=1), n_harmonics=4)
    f = lambda a: torch.cat(
        [shell.mass_properties(a)["center"], shell.mass_properties(a)["volume"][None]]
    )
    assert torch.autograd.gradcheck(f, (0.2 * torch.randn(4, requires_grad=True),))


QUIET = dict(progress=False)


def test_leaning_shape_made_to_stand():
    """Solid, the leaning egg's centre of mass projects 4.5 mm outside its base; hollowed, it
    projects inside, 2.2 mm from the edge with full-space BFGS and 2.8 mm with subspaces, and
    sinks from 24.7 mm to 18.8 and 17.7 mm. The subspace run ends lower (its walls keep being
    re-centred where full-space BFGS stops at saturated walls): f 0.02534 against 0.02863. The
    bounds hold the measured values within 10 % (f within 2 %); the inner surface never folds."""
    mesh = leaning_shape(lean=0.5)
    poly = support_polygon(np.asarray(mesh.vertices), 0.06)
    assert support_margin(mesh.center_mass[:2], poly) == pytest.approx(-4.487, abs=1e-3)
    measured = {False: (0.028634, 2.161, 18.79), True: (0.025338, 2.788, 17.75)}
    for subspace, (f, margin, height) in measured.items():
        r = run(Problem("stand", mesh), Settings(subspace=subspace, **QUIET))
        s = r.summary()
        assert r.optimizer.converged and r.optimizer.reason == "tolerance", r.optimizer.reason
        assert s["objective_value"] <= 1.02 * f
        assert s["support_margin"] >= 0.9 * margin and s["height_of_center"] <= 1.1 * height
        assert r.wall.min() >= r.shell.clamp.lower.min() - 1e-12
        assert r.shell.folded_faces(r.alpha) == 0  # the inner surface stays a valid offset


@pytest.mark.parametrize("subspace", [True, False])
def test_egg_floats_upright(subspace):
    """A 100 mm PLA (1240 kg/m³) egg in water: neutral buoyancy, centre of mass under the centre
    of buoyancy and at least the 2 mm margin below it (measured 2.007 mm with subspaces, 2.28 mm
    in the full space)."""
    p = Problem("float", egg(), density=1240.0, fluid_density=1000.0, margin=2.0)
    r = run(p, Settings(subspace=subspace, **QUIET))
    s = r.summary()
    assert r.optimizer.converged, r.optimizer.reason
    assert abs(s["buoyancy_rel_error"]) < 1e-9
    assert s["xy_offset_to_buoyancy"] < 1e-6
    assert 2.0 - 1e-3 <= s["buoyancy_above_mass"] <= 2.5
    assert s["objective_value"] < 1e-20
    assert r.shell.folded_faces(r.alpha) == 0


@pytest.mark.parametrize("subspace", [True, False])
def test_spin_objective_improves(subspace):
    """Spinning: both methods converge at the defaults; from f = 1.040 the subspace run reaches
    0.7000 and the full-space one 0.7335, and the centre of mass moves from 13.2 mm off the spin
    axis to 10.2 and 11.8 mm (held within 2 % and 10 %)."""
    mesh = leaning_shape(height=30.0, radius=25.0, lean=0.1, subdivisions=2)
    r = run(Problem("spin", mesh, n_harmonics=16), Settings(subspace=subspace, **QUIET))
    s = r.summary()
    f, offset = {True: (0.70005, 10.21), False: (0.73347, 11.76)}[subspace]
    assert r.optimizer.converged, r.optimizer.reason
    assert r.optimizer.history["objective"][0] == pytest.approx(1.03989, rel=1e-5)
    assert np.hypot(*s["initial_properties"][:2]) == pytest.approx(13.206, rel=1e-4)
    assert s["objective_value"] <= 1.02 * f
    assert s["axis_offset"] <= 1.1 * offset


def test_clear_errors(tmp_path):
    box = trimesh.creation.box()
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-1], process=False)
    with pytest.raises(TorchFEMError, match="watertight"):
        OffsetShell(open_box)
    with pytest.raises(FileNotFoundError):
        OffsetShell(tmp_path / "missing.stl")
    (tmp_path / "notes.toml").write_text("a = 1\n")
    with pytest.raises(TorchFEMError, match="not a surface file trimesh can read"):
        OffsetShell(tmp_path / "notes.toml")
    (tmp_path / "empty.stl").write_bytes(b"")
    with pytest.raises(TorchFEMError, match="no triangles"):
        OffsetShell(tmp_path / "empty.stl")
    with pytest.raises(FileNotFoundError, match="shape file not found"):
        Problem(shape=str(tmp_path / "missing.stl"))
    with pytest.raises(TorchFEMError, match="objective = 'juggle'"):
        Problem("juggle")
    with pytest.raises(TorchFEMError, match="has 2 weights"):
        Problem("stand", weights=[1.0, 2.0, 3.0])
    with pytest.raises(TorchFEMError, match="a trimesh.Trimesh"):
        Problem(shape=42)
    with pytest.raises(TorchFEMError, match="lower"):  # min_wall beyond the room of a wall
        run(Problem(shape="egg", min_wall=20.0), Settings(**QUIET))


def test_inner_depth_through_vertices_and_against_brute_force():
    """The ray cast that bounds the walls: on an icosphere (centrally symmetric) the ray from
    each vertex through the centre leaves exactly through the opposite vertex, at depth 2R — a
    hit on a vertex, where every triangle's barycentric test sits at round-off; on an
    asymmetric shape it equals a plain per-ray, per-triangle Möller–Trumbore loop."""
    from designs.mass.shell import _inner_depth, offset_directions

    R = 3.0
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=R)
    V = np.asarray(sphere.vertices)
    np.testing.assert_allclose(
        _inner_depth(sphere, V / np.linalg.norm(V, axis=1, keepdims=True)), 2 * R, rtol=1e-12
    )
    m = leaning_shape(lean=0.5, subdivisions=1)
    d = offset_directions(m, 20)
    V, F = np.asarray(m.vertices), np.asarray(m.faces)
    ref = np.full(len(V), np.inf)
    for i in range(len(V)):
        for tri in V[F]:
            e1, e2 = tri[1] - tri[0], tri[2] - tri[0]
            p = np.cross(-d[i], e2)
            det = e1 @ p
            if abs(det) < 1e-12:
                continue
            t0 = V[i] - tri[0]
            q = np.cross(t0, e1)
            u, v, t = t0 @ p / det, -d[i] @ q / det, e2 @ q / det
            if min(u, v) >= -1e-10 and u + v <= 1 + 1e-10 and t > 1e-6 * 60:
                ref[i] = min(ref[i], t)
    assert np.isfinite(ref).all()
    np.testing.assert_allclose(_inner_depth(m, d), ref, rtol=1e-10)


class Stop(Exception):
    pass


@pytest.mark.parametrize("objective,subspace", [("spin", True), ("stand", False)])
def test_interrupted_run_resumes_bit_for_bit(tmp_path, objective, subspace):
    """A run that dies after iteration 2's checkpoint resumes from it and writes the result
    directory of the uninterrupted run, array for array: the subspace run carries BFGS
    curvature from one basis to the next, the full-space run its inverse Hessian."""
    mesh = leaning_shape(height=30.0, radius=25.0, lean=0.1, subdivisions=2)
    problem = Problem(objective, mesh, n_harmonics=16)
    settings = Settings(subspace=subspace, **QUIET)
    straight = run(problem, settings, out=tmp_path / "straight")
    assert straight.iterations >= 4

    def stop(iteration, alpha, info):
        if iteration == 3:
            raise Stop

    with pytest.raises(Stop):
        run(problem, settings, out=tmp_path / "killed", callback=stop)
    resumed = run(problem, settings, out=tmp_path / "killed", resume=True)
    assert resumed.resumed_from == 2 and resumed.iterations == straight.iterations
    with (
        np.load(tmp_path / "killed/result.npz") as a,
        np.load(tmp_path / "straight/result.npz") as b,
    ):
        assert sorted(a.files) == sorted(b.files)
        for key in a.files:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    meta = [json.loads((tmp_path / d / "result.json").read_text()) for d in ("killed", "straight")]
    assert meta[0]["history"] == meta[1]["history"]
    assert meta[0]["problem"]["shape"] == meta[1]["problem"]["shape"]
    assert meta[0]["problem"]["shape"].startswith("mesh of 162 vertices and 320 faces")
    with pytest.raises(TorchFEMError, match="different problem"):
        run(problem.replace(shape=egg(subdivisions=2)), settings, out=tmp_path / "killed",
            resume=True)  # fmt: skip


def test_problem_from_toml(tmp_path):
    """A TOML problem names its surface file relative to itself; keys are checked."""
    egg(subdivisions=2).export(tmp_path / "egg.stl")
    (tmp_path / "float.toml").write_text('objective = "float"\nshape = "egg.stl"\nmargin = 1.0\n')
    p = Problem.from_toml(tmp_path / "float.toml")
    assert p.shape == str(tmp_path / "egg.stl") and p.margin == 1.0
    assert len(p.surface().faces) == 320
    (tmp_path / "bad.toml").write_text('objective = "float"\nwall = 1.0\n')
    with pytest.raises(TorchFEMError, match="unknown key 'wall'"):
        Problem.from_toml(tmp_path / "bad.toml")
