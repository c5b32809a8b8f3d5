"""Nodal stress recovery and point evaluation: exactness on the fields each method contains (on
distorted and curved meshes of every element type), the NAFEMS LE1 benchmark (σ_yy at D
against 92.7 MPa), gradients, and the Solution API."""

import doctest
import re
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import as_cell_type
from torch.autograd import gradcheck

import torchfem.locate
import torchfem.recovery
from torchfem import Elasticity, Grid, Isotropic, Mesh, TorchFEMError
from torchfem.elements import CORNER_TYPES, element_for
from torchfem.recovery import (
    extrapolate_to_nodes,
    extrapolation_matrix,
    interpolate_at,
    patch_recovery,
    sampling_points,
)
from torchfem.verification import LE1_REFERENCE, le1

ALL = ["quad", "quad8", "triangle", "triangle6", "hexahedron", "tetra", "tetra10", "wedge"]
ALL += ["wedge15"]


def distorted_mesh(cell_type):
    """A distorted mesh of the type, its quadratic cells curved (the map acts on every node)."""

    dim = 2 if cell_type in ("quad", "quad8", "triangle", "triangle6") else 3
    g = Grid((4, 3) if dim == 2 else (3, 2, 2))
    base = as_cell_type(g, cell_type)
    x = base.nodes.clone()
    x[:, 0] = x[:, 0] + 0.15 * torch.sin(1.3 * x[:, 1]) + 0.05 * x[:, 0] * x[:, 1]
    x[:, 1] = x[:, 1] + 0.1 * torch.cos(0.9 * x[:, 0])
    return Mesh(x, base.cells, cell_type)


def straightened(mesh):
    """The quadratic simplex mesh with its mid-edge nodes moved back to their edges' middles."""
    el = mesh.element
    low = element_for(CORNER_TYPES[mesh.cell_type])
    coords = torch.as_tensor(low.shape(el.ref_nodes)) @ mesh.cell_coords()[:, : low.n_nodes]
    x = mesh.nodes.clone()
    x[mesh.cells.reshape(-1)] = coords.reshape(-1, mesh.dim)
    return Mesh(x, mesh.cells, mesh.cell_type)


def linear_field(points, c=3):
    """A fixed linear field (..., c) of physical points (..., d)."""
    d = points.shape[-1]
    A = torch.as_tensor(np.random.default_rng(4).normal(size=(d, c)), dtype=points.dtype)
    return 1.5 + points @ A


def field_at(mesh, pts):
    """The linear field at reference points ``pts`` of every cell, (n_cells, n_q, c)."""
    N = torch.as_tensor(mesh.element.shape(pts))
    return linear_field(torch.einsum("qa,cad->cqd", N, mesh.cell_coords()))


@pytest.mark.parametrize("cell_type", ALL)
def test_extrapolation_reproduces_the_fields_its_fit_contains(cell_type):
    """Gauss-point values of a linear field come back exactly at every node, where the fit
    holds linear fields (all but the one-point T3 and T4, which recover constants). The T6 and
    T10 fit their corner functions, linear in ξ: exact on straight-edged cells."""
    mesh = distorted_mesh(cell_type)
    if cell_type in ("triangle6", "tetra10"):
        mesh = straightened(mesh)
    el = mesh.element
    gauss = el.rule(el.stiffness_degree)[0]
    E = extrapolation_matrix(el)
    np.testing.assert_allclose(E.sum(1), 1.0, atol=1e-13)  # constants are reproduced
    if cell_type in ("triangle", "tetra"):
        return
    nodal = extrapolate_to_nodes(mesh, field_at(mesh, gauss)[None])[0]
    torch.testing.assert_close(nodal, linear_field(mesh.nodes), rtol=0, atol=1e-12)


@pytest.mark.parametrize("cell_type", ALL)
def test_patch_recovery_reproduces_linear_fields_at_every_node(cell_type):
    """SPR is exact for fields in its polynomial space: interior vertices, mid-edge nodes,
    boundary nodes and corner cells alike."""
    mesh = distorted_mesh(cell_type)
    pts = sampling_points(mesh.element)
    nodal = patch_recovery(mesh, field_at(mesh, pts)[None])[0]
    torch.testing.assert_close(nodal, linear_field(mesh.nodes), rtol=0, atol=1e-11)


