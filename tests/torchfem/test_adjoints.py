"""Adjoints of every solver backend that ``"auto"`` can pick (gradcheck, float64), and the
first-order-only backward passes: asking them for second derivatives raises instead of returning
a Hessian that silently lacks their part."""

import pytest
import torch
from torch.autograd import gradcheck, gradgradcheck

from torchfem import Elasticity, Grid, Isotropic, Modal
from torchfem.filters import DensityFilter, SensitivityFilter
from torchfem.linalg import available_backends, solve

#: iterative backends solve to this relative residual here, so that the finite differences of
#: gradcheck (eps 1e-6) see the exact solution's derivative
TIGHT = {"rtol": 1e-13}


def cantilever(shape):
    grid = Grid(shape)
    model = Elasticity(grid, Isotropic(1.0, 0.3))
    model.fix(where=lambda x: x[:, 0] < 1e-9)
    end = [shape[0], 0] + [0] * (len(shape) - 2)
    model.add_force(box=(end, [shape[0], 0] + list(shape[2:])), force=[0.0, -1.0, 0.0][: grid.dim])
    return grid, model


def tip_displacement(model, backend, **kwargs):
    """u_y at the loaded corner: its adjoint load differs from the force (a second solve)."""
    corner = model.mesh.select_nodes(box=([model.mesh.shape[0], 0, 0][: model.dim],) * 2)
    return lambda s: model.solve(s, backend=backend, **kwargs).u[0, corner[0], 1]


@pytest.mark.parametrize("backend", ["splu", "amg"])
def test_gradcheck_assembled_backends(backend):
    if backend not in available_backends():
        pytest.skip(f"{backend} does not load here")
    grid, model = cantilever((3, 2, 2))
    model.solver_options = dict(TIGHT)
    s = (torch.rand(grid.n_cells) + 0.5).requires_grad_()
    assert gradcheck(lambda x: model.solve(x, backend=backend).compliance(), (s,))
    assert gradcheck(tip_displacement(model, backend), (s,))


@pytest.mark.parametrize("backend", ["splu", "amg", "pcg"])
def test_gradcheck_linalg_solve_values_and_rhs(backend):
    if backend not in available_backends():
        pytest.skip(f"{backend} does not load here")
    grid, model = cantilever((3, 2))
    asm = model.assembler
    pattern = asm.pattern
    values = asm.values(model.element_stiffness(torch.rand(grid.n_cells) + 0.5))
    transpose = torch.searchsorted(
        pattern.row * pattern.n + pattern.col, pattern.col * pattern.n + pattern.row
    )
    b = torch.randn(pattern.n, 2)

    def f(v, rhs):  # symmetric parametrisation: K's values are perturbed in pairs
        return solve(pattern, 0.5 * (v + v[transpose]), rhs, backend, **TIGHT)

    assert gradcheck(f, (values.clone().requires_grad_(), b.requires_grad_()))


def test_gradcheck_csr_multigrid_backend():
    """The assembled-matrix multigrid backend (grids with per-cell materials, the path of
    ``backend="multigrid"`` when ``C`` is given): its adjoint through the CSR values."""
    grid, model = cantilever((4, 2, 2))
    model.solver_options = {"coarse_size": 30, **TIGHT}
    C = Isotropic(torch.rand(grid.n_cells) + 0.5, 0.3).voigt(3)
    assert len(model.grid_multigrid(cell_matrices=model.element_stiffness(C=C)).levels) >= 2
    s = (torch.rand(grid.n_cells) + 0.5).requires_grad_()
    sol = model.solve(s, C=C, backend="multigrid")
    assert sol.diagnostics.backend == "multigrid" and not sol.diagnostics.matrix_free
    assert gradcheck(lambda x: model.solve(x, C=C, backend="multigrid").compliance(), (s,))
    assert gradcheck(tip_displacement(model, "multigrid", C=C), (s,))


# ---------------------------------------------------------------------------- first order only
def assert_second_derivative_refused(f, x):
    """``f(x) + |x|²``: autograd.grad(create_graph=True) gives the gradient, differentiating it
    again raises (torch's own once_differentiable lets ``autograd.grad`` and ``hessian`` return
    2 I, the regularizer's Hessian alone)."""
    x = x.clone().requires_grad_()
    (g,) = torch.autograd.grad(f(x) + (x * x).sum(), x, create_graph=True)
    (g_ref,) = torch.autograd.grad(f(x) + (x * x).sum(), x)
    assert g.requires_grad and torch.allclose(g.detach(), g_ref, rtol=1e-10, atol=0)
    with pytest.raises(RuntimeError, match="differentiable once only"):
        torch.autograd.grad(g.sum(), x, retain_graph=True)
    with pytest.raises(RuntimeError, match="differentiable once only"):
        g.sum().backward()
    with pytest.raises(RuntimeError, match="differentiable once only"):
        torch.autograd.functional.hessian(lambda y: f(y) + (y * y).sum(), x.detach())


@pytest.mark.parametrize("backend", ["auto", "splu", "multigrid"])
def test_solve_refuses_second_derivatives(backend):
    grid, model = cantilever((4, 2, 2))
    s = torch.rand(grid.n_cells) + 0.5
    assert_second_derivative_refused(lambda x: model.solve(x, backend=backend).compliance(), s)
    if backend == "multigrid":
        assert model.solve(s, backend=backend).diagnostics.matrix_free


def test_eigensolve_refuses_second_derivatives():
    grid = Grid((4, 2))
    model = Elasticity(grid, Isotropic(1.0, 0.3)).fix(where=lambda x: x[:, 0] < 1e-9)
    modal = Modal(model)
    s = torch.rand(grid.n_cells) + 0.5
    assert_second_derivative_refused(lambda x: modal.modes(2, x).eigenvalues[1], s)


def test_sensitivity_filter_refuses_second_derivatives():
    grid = Grid((6, 3))
    sens = SensitivityFilter(grid, 1.5)
    x = torch.rand(grid.n_cells) + 0.1
    assert_second_derivative_refused(lambda v: (sens(v) ** 3).sum(), x)


def test_linear_backward_passes_are_exactly_twice_differentiable():
    """The density filter and the grid's linear stiffness map have linear torch backward
    passes: gradgradcheck holds through them."""
    grid = Grid((5, 3))
    f = DensityFilter(grid, 1.5)
    x = torch.rand(grid.n_cells, requires_grad=True)
    assert gradgradcheck(lambda v: f(v) ** 2, (x,))
    model = Elasticity(grid, Isotropic(1.0, 0.3)).fix(where=lambda p: p[:, 0] < 1e-9)
    asm, K0 = model.assembler, model.element_stiffness()[0]
    w = torch.randn(asm.pattern.nnz)

    def energy(t):  # a quadratic function of the map's values
        return (w * asm.scaled_values(K0, t, scale_map="always") ** 2).sum()[None]

    assert gradgradcheck(energy, (x,))
