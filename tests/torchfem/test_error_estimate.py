"""Zienkiewicz–Zhu energy-norm error estimate (torchfem.error_estimate, paper 004 §8).

Exactness where the recovered stress is exact (constant stress on distorted meshes of every
element type, linear stress on quadratic elements), the projection against a dense solve of
eq. 29, convergence and effectivity on the Lamé thick cylinder against its closed form, where
the per-cell errors are largest, and the bookkeeping: energies against u_eᵀ K_e u_e, scale as
a material factor, load cases, thickness, gradients, docs."""

import dataclasses
import doctest
import math
import re
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import as_cell_type
from torch.autograd import gradcheck

import torchfem.error_estimate
from torchfem import (
    Elasticity,
    ErrorEstimate,
    Grid,
    Isotropic,
    Mesh,
    TorchFEMError,
    energy_error,
    recovered_stress,
)
from torchfem.mesh_tools import hex_to_tetra, quad_to_triangle

ALL = ["quad", "quad8", "triangle", "triangle6", "hexahedron", "tetra", "tetra10", "wedge"]
ALL += ["wedge15"]
MAT = Isotropic(E=3.0, nu=0.3)


def distorted_mesh(cell_type, shape2=(4, 3), shape3=(3, 2, 2), distort=True):
    """A mesh of the type on a box whose interior nodes are moved (the box's faces stay flat,
    so a displacement prescribed on them pins down a linear or quadratic field); the split
    cells are straight-sided (mid-edge nodes at the middles)."""
    dim = 2 if cell_type in ("quad", "quad8", "triangle", "triangle6") else 3
    g = Grid(shape2 if dim == 2 else shape3)
    x = g.nodes.clone()
    top = x.max(0).values
    inside = ((x > 1e-9) & (x < top - 1e-9)).all(1)
    if distort:
        x[inside] += 0.2 * torch.sin(2.3 * x[inside] + 0.7 * x[inside].roll(1, 1))
    hexes = Mesh(x, g.cells, g.cell_type)
    return as_cell_type(hexes, cell_type)


def on_box(mesh):
    """Nodes on the faces of the mesh's bounding box (its boundary here)."""
    x = mesh.nodes
    lo, hi = x.min(0).values, x.max(0).values
    return ((x - lo).abs() < 1e-9).any(1) | ((x - hi).abs() < 1e-9).any(1)


def prescribed(mesh, field, material=MAT):
    """A model with the displacement ``field(x)`` prescribed on the box's faces."""
    model = Elasticity(mesh, material)
    sel = torch.nonzero(on_box(mesh)).reshape(-1)
    return model.fix(nodes=sel, value=field(mesh.nodes[sel]))


def voigt_strain(G):
    """Engineering Voigt strain of the displacement gradient G (d, d)."""
    if len(G) == 2:
        return torch.stack([G[0, 0], G[1, 1], G[0, 1] + G[1, 0]])
    return torch.stack(
        [G[0, 0], G[1, 1], G[2, 2], G[1, 2] + G[2, 1], G[0, 2] + G[2, 0], G[0, 1] + G[1, 0]]
    )


# ---------------------------------------------------------------------------- exactness
@pytest.mark.parametrize("method", ["projection", "patch", "average"])
@pytest.mark.parametrize("cell_type", ALL)
def test_constant_stress_is_recovered_exactly_and_the_error_vanishes(cell_type, method):
    """Patch test: a linear displacement (uniform stress) on a distorted mesh of every element
    type gives σ* = C ε at every node and η ≈ 0 for every recovery."""
    mesh = distorted_mesh(cell_type)
    d = mesh.dim
    G = torch.tensor([[2.0, 0.5, -0.3], [0.1, -1.0, 0.4], [0.7, 0.2, 1.5]])[:d, :d] * 1e-3
    model = prescribed(mesh, lambda x: x @ G.T + 0.01)
    sol = model.solve()
    exact = model.voigt()[0] @ voigt_strain(G)
    est = energy_error(sol, method=method)
    scale = float(exact.abs().max())
    assert float((est.recovered - exact).abs().max()) < 1e-10 * scale
    assert float(est.eta[0]) < 1e-10
    assert float(est.cell_eta.max()) < 1e-9
    assert float(est.energy_norm[0]) > 0
    assert est.method == method and est.recovered.shape == (1, mesh.n_nodes, len(exact))


