"""Pressure loads (resultants against closed forms, follower loads in shape derivatives),
prescribed displacements (a bar against u = δ x / L and the reaction E A δ / L, on the assembled
and the matrix-free paths, gradchecked), and the 2D-only thickness."""

import math

import pytest
import torch
from torch.autograd import gradcheck

from torchfem import Elasticity, Grid, Isotropic, Mesh, TorchFEMError
from torchfem.linalg import available_backends
from torchfem.mesh_tools import hex_to_tetra
from torchfem.verification import le1_mesh


def outer_edge(mesh):
    return mesh.select_faces(lambda x: (x[:, 0] / 3.25) ** 2 + (x[:, 1] / 2.75) ** 2 > 1 - 1e-9)


# ---------------------------------------------------------------------------- pressure
@pytest.mark.parametrize("cell_type", ["quad", "quad8", "triangle6"])
def test_pressure_resultant_is_pressure_times_projected_length(cell_type):
    """On the LE1 outer quarter ellipse from (3.25, 0) to (0, 2.75), ∫ n ds = (2.75, 3.25) (the
    chord turned clockwise, for any curve between the two points), so a pressure p gives the
    resultant −p t (2.75, 3.25): exact to round-off for straight and curved edges."""
    mesh = le1_mesh(6, 2, cell_type)
    p, t = 4.0, 0.1
    model = Elasticity(mesh, thickness=t).add_pressure(outer_edge(mesh), p)
    total = model.forces.view(-1, 2).sum(0)
    expected = -p * t * torch.tensor([2.75, 3.25])
    torch.testing.assert_close(total, expected, rtol=1e-13, atol=1e-13)
    # per-face pressures: twice the pressure on every face doubles it
    faces = outer_edge(mesh)
    twice = Elasticity(mesh, thickness=t).add_pressure(faces, torch.full((len(faces),), 2 * p))
    torch.testing.assert_close(twice.forces.view(-1, 2).sum(0), 2 * expected, rtol=1e-13, atol=0)


def test_pressure_on_a_closed_surface_has_no_resultant_and_a_curved_cap_its_area():
    """3D: over the closed, curved boundary of a T10 mesh ∮ n dA = 0; on the cap z = f(x, y)
    with f = 0 on its rim, ∫ n dA = (0, 0, |D|), the rim's enclosed area."""
    tets = hex_to_tetra(Grid((2, 2, 1), cell_size=0.5), order=2)
    x = tets.nodes.clone()
    x[:, 2] = x[:, 2] * (1 + 0.3 * torch.sin(math.pi * x[:, 0]) * torch.sin(math.pi * x[:, 1]))
    mesh = Mesh(x, tets.cells, "tetra10")
    p = 2.5
    closed = Elasticity(mesh).add_pressure(mesh.boundary_faces, p)
    torch.testing.assert_close(closed.forces.view(-1, 3).sum(0), torch.zeros(3), rtol=0, atol=1e-14)
    cap = mesh.select_faces(lambda y: tets.nodes[:, 2] > 0.5 - 1e-9)
    top = Elasticity(mesh).add_pressure(cap, p)
    expected = torch.tensor([0.0, 0.0, -p * 1.0])  # the rim spans the unit square
    torch.testing.assert_close(top.forces.view(-1, 3).sum(0), expected, rtol=1e-13, atol=1e-14)


