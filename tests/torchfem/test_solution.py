"""What a Solution reports besides the displacements: the solver's diagnostics (against an
independently measured residual) and the stress of the solid material (against closed forms)."""

import pytest
import torch

from torchfem import Elasticity, Grid, Isotropic
from torchfem.linalg import available_backends


def cantilever(shape, n_cases=1):
    grid = Grid(shape)
    model = Elasticity(grid, Isotropic(1.0, 0.3))
    model.fix(where=lambda x: x[:, 0] < 1e-9)
    end = [shape[0], 0] + [0] * (len(shape) - 2)
    down = [0.0, -1.0, 0.0][: grid.dim]
    model.add_force(box=(end, [shape[0], 0] + list(shape[2:])), force=down)
    if n_cases > 1:
        model.add_force(
            where=lambda x: x[:, 1] > shape[1] - 1e-9, force=[1.0, 0.5, 0.2][: grid.dim], case=1
        )
    return grid, model


def true_residual(model, sol) -> float:
    """‖f − K u‖ / ‖f‖ on the free dofs from the assembled matrix, the largest over the cases."""
    asm = model.assembler
    K = asm.pattern.torch(asm.values(model.element_stiffness(sol.scale))).to_dense()
    u = asm.reduce(sol.u.reshape(len(sol.u), -1).detach()).T
    f = asm.reduce(sol.f.reshape(len(sol.f), -1)).T
    r = torch.linalg.vector_norm(f - K @ u, dim=0) / torch.linalg.vector_norm(f, dim=0)
    return float(r.max())


# ---------------------------------------------------------------------------- diagnostics
def test_direct_solves_report_the_backend_auto_chose():
    grid, model = cantilever((8, 4))
    sol = model.solve(torch.rand(grid.n_cells) + 0.5)
    d = sol.diagnostics
    assert d.requested == "auto"
    assert d.backend == ("pardiso" if "pardiso" in available_backends() else "splu")
    assert d.iterations is None and d.residual is None and not d.matrix_free
    d = model.solve(backend="splu").diagnostics
    assert (d.backend, d.requested, d.iterations, d.residual) == ("splu", "splu", None, None)


def test_matrix_free_multigrid_reports_cg_iterations_and_its_true_residual():
    grid, model = cantilever((8, 4, 4), n_cases=2)
    model.solver_options = {"coarse_size": 60, "rtol": 1e-8}
    scale = 1e-3 + torch.rand(grid.n_cells) ** 3
    sol = model.solve(scale, backend="multigrid")
    d = sol.diagnostics
    assert d.backend == "multigrid" and d.matrix_free and d.requested == "multigrid"
    assert 1 <= d.iterations < 100
    assert d.residual <= 1e-8  # CG stops once every load case is below rtol
    assert d.residual == pytest.approx(true_residual(model, sol), rel=1e-3)
    assert model.solve(torch.ones(grid.n_cells), backend="multigrid").diagnostics.iterations < 25


def test_auto_reports_the_matrix_free_path_on_large_3d_grids():
    grid, model = cantilever((30, 15, 15))  # 23k free dofs: above MULTIGRID_MIN_DOFS_3D
    d = model.solve().diagnostics
    assert (d.requested, d.backend, d.matrix_free) == ("auto", "multigrid", True)
    assert d.iterations > 0 and d.residual <= 1e-10


@pytest.mark.parametrize("backend", ["pcg", "amg", "multigrid"])
def test_assembled_iterative_backends_report_iterations_and_residual(backend):
    if backend not in available_backends():
        pytest.skip(f"{backend} does not load here")
    grid, model = cantilever((6, 3, 3), n_cases=2)
    model.solver_options = {"rtol": 1e-9, "coarse_size": 60}
    C = Isotropic(torch.rand(grid.n_cells) + 0.5, 0.3).voigt(3)  # per-cell: the CSR path
    sol = model.solve(C=C, backend=backend)
    d = sol.diagnostics
    assert d.backend == backend and not d.matrix_free and d.iterations >= 1
    asm = model.assembler
    K = asm.pattern.torch(asm.values(model.element_stiffness(C=C))).to_dense()
    u = asm.reduce(sol.u.reshape(2, -1)).T
    f = asm.reduce(sol.f.reshape(2, -1)).T
    measured = torch.linalg.vector_norm(f - K @ u, dim=0) / torch.linalg.vector_norm(f, dim=0)
    assert d.residual <= 1e-8 and d.residual == pytest.approx(float(measured.max()), rel=1e-3)


# ---------------------------------------------------------------------------- solid stress
def test_solid_stress_of_a_uniaxial_bar_is_the_porous_stress_over_the_scale():
    """A plane-stress bar L × h, thickness t, on rollers at x = 0, pulled by P at x = L, its
    columns of cells alternately at stiffness scale 0.25 and 0.75 (in series; ν = 0, so that
    the columns do not constrain each other's contraction): every cell carries σ_xx = P / (h t),
    σ_yy = τ = 0; the solid material at the same strain carries σ_xx / s, von Mises |σ_xx| / s."""
    L, h, t, P = 6.0, 2.0, 0.5, 3.0
    grid = Grid((6, 2), cell_size=1.0)
    model = Elasticity(grid, Isotropic(200.0, 0.0), thickness=t)
    model.fix(where=lambda x: x[:, 0] < 1e-9, dofs="x")
    model.fix(nodes=torch.tensor([0]), dofs="y")
    right = grid.select_nodes(lambda x: x[:, 0] > L - 1e-9)
    weights = torch.tensor([0.25, 0.5, 0.25])[:, None] * torch.tensor([[P, 0.0]])  # consistent
    model.add_force(nodes=right, force=weights[torch.argsort(torch.argsort(grid.nodes[right, 1]))])
    s = 0.25 + 0.5 * (torch.arange(grid.shape[0]) % 2).repeat_interleave(grid.shape[1]).double()
    sol = model.solve(s)
    sigma = P / (h * t)
    porous, solid = sol.stress()[0, :, 0], sol.stress(solid=True)[0, :, 0]
    expected = torch.zeros_like(porous)
    expected[:, 0] = sigma
    assert torch.allclose(porous, expected, rtol=0, atol=1e-10 * sigma)
    assert torch.allclose(solid, expected / s[:, None], rtol=0, atol=1e-10 * sigma)
    vm = sol.von_mises(solid=True)[0, :, 0]
    assert torch.allclose(vm, sigma / s, rtol=1e-10)
    assert torch.allclose(sol.von_mises()[0, :, 0], torch.full_like(vm, sigma), rtol=1e-10)
    nodal = sol.stress("nodes", solid=True)[0, :, 0]  # a node between cells 0.25 and 0.75
    assert float(nodal.max()) == pytest.approx(sigma / 0.25, rel=1e-10)


def test_solid_stress_is_the_default_without_a_scale():
    grid, model = cantilever((4, 2))
    sol = model.solve()
    assert torch.equal(sol.stress(solid=True), sol.stress())