def bending(x, kappa=2e-3, nu=MAT.nu):
    """Pure bending about the z axis: σ_xx = E κ y, every other stress zero (3D and plane
    stress); a quadratic displacement."""
    u = torch.zeros_like(x)
    y = x[:, 1] - 1.0
    u[:, 0] = kappa * x[:, 0] * y
    if x.shape[1] == 2:
        u[:, 1] = -0.5 * kappa * (x[:, 0] ** 2 + nu * y**2)
    else:
        z = x[:, 2] - 1.0
        u[:, 1] = -0.5 * kappa * (x[:, 0] ** 2 + nu * (y**2 - z**2))
        u[:, 2] = -kappa * nu * y * z
    return u


@pytest.mark.parametrize("method", ["projection", "patch"])
@pytest.mark.parametrize("cell_type", ["tetra10", "triangle6", "quad8", "wedge15"])
def test_linear_stress_of_quadratic_elements_is_recovered_exactly(cell_type, method):
    """Pure bending (quadratic displacement, linear stress): quadratic elements represent it
    exactly, the projection (and SPR) recovers it at the nodes and η ≈ 0. Simplices on a
    distorted mesh; Q8 and W15 on a regular one (their isoparametric map keeps quadratic
    fields only on affine cells)."""
    simplex = cell_type in ("tetra10", "triangle6")
    mesh = distorted_mesh(cell_type, shape2=(4, 2), shape3=(4, 2, 2), distort=simplex)
    sol = prescribed(mesh, bending).solve()
    est = energy_error(sol, method=method)
    exact = torch.zeros(mesh.n_nodes, mesh.element.n_voigt)
    exact[:, 0] = MAT.E * 2e-3 * (mesh.nodes[:, 1] - 1.0)
    assert float((est.recovered[0] - exact).abs().max()) < 1e-10 * float(exact.abs().max())
    assert float(est.eta[0]) < 1e-9


def test_linear_elements_do_not_recover_bending_exactly():
    """The control of the test above: T4 stresses are constant per cell, so bending leaves a
    real error (η ≈ 0.4 on this mesh), and the estimate sees it."""
    mesh = distorted_mesh("tetra", shape3=(4, 2, 2))
    est = energy_error(prescribed(mesh, bending).solve())
    assert 0.2 < float(est.eta[0]) < 0.8


def test_projection_solves_eq_29_as_a_dense_system():
    """σ̄* = M⁻¹ ∫ Nᵀ σ_h with M = ∫ Nᵀ N: a dense assembly from the element's own mass matrix
    and the Gauss-point stresses of Solution.stress, on a curved T10 mesh with two load
    cases; every backend gives the same."""
    mesh = lame_cylinder(2, order=2)
    model = lame_model(mesh)
    sol = model.solve(forces=model.forces * torch.tensor([[1.0], [-0.5]]))
    el = mesh.element
    coords = mesh.cell_coords()
    scalar = el.mass(coords)[:, ::3, ::3]  # (c, k, k) ∫ N_a N_b, the x-block
    M = np.zeros((mesh.n_nodes, mesh.n_nodes))
    cells = mesh.cells.numpy()
    np.add.at(M, (cells[:, :, None], cells[:, None, :]), scalar.numpy())
    pts, _ = el.rule(el.mass_degree)
    _, dV, _ = el.gradients(coords, degree=el.mass_degree)
    N = torch.as_tensor(el.shape(pts))
    fe = torch.einsum("qa,lcqv,cq->lcav", N, sol.stress(pts), dV).numpy()
    b = np.zeros((2, mesh.n_nodes, 6))
    for case in range(2):
        np.add.at(b[case], cells, fe[case])
    want = np.stack([np.linalg.solve(M, b[case]) for case in range(2)])
    scale = np.abs(want).max()
    for backend in ("auto", "splu", "pcg"):
        got = recovered_stress(sol, backend=backend).numpy()
        assert np.abs(got - want).max() < 1e-9 * scale, backend
    np.testing.assert_allclose(want[1], -0.5 * want[0], atol=1e-12 * scale)