def test_pressure_loads_gradcheck_and_follow_the_nodes():
    """Face loads are differentiable in the coordinates; solve(nodes=...) integrates them on
    the moved nodes (a mesh scaled by 2 carries twice the force), and the compliance gradient
    wrt the nodes includes the loads' own dependence on them."""
    mesh = le1_mesh(3, 2, "quad8")
    model = Elasticity(mesh, Isotropic(1.0, 0.3), thickness=0.1)
    model.fix(where=lambda x: x[:, 0] < 1e-9, dofs="x")
    model.fix(where=lambda x: x[:, 1] < 1e-9, dofs="y")
    faces = outer_edge(mesh)
    model.add_pressure(faces, -1.0).add_traction(faces[:2], [0.3, -0.2])
    nodes = mesh.nodes.clone().requires_grad_()
    assert gradcheck(lambda x: model.surface_loads(x), (nodes,))
    sol = model.solve(nodes=2 * mesh.nodes)
    torch.testing.assert_close(sol.f.reshape(1, -1), 2 * model.forces, rtol=1e-13, atol=1e-15)
    x0 = mesh.nodes + 0.01 * torch.randn_like(mesh.nodes)
    assert gradcheck(lambda x: model.solve(nodes=x).compliance(), (x0.requires_grad_(),))


def test_pressure_and_traction_inputs_are_checked():
    mesh = le1_mesh(3, 2)
    model = Elasticity(mesh)
    faces = outer_edge(mesh)
    with pytest.raises(TorchFEMError, match=r"pressure must be a scalar or \(3,\)"):
        model.add_pressure(faces, [1.0, 2.0])
    with pytest.raises(TorchFEMError, match="finite"):
        model.add_pressure(faces, float("nan"))
    with pytest.raises(TorchFEMError, match="no faces"):
        model.add_pressure(faces[:0], 1.0)
    with pytest.raises(TorchFEMError, match=r"\[2\] nodes"):
        model.add_pressure(mesh.cells[:2, :3], 1.0)
    with pytest.raises(TorchFEMError, match="out of range"):
        model.add_pressure(faces + mesh.n_nodes, 1.0)
    with pytest.raises(TorchFEMError, match=r"traction must have shape \(2,\) or \(3, 2\)"):
        model.add_traction(faces, [1.0, 0.0, 0.0])
    per_cell = Elasticity(mesh, thickness=torch.ones(mesh.n_cells))
    with pytest.raises(TorchFEMError, match="scalar thickness"):
        per_cell.add_pressure(faces, 1.0)


def test_thickness_on_a_3d_mesh_is_refused():
    """It would scale K but not the tractions: refused, not silently inconsistent."""
    with pytest.raises(TorchFEMError, match="thickness applies to 2D meshes only"):
        Elasticity(Grid((2, 1, 1)), thickness=0.5)
    assert Elasticity(Grid((2, 1, 1))).thickness == 1.0
    assert Elasticity(Grid((2, 1)), thickness=0.5).thickness == 0.5


# ---------------------------------------------------------------------------- prescribed u
E, L, H, T, DELTA = 200.0, 8.0, 2.0, 0.5, 0.01


def pulled_bar(mesh=None, delta=DELTA):
    """Plane-stress bar L × H, thickness T, ν = 0: rollers at x = 0, one node pinned in y, the
    end x = L moved by δ in x. Exact: u_x = δ x / L, σ_xx = E δ / L, reaction E H T δ / L."""
    mesh = mesh if mesh is not None else Grid((8, 2))
    model = Elasticity(mesh, Isotropic(E, 0.0), thickness=T)
    model.fix(where=lambda x: x[:, 0] < 1e-9, dofs="x").fix(nodes=[0], dofs="y")
    model.fix(where=lambda x: x[:, 0] > L - 1e-9, dofs="x", value=delta)
    model.solver_options = {"rtol": 1e-13, "coarse_size": 4, "precision": torch.float64}
    return model


