"""Mass-property design of hollowed shapes (Musialski et al. 2016, §6.2)."""

import numpy as np
import pytest
import torch
import trimesh

from designs.mass import (
    MassProblem,
    OffsetShell,
    egg,
    leaning_shape,
    run,
    support_margin,
    support_polygon,
)
from torchfem.errors import TorchFEMError

pytestmark = pytest.mark.usefixtures("one_thread")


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


def test_leaning_shape_made_to_stand():
    """Solid, the leaning egg's centre of mass projects outside its base; hollowed, it projects
    inside with a margin of at least a fifth of the base radius (9 mm) and lower."""
    mesh = leaning_shape(lean=0.5)
    poly = support_polygon(np.asarray(mesh.vertices), 0.06)
    assert support_margin(mesh.center_mass[:2], poly) < -4.0  # topples
    r = run(MassProblem("stand", n_harmonics=72, subspace=False), mesh)
    s = r.summary()
    assert s["support_margin"] > 1.8
    assert s["height_of_center"] < mesh.center_mass[2]
    assert r.wall.min() >= r.shell.clamp.lower.min() - 1e-12
    assert r.shell.folded_faces(r.alpha) == 0  # the inner surface stays a valid offset
    # with subspace projection at the defaults: converged (relative decrease below tol) and
    # lower than the full-space result, whose saturated walls stop it at a stationary point
    sub = run(MassProblem("stand", n_harmonics=72, subspace=True), mesh)
    assert sub.optimizer.converged, sub.optimizer.reason
    assert sub.summary()["support_margin"] > 1.8
    assert sub.optimizer.objective < r.optimizer.objective
    assert sub.shell.folded_faces(sub.alpha) == 0


@pytest.mark.parametrize("subspace", [True, False])
def test_egg_floats_upright(subspace):
    """A 100 mm PLA (1240 kg/m³) egg in water: neutral buoyancy, centre of mass under the centre of
    buoyancy and at least the 2 mm margin below it."""
    p = MassProblem("float", density=1240.0, fluid_density=1000.0, margin=2.0, subspace=subspace)
    r = run(p, egg())
    s = r.summary()
    assert r.optimizer.converged, r.optimizer.reason
    assert abs(s["buoyancy_rel_error"]) < 1e-6
    assert s["xy_offset_to_buoyancy"] < 1e-6
    assert s["buoyancy_above_mass"] >= 2.0 - 1e-3
    assert r.shell.folded_faces(r.alpha) == 0


@pytest.mark.parametrize("subspace", [True, False])
def test_spin_objective_improves(subspace):
    """Spinning: both methods converge at the defaults (within the budget), lower the objective
    and bring the centre of mass closer to the spin axis."""
    mesh = leaning_shape(height=30.0, radius=25.0, lean=0.1, subdivisions=2)
    r = run(MassProblem("spin", n_harmonics=16, subspace=subspace), mesh)
    s = r.summary()
    phi0 = np.asarray(s["initial"]["properties"])
    assert r.optimizer.converged, r.optimizer.reason
    assert r.optimizer.objective < r.optimizer.history["objective"][0]
    assert s["axis_offset"] < np.hypot(phi0[0], phi0[1])


def test_clear_errors(tmp_path):
    box = trimesh.creation.box()
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-1], process=False)
    with pytest.raises(TorchFEMError, match="watertight"):
        OffsetShell(open_box)
    with pytest.raises(FileNotFoundError):
        OffsetShell(tmp_path / "missing.stl")
    with pytest.raises(TorchFEMError, match="objective"):
        MassProblem("juggle")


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