# ---------------------------------------------------------------------------- Lamé cylinder
A_IN, B_OUT, P, NU = 1.0, 2.0, 1.0, 0.3
LAME_A = P * A_IN**2 / (B_OUT**2 - A_IN**2)
LAME_B = P * A_IN**2 * B_OUT**2 / (B_OUT**2 - A_IN**2)


def lame_cylinder(nr, order):
    """A quarter of the thick cylinder a = 1 ≤ r ≤ b = 2, one layer of thickness h = (b − a)/nr:
    an nr × 2nr × 1 grid mapped to polar coordinates node by node (mid-edge nodes included, so
    T10 faces are curved), split into tetrahedra."""
    tet = hex_to_tetra(Grid((nr, 2 * nr, 1)), order=order)
    x = tet.nodes
    r = A_IN + (B_OUT - A_IN) * x[:, 0] / nr
    th = 0.5 * math.pi * x[:, 1] / (2 * nr)
    nodes = torch.stack([r * torch.cos(th), r * torch.sin(th), x[:, 2] * (B_OUT - A_IN) / nr], 1)
    return Mesh(nodes, tet.cells, tet.cell_type)


def lame_model(mesh):
    """Internal pressure P, symmetry planes x = 0 and y = 0, u_z = 0 on both faces (plane
    strain), E = 1, ν = 0.3."""
    t = float(mesh.nodes[:, 2].max())
    model = Elasticity(mesh, Isotropic(E=1.0, nu=NU))
    model.fix(where=lambda x: x[:, 1].abs() < 1e-9, dofs="y")
    model.fix(where=lambda x: x[:, 0].abs() < 1e-9, dofs="x")
    model.fix(where=lambda x: (x[:, 2].abs() < 1e-9) | ((x[:, 2] - t).abs() < 1e-9), dofs="z")
    inner = mesh.select_faces(lambda x: (x[:, :2].norm(dim=1) - A_IN).abs() < 1e-9)
    return model.add_pressure(inner, P)


def lame_stress(X):
    """Closed-form Cartesian Voigt stress (..., 6) at points X (..., 3): σ_r, σ_θ = A ∓ B/r²,
    σ_z = 2νA (plane strain)."""
    r2 = X[..., 0] ** 2 + X[..., 1] ** 2
    sr, st = LAME_A - LAME_B / r2, LAME_A + LAME_B / r2
    c2, s2, cs = X[..., 0] ** 2 / r2, X[..., 1] ** 2 / r2, X[..., 0] * X[..., 1] / r2
    z = torch.zeros_like(sr)
    sz = 2 * NU * LAME_A + z
    return torch.stack([sr * c2 + st * s2, sr * s2 + st * c2, sz, z, z, (sr - st) * cs], -1)


def true_error(sol, degree=8):
    """Per-cell and global exact energy-norm error [∫ (σ − σ_h)ᵀ D⁻¹ (σ − σ_h)]^½, by a
    degree-8 rule (n_cells,), ()."""
    mesh = sol.model.mesh
    el = mesh.element
    pts, _ = el.rule(degree)
    coords = mesh.cell_coords()
    X = torch.einsum("qa,cai->cqi", torch.as_tensor(el.shape(pts)), coords)
    _, dV, _ = el.gradients(coords, degree=degree)
    e = lame_stress(X) - sol.stress(pts)[0]
    cell = torch.einsum("cqv,vw,cqw,cq->c", e, torch.linalg.inv(sol.model.voigt()[0]), e, dV)
    return cell.sqrt(), cell.sum().sqrt()


SIZES = {2: (2, 4, 8), 1: (4, 8, 16)}


@pytest.fixture(scope="module")
def lame():
    """{order: [(mesh, solution, true cell errors, true error) per size]}."""
    out = {}
    for order, sizes in SIZES.items():
        out[order] = []
        for nr in sizes:
            mesh = lame_cylinder(nr, order)
            sol = lame_model(mesh).solve()
            out[order].append((mesh, sol, *true_error(sol)))
    return out


