"""Solves, adjoints and the checks that guard them."""

import pytest
import torch
from torch.autograd import gradcheck

from torchfem import Elasticity, Grid, Isotropic, TorchFEMError, UnderConstrainedError
from torchfem.linalg import available_backends, solve


def cantilever2d(n=(6, 3)):
    grid = Grid(n)
    model = Elasticity(grid, Isotropic(1.0, 0.3))
    model.fix(where=lambda x: x[:, 0] < 1e-9)
    model.add_force(box=([n[0], 0], [n[0], 0]), force=[0.0, -1.0])
    return grid, model


@pytest.mark.parametrize("backend", available_backends())
def test_backends_agree(backend):
    grid, model = cantilever2d((10, 4))
    scale = torch.rand(grid.n_cells) + 0.1
    ref = model.solve(scale, backend="splu").u
    assert torch.allclose(model.solve(scale, backend=backend).u, ref, rtol=1e-8, atol=1e-10)


def test_gradcheck_solve_values_and_rhs():
    grid, model = cantilever2d((3, 2))
    asm = model.assembler
    pattern = asm.pattern
    # symmetric parametrisation: K is symmetric, so its values are perturbed in pairs
    values = asm.values(model.element_stiffness(torch.rand(grid.n_cells) + 0.5))
    key = pattern.row * pattern.n + pattern.col
    tkey = pattern.col * pattern.n + pattern.row
    transpose = torch.searchsorted(key, tkey)
    b = torch.randn(pattern.n, 2)

    def f(v, rhs):
        return solve(pattern, 0.5 * (v + v[transpose]), rhs)

    assert gradcheck(f, (values.clone().requires_grad_(), b.requires_grad_()))


def test_gradcheck_compliance_wrt_cell_stiffness():
    grid, model = cantilever2d((3, 2))
    E = (torch.rand(grid.n_cells) + 0.5).requires_grad_()
    assert gradcheck(lambda e: model.solve(e).compliance(), (E,))


def test_gradcheck_displacements_wrt_nodes():
    grid = Grid((2, 2, 1))
    model = Elasticity(grid, Isotropic(1.0, 0.3))
    model.fix(where=lambda x: x[:, 0] < 1e-9)
    model.add_force(where=lambda x: x[:, 0] > 2 - 1e-9, force=[0.0, 0.0, -1.0])
    nodes = (grid.nodes + 0.05 * torch.randn_like(grid.nodes)).requires_grad_()
    assert gradcheck(lambda x: model.solve(nodes=x).u[0, -1], (nodes,))


def test_gradcheck_von_mises_aggregates():
    from torchfem import ks, p_norm

    grid, model = cantilever2d((3, 2))
    E = (torch.rand(grid.n_cells) + 0.5).requires_grad_()

    def agg(e):
        vm = model.solve(e).von_mises()[0, :, 0]
        return torch.stack([p_norm(vm, 8.0), ks(vm, 10.0)])

    assert gradcheck(agg, (E,))


def test_compliance_gradient_needs_no_second_solve():
    """Compliance's adjoint equals the forward solution (self-adjoint load)."""
    grid, model = cantilever2d((8, 4))
    E = torch.ones(grid.n_cells, requires_grad=True)
    sol = model.solve(E)
    sol.compliance().backward()
    ue = sol.cell_displacements()[0].detach()
    Ke = model.element_stiffness()
    expected = -torch.einsum("ci,cij,cj->c", ue, Ke, ue)
    assert torch.allclose(E.grad, expected, rtol=1e-10)


def test_multiple_load_cases_are_columns():
    grid, model = cantilever2d((6, 3))
    model.add_force(box=([6, 3], [6, 3]), force=[1.0, 0.0], case=1)
    sol = model.solve()
    assert sol.u.shape == (2, grid.n_nodes, 2)
    single = Elasticity(grid, Isotropic(1.0, 0.3))
    single.fix(where=lambda x: x[:, 0] < 1e-9)
    single.add_force(box=([6, 3], [6, 3]), force=[1.0, 0.0])
    assert torch.allclose(sol.u[1], single.solve().u[0])
    assert sol.compliance().shape == (2,)


def test_under_constrained_reports_modes():
    grid = Grid((4, 2))
    model = Elasticity(grid)
    model.fix(box=([0, 0], [0, 2]), dofs="x")
    model.add_force(box=([4, 0], [4, 0]), force=[0, -1])
    with pytest.raises(UnderConstrainedError, match="translation y"):
        model.solve()
    free = Elasticity(Grid((2, 2, 2)))
    free.add_force(nodes=[0], force=[1.0, 0, 0])
    with pytest.raises(UnderConstrainedError, match="6 rigid-body"):
        free.solve()


def test_bad_parameters_raise_clear_errors():
    grid, model = cantilever2d((4, 2))
    with pytest.raises(TorchFEMError, match="NaN"):
        model.solve(torch.full((grid.n_cells,), float("nan")))
    with pytest.raises(TorchFEMError, match="negative"):
        model.solve(-torch.ones(grid.n_cells))
    with pytest.raises(TorchFEMError, match="shape"):
        model.solve(torch.ones(3))
    with pytest.raises(TorchFEMError, match="Poisson"):
        Isotropic(1.0, 0.5)
    with pytest.raises(TorchFEMError, match="positive"):
        Isotropic(-1.0, 0.3)