def test_patch_recovery_is_exact_for_the_quadratic_fields_of_quadratic_cells():
    mesh = distorted_mesh("triangle6")
    pts = sampling_points(mesh.element)
    N = torch.as_tensor(mesh.element.shape(pts))
    X = torch.einsum("qa,cad->cqd", N, mesh.cell_coords())

    def quad(x):
        return (1 + x[..., 0] * x[..., 1] - 0.5 * x[..., 1] ** 2)[..., None]

    nodal = patch_recovery(mesh, quad(X)[None])[0]
    torch.testing.assert_close(nodal, quad(mesh.nodes), rtol=0, atol=1e-11)


@pytest.mark.parametrize("cell_type", ALL)
def test_interpolate_at_inverts_the_isoparametric_map(cell_type):
    """Interpolating the node coordinates at points returns the points (x(ξ) is in every
    element's space); on curved quadratic cells too. Points outside are refused."""
    mesh = distorted_mesh(cell_type)
    g = torch.Generator().manual_seed(2)
    cells = torch.randint(mesh.n_cells, (40,), generator=g)
    el = mesh.element
    xi = el.rule(4)[0]
    xi = xi[torch.randint(len(xi), (40,), generator=g).numpy()]
    N = torch.as_tensor(el.shape(xi))
    points = torch.einsum("pa,pad->pd", N, mesh.cell_coords()[cells])
    back = interpolate_at(mesh, mesh.nodes[None], points)[0]
    torch.testing.assert_close(back, points, rtol=0, atol=1e-12)
    field = linear_field(mesh.nodes)
    torch.testing.assert_close(
        interpolate_at(mesh, field, points), linear_field(points), rtol=0, atol=1e-11
    )
    far = mesh.nodes.max(0).values + 1.0
    with pytest.raises(TorchFEMError, match="1 of 2 points lie outside the mesh"):
        interpolate_at(mesh, field, torch.stack([points[0], far]))


def test_interpolate_at_gradcheck_in_values_points_and_nodes():
    mesh = distorted_mesh("quad8")
    points = torch.tensor([[1.3, 0.7], [2.6, 2.1], [0.4, 1.9]], requires_grad=True)
    values = torch.randn(mesh.n_nodes, 2, requires_grad=True)
    nodes = mesh.nodes.clone().requires_grad_()
    assert gradcheck(lambda v, p, x: interpolate_at(mesh, v, p, nodes=x), (values, points, nodes))


# ---------------------------------------------------------------------------- NAFEMS LE1
# σ_yy (MPa) at D measured on our LE1 meshes (docs/stresses.md prints the same table), with
# the largest relative error to 92.7 each method may have there: a result that gets worse fails.
METHODS = ("average", "extrapolate", "spr")
# mesh: ((measured, bound on the relative error) for each of METHODS)
LE1_BOUNDS = {
    (6, 4, "quad"): ((51.66, 0.45), (83.60, 0.10), (74.59, 0.2)),
    (12, 8, "quad"): ((67.95, 0.27), (91.71, 0.012), (88.85, 0.045)),
    (24, 16, "quad"): ((78.85, 0.15), (93.91, 0.0135), (91.93, 0.009)),
    (48, 32, "quad"): ((85.30, 0.08), (93.89, 0.0130), (92.71, 0.0005)),
    (6, 4, "quad8"): ((52.20, 0.44), (90.11, 0.03), (91.97, 0.009)),
    (12, 8, "quad8"): ((67.43, 0.28), (92.62, 0.0012), (94.26, 0.018)),
    (12, 8, "triangle6"): ((75.42, 0.19), (92.98, 0.0032), (88.63, 0.045)),
}  # fmt: skip


@pytest.mark.parametrize("mesh", list(LE1_BOUNDS), ids=lambda m: f"{m[0]}x{m[1]}-{m[2]}")
def test_nafems_le1_stress_at_d(mesh):
    """NAFEMS LE1 σ_yy at D = (2, 0): the recovered values are within 2 % from 12 × 8 Q4
    (extrapolation) and 6 × 4 Q8, converge with the mesh, and beat the plain average of the
    centroid values (8 % low even at 48 × 32 Q4)."""
    result = le1(*mesh)
    for method, (measured, bound) in zip(METHODS, LE1_BOUNDS[mesh], strict=True):
        entry = result[f"le1_syy_D_{method}"]
        assert entry["reference"] == LE1_REFERENCE == 92.7
        assert entry["value"] == pytest.approx(measured, abs=0.006)
        assert entry["rel_error"] <= bound
    errors = {m: result[f"le1_syy_D_{m}"]["rel_error"] for m in METHODS}
    assert errors["extrapolate"] < errors["average"] and errors["spr"] < errors["average"]