# effectivity ‖e_est‖ / ‖e_true‖ measured on the three meshes of each order (docs/stresses.md
# prints them), and the band each must stay in
EFFECTIVITY = {
    (2, "projection"): ((0.578, 0.536, 0.514), (0.48, 0.62)),
    (2, "patch"): ((1.003, 0.940, 0.910), (0.85, 1.06)),
    (1, "projection"): ((0.898, 0.952, 0.977), (0.85, 1.03)),
    (1, "patch"): ((0.959, 1.000, 1.019), (0.9, 1.06)),
}


@pytest.mark.parametrize("order, method", list(EFFECTIVITY), ids=lambda v: str(v))
def test_lame_cylinder_convergence_and_effectivity(lame, order, method):
    """η falls as h² for T10 (× ≥ 3.5 per halving, measured 3.8-4.0) and as h for T4 (× ≥ 1.8,
    measured 1.83-1.94), as the exact error does; the estimate stays within a fixed factor of
    the exact error (the effectivity index): 0.51-0.58 for the T10 projection (L2-projected
    quadratic stresses are not superconvergent, whence the paper's factor 1.5), 0.91-1.0 for
    T10 SPR, and approaching 1 for T4 (0.90, 0.95, 0.98 with the projection)."""
    measured, (lo, hi) = EFFECTIVITY[(order, method)]
    etas, true_etas, effs = [], [], []
    for _, sol, _, true in lame[order]:
        est = energy_error(sol, method=method)
        etas.append(float(est.eta[0]))
        true_etas.append(float(true / est.energy_norm[0]))
        effs.append(float(est.error_norm[0] / true))
    np.testing.assert_allclose(effs, measured, atol=2e-3)
    assert all(lo <= e <= hi for e in effs)
    rate = 3.5 if order == 2 else 1.8
    assert all(a / b >= rate for a, b in zip(etas, etas[1:], strict=False))
    assert all(a / b >= rate for a, b in zip(true_etas, true_etas[1:], strict=False))
    if order == 1 and method == "projection":  # asymptotically exact for linear elements
        assert abs(1 - effs[2]) < abs(1 - effs[1]) < abs(1 - effs[0])
    if order == 2 and method == "projection":  # the paper's correction brings it near 1
        corrected = energy_error(lame[2][-1][1], correction=1.5)
        assert 0.72 < float(corrected.error_norm[0] / lame[2][-1][3]) < 0.85


@pytest.mark.parametrize("order", [2, 1])
def test_cell_errors_are_largest_at_the_inner_radius(lame, order):
    """The stress gradient is steepest at r = a: there the per-cell relative errors are
    largest (on average 2.4× (T10) and 1.7× (T4) those of the outer ring, as the exact ones),
    the largest cell error is in the inner ring, and the estimated cell errors follow the
    exact ones (correlation 0.93 and 0.96)."""
    mesh, sol, cell_true, _ = lame[order][1]
    est = energy_error(sol)
    r = mesh.centroids()[:, :2].norm(dim=1)
    h = (B_OUT - A_IN) / SIZES[order][1]
    inner, outer = r < A_IN + h, r > B_OUT - h
    eta = est.cell_eta[0]
    assert float(eta[inner].mean()) > (2.2 if order == 2 else 1.6) * float(eta[outer].mean())
    assert bool(inner[est.cell_error_norm[0].argmax()]) and bool(inner[eta.argmax()])
    corr = torch.corrcoef(torch.stack([est.cell_error_norm[0], cell_true]))[0, 1]
    assert float(corr) > (0.9 if order == 2 else 0.94)