def test_mesh_cell_matrices_are_kept_unless_they_carry_gradients():
    """A general Mesh keeps its per-cell matrices after the first call (design loops ask every
    iteration); a material with requires_grad is recomputed so each backward has its graph."""
    import torch

    from torchfem import Elasticity, Grid, Isotropic, Mesh

    grid = Grid((3, 2, 2))
    nodes = grid.nodes.clone()
    nodes[:, 0] *= 1 + 0.1 * nodes[:, 1]  # distorted: cells differ
    mesh = Mesh(nodes, grid.cells, cell_type="hexahedron")
    model = Elasticity(mesh, Isotropic(E=2.0, nu=0.3))
    K1 = model.element_stiffness()
    assert model.element_stiffness() is K1
    fresh = mesh.element.stiffness(mesh.cell_coords(), model.voigt(), model.thickness)
    torch.testing.assert_close(K1, fresh, rtol=0, atol=0)
    E = torch.tensor(2.0, requires_grad=True)
    graded = Elasticity(mesh, Isotropic(E=E, nu=0.3))
    for _ in range(2):  # a cached graph would fail on the second backward
        graded.element_stiffness().diagonal(dim1=1, dim2=2).sum().backward()
    # K is linear in E: each backward adds d(tr K)/dE = tr K(E = 2) / 2
    trace = K1.diagonal(dim1=1, dim2=2).sum()
    torch.testing.assert_close(E.grad, trace, rtol=1e-13, atol=0)


@pytest.mark.parametrize("shape", [(6, 4), (3, 2, 2)])
def test_scaled_values_map_matches_scatter_and_gradcheck(shape):
    """From the second call a Grid's K values come from a linear map of the cell scales: same
    values as the per-cell scatter (with fixed dofs dropped), exact gradients."""
    g = Grid(shape)
    fe = Elasticity(g, Isotropic(E=1.0, nu=0.3))
    fe.fix(g.select_nodes(where=lambda x: x[:, 0] < 1e-9))
    fe.add_force(g.select_nodes(where=lambda x: x[:, 0] > shape[0] - 1e-9), force=[0.0, -1.0]
                 + [0.0] * (len(shape) - 2))  # fmt: skip
    asm, K0 = fe.assembler, fe._reference_stiffness
    s = torch.rand(g.n_cells) + 0.1
    ref = asm.values(K0.expand(g.n_cells, -1, -1) * s[:, None, None])
    for call in range(3):
        assert torch.allclose(asm.scaled_values(K0, s), ref, rtol=0, atol=1e-14)
        assert (asm._shared[1] is not None) == (call > 0)  # the map from the second call
    x = s.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda t: asm.scaled_values(K0, t), (x,))
    assert torch.autograd.gradcheck(lambda t: fe.solve(t).compliance(), (x,))


def test_add_force_total_splits_the_resultant_evenly():
    grid = Grid((4, 3))
    model = Elasticity(grid)
    edge = grid.select_nodes(box=([4, 0], [4, 3]))
    model.add_force(box=([4, 0], [4, 3]), force=[2.0, -6.0], total=True)
    F = model.forces.view(-1, 2)
    torch.testing.assert_close(F.sum(0), torch.tensor([2.0, -6.0], dtype=F.dtype), rtol=0, atol=0)
    expected = torch.zeros_like(F)
    expected[edge] = torch.tensor([0.5, -1.5], dtype=F.dtype)  # 4 nodes on the edge
    torch.testing.assert_close(F, expected, rtol=0, atol=0)
    # the same as giving each node its share, also added onto an existing case
    model.add_force(nodes=edge, force=[[1.0, 0.0]] * 4, case=1)
    model.add_force(nodes=edge, force=[4.0, 0.0], total=True, case=1)
    torch.testing.assert_close(model.forces[1].view(-1, 2)[edge, 0], torch.full((4,), 2.0,
                               dtype=F.dtype), rtol=0, atol=0)  # fmt: skip


def test_add_force_rejects_bad_forces_and_cases():
    grid = Grid((2, 2))
    model = Elasticity(grid)
    with pytest.raises(TorchFEMError, match=r"shape \(2,\) with total=True, got \(3, 2\)"):
        model.add_force(box=([2, 0], [2, 2]), force=[[0.0, 1.0]] * 3, total=True)
    with pytest.raises(TorchFEMError, match=r"shape \(2,\) or \(3, 2\), got \(3,\)"):
        model.add_force(box=([2, 0], [2, 2]), force=[0.0, 1.0, 2.0])
    with pytest.raises(TorchFEMError, match="finite"):
        model.add_force(nodes=[0], force=[float("nan"), 0.0])
    with pytest.raises(TorchFEMError, match="load case number"):
        model.add_force(nodes=[0], force=[1.0, 0.0], case=-1)
    with pytest.raises(TorchFEMError, match="no nodes"):
        model.add_force(box=([5, 5], [6, 6]), force=[1.0, 0.0], total=True)