def test_le1_recovered_stress_converges_towards_the_reference():
    """On the Q4 meshes 6 × 4 to 48 × 32 (values of the table above, checked there): the
    average and SPR rise monotonically towards 92.7; extrapolation's error shrinks sixfold."""
    q4 = [LE1_BOUNDS[(n, k, "quad")] for n, k in ((6, 4), (12, 8), (24, 16), (48, 32))]
    for i in (0, 2):  # average, spr
        values = [row[i][0] for row in q4]
        assert all(a < b < LE1_REFERENCE + 0.1 for a, b in zip(values, values[1:], strict=False))
    extrapolated = [abs(row[1][0] - LE1_REFERENCE) for row in q4]
    assert extrapolated[-1] < extrapolated[0] / 6


def test_the_docs_page_prints_this_table_and_its_examples_run():
    """docs/stresses.md: its LE1 rows are the measured values above, its code blocks run (the
    σ_yy at D and the bar's reaction they quote included)."""
    page = (Path(__file__).resolve().parents[2] / "docs" / "stresses.md").read_text()
    names = {"Q4": "quad", "Q8": "quad8", "T6": "triangle6", "T3": "triangle"}
    value = r" \| ([\d.]+)"
    row = r"^\| (\d+) × (\d+) (Q4|Q8|T6|T3) \| (\d+)" + 3 * value + r" \|$"
    rows = re.findall(row, page, flags=re.M)
    assert len(rows) == 12
    for n, k, kind, cells, *values in rows:
        assert int(cells) == int(n) * int(k) * (2 if kind in ("T3", "T6") else 1)
        key = (int(n), int(k), names[kind])
        if key in LE1_BOUNDS:
            assert [float(v) for v in values] == [m for m, _ in LE1_BOUNDS[key]]
    blocks = re.findall(r"```python\n(.*?)```", page, flags=re.S)
    assert len(blocks) == 3  # the third (the error estimate) runs in test_error_estimate.py
    env = {}
    exec(blocks[0], env)
    assert float(env["syy_d"]) == pytest.approx(93.91, abs=0.005)
    exec(blocks[1], env)
    assert float(env["force"]) == pytest.approx(0.25, rel=1e-10)


# ---------------------------------------------------------------------------- Solution API
def cantilever():
    grid = Grid((6, 3))
    model = Elasticity(grid, Isotropic(1.0, 0.3))
    model.fix(where=lambda x: x[:, 0] < 1e-9)
    model.add_force(box=([6, 0], [6, 0]), force=[0.0, -1.0])
    return grid, model


def test_solution_nodal_stress_methods_and_stress_at():
    grid, model = cantilever()
    sol = model.solve(torch.rand(grid.n_cells) + 0.5)
    gauss = sol.stress("gauss")
    torch.testing.assert_close(sol.stress("nodes"), extrapolate_to_nodes(grid, gauss))
    pts = sampling_points(grid.element)
    torch.testing.assert_close(
        sol.stress("nodes", method="spr"), patch_recovery(grid, sol.stress(pts), pts)
    )
    average = torchfem.quantities.average_to_nodes(grid, sol.stress("centroid")[:, :, 0])
    torch.testing.assert_close(sol.stress("nodes", method="average"), average)
    # at a node, stress_at is the nodal value; von Mises follows the method
    at = sol.stress_at(grid.nodes[[5, 9]], method="spr")
    torch.testing.assert_close(at, sol.stress("nodes", method="spr")[:, [5, 9]])
    assert sol.von_mises("nodes", method="average").shape == (1, grid.n_nodes)
    with pytest.raises(TorchFEMError, match="method must be 'extrapolate', 'spr' or 'average'"):
        sol.stress("nodes", method="max")
    with pytest.raises(TorchFEMError, match="at='nodes' only"):
        sol.stress("gauss", method="spr")


def test_gradcheck_recovered_von_mises_wrt_scale():
    grid, model = cantilever()
    s = (torch.rand(grid.n_cells) + 0.5).requires_grad_()

    def f(x):
        sol = model.solve(x)
        return torch.cat([sol.von_mises("nodes")[0], sol.von_mises("nodes", method="spr")[0]])

    assert gradcheck(f, (s,))
    assert gradcheck(lambda x: model.solve(x).stress_at([[2.3, 1.4]])[0, 0], (s,))


@pytest.mark.parametrize("module", [torchfem.recovery, torchfem.locate, torchfem.solution])
def test_docstring_examples(module):
    assert doctest.testmod(module, optionflags=doctest.ELLIPSIS).failed == 0