# ---------------------------------------------------------------------------- bookkeeping
def cantilever2d(cell_type="quad", thickness=None):
    """A distorted 6 × 2 cantilever, clamped at x = 0, two tip load cases (forces (2, n_dofs));
    ``thickness(n_cells)`` gives a per-cell thickness."""
    mesh = distorted_mesh(cell_type, shape2=(6, 2))
    t = None if thickness is None else thickness(mesh.n_cells)
    model = Elasticity(mesh, MAT, thickness=t)
    model.fix(where=lambda x: x[:, 0] < 1e-9)
    tip = mesh.select_nodes(lambda x: x[:, 0] > 6 - 1e-9)
    f = torch.zeros(2, mesh.n_nodes, 2)
    f[0, tip, 1] = -1.0 / len(tip)
    f[1, tip, 0] = 1.0 / len(tip)
    return model, f.reshape(2, -1)


def deformation_energy(sol, scale):
    """u_eᵀ K_e u_e per case and cell (2D) with each cell's mean translation and rotation
    taken out of u_e first (they are in K_e's null space, and cancel in floating point)."""
    model = sol.model
    x = model.mesh.cell_coords()
    x = x - x.mean(1, keepdim=True)
    u = sol.cell_displacements().reshape(len(sol.u), *x.shape)
    w = (x[..., 0] * u[..., 1] - x[..., 1] * u[..., 0]).sum(2) / (x**2).sum((1, 2))
    rigid = u.mean(2, keepdim=True) + w[..., None, None] * torch.stack([-x[..., 1], x[..., 0]], -1)
    d = (u - rigid).flatten(2)
    return torch.einsum("lci,cij,lcj->lc", d, model.element_stiffness(scale), d)


@pytest.mark.parametrize("cell_type", ["quad8", "triangle6"])
def test_energy_norms_are_the_element_energies_with_scale_thickness_and_cases(cell_type):
    """‖u‖_e² = u_eᵀ K_e u_e (twice Solution.strain_energy) per cell and case, with a
    per-cell scale and a per-cell thickness; the global norms are the cell sums; the errors
    carry the correction factor; both η follow their definitions; each load case is the
    estimate of its own solve."""
    model, f = cantilever2d(cell_type, thickness=lambda n: torch.linspace(0.5, 1.5, n))
    n = model.mesh.n_cells
    scale = torch.linspace(0.2, 1.0, n)
    sol = model.solve(scale, forces=f)
    est = energy_error(sol)
    torch.testing.assert_close(est.cell_energy_norm**2, 2 * sol.strain_energy(), rtol=1e-8, atol=0)
    # u_eᵀ K_e u_e cancels the cells' rigid rotation (to 6e-10 here); without it, to 1e-11
    torch.testing.assert_close(
        est.cell_energy_norm**2, deformation_energy(sol, scale), rtol=1e-11, atol=0
    )
    torch.testing.assert_close(est.energy_norm**2, (est.cell_energy_norm**2).sum(1))
    torch.testing.assert_close(est.error_norm**2, (est.cell_error_norm**2).sum(1))
    torch.testing.assert_close(est.eta, est.error_norm / est.energy_norm)
    zz = est.error_norm / (est.energy_norm**2 + est.error_norm**2).sqrt()
    torch.testing.assert_close(est.eta_zz, zz)
    assert bool((est.eta_zz < est.eta).all())
    torch.testing.assert_close(est.cell_eta, est.cell_error_norm / est.cell_energy_norm)
    assert est.error_norm.shape == (2,) and est.cell_eta.shape == (2, n)
    corrected = energy_error(sol, correction=1.5)
    torch.testing.assert_close(corrected.cell_error_norm, 1.5 * est.cell_error_norm)
    torch.testing.assert_close(corrected.eta, 1.5 * est.eta)
    assert corrected.correction == 1.5 and est.correction == 1.0
    for case in range(2):  # each case as if solved alone
        alone = energy_error(model.solve(scale, forces=f[case]))
        torch.testing.assert_close(alone.cell_error_norm[0], est.cell_error_norm[case])
        torch.testing.assert_close(alone.recovered[0], est.recovered[case])
    # a uniform thickness cancels in η and scales the norms by its square root
    thin, _ = cantilever2d(cell_type, thickness=lambda n: torch.full((n,), 0.25))
    unit, _ = cantilever2d(cell_type)
    a, b = energy_error(thin.solve(forces=f / 4)), energy_error(unit.solve(forces=f))
    torch.testing.assert_close(a.eta, b.eta)
    torch.testing.assert_close(a.energy_norm, b.energy_norm / 2)