@pytest.mark.parametrize("backend", ["splu", "pcg", "multigrid", "multigrid-assembled"])
def test_prescribed_displacement_of_a_bar_matches_the_closed_form(backend):
    model = pulled_bar()
    name, C = backend, None
    if backend == "multigrid-assembled":  # per-cell material: the assembled multigrid
        name, C = "multigrid", Isotropic(torch.full((16,), E), 0.0).voigt(2)
    if name not in available_backends():
        pytest.skip(f"{name} does not load here")
    sol = model.solve(C=C, backend=name)
    assert sol.diagnostics.matrix_free == (backend == "multigrid")
    x = model.mesh.nodes
    torch.testing.assert_close(sol.u[0, :, 0], DELTA * x[:, 0] / L, rtol=0, atol=1e-12)
    torch.testing.assert_close(sol.u[0, :, 1], torch.zeros(len(x)), rtol=0, atol=1e-12)
    sxx = sol.stress("gauss")[0, ..., 0]
    torch.testing.assert_close(sxx, torch.full_like(sxx, E * DELTA / L), rtol=1e-10, atol=0)
    R = sol.reactions()[0]
    end = model.mesh.select_nodes(lambda y: y[:, 0] > L - 1e-9)
    assert float(R[end, 0].sum()) == pytest.approx(E * H * T * DELTA / L, rel=1e-10)
    assert float(R[:, 0].sum()) == pytest.approx(0.0, abs=1e-11)  # equilibrium
    free = ~model.fixed.reshape(-1, 2)
    assert float(R[free].abs().max()) == 0.0


def test_prescribed_displacements_also_apply_with_loads_and_distorted_cells():
    """Superposition: u(δ, f) = u(δ, 0) + u(0, f) on a distorted Q4 mesh."""
    g = Grid((8, 2))
    x = g.nodes.clone()
    x[:, 0] += 0.2 * torch.sin(x[:, 1]) * torch.sin(math.pi * x[:, 0] / L)
    mesh = Mesh(x, g.cells, "quad")
    both = pulled_bar(mesh).add_force(nodes=[5], force=[0.1, -0.2])
    only_f = pulled_bar(mesh, delta=0.0).add_force(nodes=[5], force=[0.1, -0.2])
    only_d = pulled_bar(mesh)
    torch.testing.assert_close(
        both.solve().u, only_f.solve().u + only_d.solve().u, rtol=1e-12, atol=1e-14
    )


def test_fix_values_per_axis_and_per_node_and_refixing():
    g = Grid((2, 1))
    model = Elasticity(g).fix(box=([0, 0], [0, 1]), value=[0.1, 0.2])
    u = model.prescribed_displacements().view(-1, 2)
    assert u[[0, 1]].tolist() == [[0.1, 0.2], [0.1, 0.2]]
    model.fix(nodes=[0, 1], dofs="y", value=[[1.0], [2.0]])
    assert model.prescribed_displacements().view(-1, 2)[[0, 1], 1].tolist() == [1.0, 2.0]
    model.fix(nodes=[0, 1])  # fixed again without a value: zero
    assert model.prescribed_displacements() is None
    with pytest.raises(TorchFEMError, match=r"value must be a scalar, \(1,\) or \(2, 1\)"):
        model.fix(nodes=[0, 1], dofs="x", value=[1.0, 2.0, 3.0])
    with pytest.raises(TorchFEMError, match="finite"):
        model.fix(nodes=[0], value=float("inf"))


@pytest.mark.parametrize("backend", ["splu", "multigrid"])
def test_gradcheck_wrt_prescribed_value_and_cell_scale(backend):
    """d/dδ and d/ds of displacements and reactions, on the assembled and matrix-free paths."""
    g = Grid((4, 2))
    model = Elasticity(g, Isotropic(E, 0.3), thickness=T)
    model.fix(where=lambda x: x[:, 0] < 1e-9)
    model.add_force(nodes=[7], force=[0.0, -0.5])
    model.solver_options = {"rtol": 1e-14, "coarse_size": 4, "precision": torch.float64}
    end = g.select_nodes(lambda x: x[:, 0] > 4 - 1e-9)

    def response(value, scale):
        model.fix(nodes=end, dofs="xy", value=value)
        sol = model.solve(scale, backend=backend)
        assert sol.diagnostics.matrix_free == (backend == "multigrid")
        return torch.cat([sol.u[0, 6], sol.reactions()[0, end].sum(0)])

    value = torch.tensor([0.01, -0.02], requires_grad=True)
    scale = (torch.rand(g.n_cells) + 0.5).requires_grad_()
    assert gradcheck(response, (value, scale), atol=1e-7)