def test_scale_acts_as_a_material_factor():
    """A per-cell scale s_e is the material s_e D: the estimate equals that of the solve with
    C = s_e D per cell; a uniform scale leaves η unchanged and divides the norms by √s under
    the same loads."""
    mesh = distorted_mesh("tetra10", shape3=(3, 2, 1))
    model = Elasticity(mesh, MAT).fix(where=lambda x: x[:, 0] < 1e-9)
    model.add_force(where=lambda x: x[:, 0] > 3 - 1e-9, force=[0.0, 0.0, -0.1])
    s = torch.rand(mesh.n_cells) + 0.2
    by_scale = energy_error(model.solve(s))
    by_material = energy_error(model.solve(C=s[:, None, None] * model.voigt()))
    for field in ("cell_error_norm", "cell_energy_norm", "eta", "recovered"):
        torch.testing.assert_close(getattr(by_scale, field), getattr(by_material, field))
    one, four = energy_error(model.solve()), energy_error(model.solve(torch.full_like(s, 4.0)))
    torch.testing.assert_close(four.eta, one.eta)
    torch.testing.assert_close(four.energy_norm, one.energy_norm / 2)


def test_a_void_cell_counts_zero():
    """A cell of scale 0 (its nodes held by the cells around it) carries no stress and no
    error; the others' norms stay finite."""
    grid = Grid((4, 4))
    model = Elasticity(grid, MAT).fix(where=lambda x: x[:, 0] < 1e-9)
    model.add_force(where=lambda x: x[:, 0] > 4 - 1e-9, force=[0.0, -0.1])
    s = torch.ones(grid.n_cells)
    hole = grid.select_cells(box=([1, 1], [2, 2]))
    s[hole] = 0.0
    est = energy_error(model.solve(s))
    assert float(est.cell_error_norm[0, hole]) == 0.0 == float(est.cell_energy_norm[0, hole])
    assert float(est.cell_eta[0, hole]) == 0.0
    assert bool(torch.isfinite(est.cell_eta).all()) and 0 < float(est.eta[0]) < 1


def test_cells_restricts_a_density_design_to_its_solid():
    """A T10 bracket with a void region at s = 1e-9: over every cell η is dominated by the
    void (σ* continuous across the jump, a compliance 1e9 times the solid's); over the solid
    cells (``cells=``) it is the estimate of the solid part meshed and solved alone."""
    g = Grid((6, 2, 2))
    tet = hex_to_tetra(g, order=2)
    centre = tet.centroids()
    solid = ~((centre[:, 0] > 2) & (centre[:, 0] < 4) & (centre[:, 1] > 1))  # a notch
    s = torch.where(solid, 1.0, 1e-9)

    def loaded(mesh):
        model = Elasticity(mesh, MAT).fix(where=lambda x: x[:, 0] < 1e-9)
        return model.add_force(where=lambda x: x[:, 0] > 6 - 1e-9, force=[0.0, 0.0, -0.01])

    design = loaded(tet).solve(s)
    everything = energy_error(design)
    restricted = energy_error(design, cells=solid)
    part = Mesh(tet.nodes, tet.cells[solid], "tetra10", validate=False).without_unused_nodes()
    alone = energy_error(loaded(part).solve())
    assert float(everything.eta[0]) > 10
    assert float(restricted.eta[0]) == pytest.approx(float(alone.eta[0]), rel=1e-6)
    torch.testing.assert_close(
        restricted.cell_error_norm[0, solid], alone.cell_error_norm[0], rtol=1e-5, atol=1e-12
    )
    assert float(restricted.cell_error_norm[0, ~solid].abs().max()) == 0.0
    by_index = energy_error(design, cells=torch.nonzero(solid).reshape(-1))
    torch.testing.assert_close(by_index.eta, restricted.eta)
    with pytest.raises(TorchFEMError, match="cells= needs method='projection'"):
        energy_error(design, cells=solid, method="patch")
    with pytest.raises(TorchFEMError, match="selects no cell"):
        energy_error(design, cells=torch.zeros(tet.n_cells, dtype=torch.bool))


def test_given_recovery_methods_and_errors():
    model, f = cantilever2d()
    sol = model.solve(forces=f)
    for method in ("patch", "average", "extrapolate"):
        given = energy_error(sol, recovered_stress(sol, method))
        by_name = energy_error(sol, method=method)
        torch.testing.assert_close(given.eta, by_name.eta)
        assert given.method == "given" and by_name.method == method
    torch.testing.assert_close(recovered_stress(sol, "patch"), sol.stress("nodes", method="spr"))
    est = energy_error(sol)
    assert isinstance(est, ErrorEstimate) and est.degree == model.mesh.element.mass_degree
    with pytest.raises(dataclasses.FrozenInstanceError):
        est.eta = None
    # the projection beats the plain average on this smooth-ish problem
    assert float(est.eta[0]) < float(energy_error(sol, method="average").eta[0])
    with pytest.raises(TorchFEMError, match="method must be one of"):
        energy_error(sol, method="spr")
    with pytest.raises(TorchFEMError, match="method must be one of"):
        recovered_stress(sol, "nodal")
    with pytest.raises(TorchFEMError, match="recovered must be"):
        energy_error(sol, est.recovered[:1])
    with pytest.raises(TorchFEMError, match="correction"):
        energy_error(sol, correction=0.0)


def test_float32_meshes_give_the_float64_estimate():
    """A float32 model runs the same estimate (the projection's CG stops at 100 ε there)."""
    est = {}
    for dtype in (torch.float32, torch.float64):
        mesh = hex_to_tetra(Grid((4, 2, 2), dtype=dtype), order=2)
        model = Elasticity(mesh, MAT).fix(where=lambda x: x[:, 0] < 1e-9)
        model.add_force(where=lambda x: x[:, 0] > 4 - 1e-6, force=[0.0, 0.0, -1e-3])
        est[dtype] = energy_error(model.solve())
    assert est[torch.float32].recovered.dtype == torch.float32
    single, double = (float(est[t].eta[0]) for t in (torch.float32, torch.float64))
    assert single == pytest.approx(double, rel=1e-4)


def test_gradients_in_scale_and_nodes():
    """η is differentiable in the design (the scale) and in the node coordinates, through the
    projection's solve (float64 gradcheck)."""
    g = Grid((3, 2))
    mesh = quad_to_triangle(Mesh(g.nodes, g.cells, "quad"), 2)
    model = Elasticity(mesh, MAT).fix(where=lambda x: x[:, 0] < 1e-9)
    model.add_force(where=lambda x: x[:, 0] > 3 - 1e-9, force=[0.0, -0.1])
    s = (torch.rand(mesh.n_cells) + 0.5).requires_grad_()
    assert gradcheck(lambda s: energy_error(model.solve(s)).eta, (s,))
    x = mesh.nodes.clone().requires_grad_()
    assert gradcheck(lambda x: energy_error(model.solve(nodes=x)).cell_eta, (x,))


# ---------------------------------------------------------------------------- docs
def test_docstring_examples():
    result = doctest.testmod(torchfem.error_estimate, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


def test_the_docs_section_prints_the_measured_table_and_its_example_runs(lame):
    """docs/stresses.md, 'Error estimate': the effectivity indices of its table are those
    measured above, and its example runs and prints the η it quotes."""
    page = (Path(__file__).resolve().parents[2] / "docs" / "stresses.md").read_text()
    section = page[page.index("## Error estimate") :]
    for (order, method), (measured, _) in EFFECTIVITY.items():
        name = "T10" if order == 2 else "T4"
        for nr, eff in zip(SIZES[order], measured, strict=True):
            row = rf"^\| {name} \| {nr} \| .*\| {method} \| .*\| {eff:.3f} \|$"
            assert re.search(row, section, flags=re.M), (name, nr, method)
    (block,) = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    env = {}
    exec(block, env)
    quoted = float(re.search(r"# η = ([\d.]+) %", block).group(1))
    assert 100 * float(env["est"].eta[0]) == pytest.approx(quoted, abs=0.01)
