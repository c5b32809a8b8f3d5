"""Geometric multigrid on structured grids: exact Galerkin hierarchy, agreement with a direct
solver on high-contrast SIMP designs, matrix-free adjoints and convergence failures."""

import pytest
import torch
from torch.autograd import gradcheck

from torchfem import ConvergenceError, Elasticity, Grid, Isotropic
from torchfem.linalg.multigrid import GridMultigrid, _prolong_axis, _restrict_axis


def cantilever(shape, n_cases=1):
    grid = Grid(shape)
    model = Elasticity(grid, Isotropic(1.0, 0.3))
    model.fix(where=lambda x: x[:, 0] < 1e-9)
    nx, ny = shape[0], shape[1]
    down = [0.0, -1.0] + [0.0] * (len(shape) - 2)
    lo, hi = [nx, 0] + [0] * (len(shape) - 2), [nx, 0] + list(shape[2:])
    model.add_force(box=(lo, hi), force=down)  # downward load on the free end's bottom edge
    if n_cases > 1:
        side = [1.0, 0.5] + [0.25] * (len(shape) - 2)
        model.add_force(where=lambda x: x[:, 1] > ny - 1e-9, force=side, case=1)
    return grid, model


def simp(n, e_min=1e-9):
    """Random SIMP stiffness scale with the usual E_min contrast (penalty 3)."""
    return e_min + (1 - e_min) * torch.rand(n) ** 3


@pytest.mark.parametrize(
    "shape",
    [(16, 8), (17, 9), (8, 4, 4), (7, 5, 3), (8, 4, 1)],
    ids=["2d-even", "2d-odd", "3d-even", "3d-odd", "3d-one-layer"],
)
def test_matrix_free_multigrid_equals_direct_on_simp_designs(shape):
    grid, model = cantilever(shape, n_cases=2)
    scale = simp(grid.n_cells)
    ref = model.solve(scale, backend="splu").u
    model.solver_options = {"coarse_size": 60, "rtol": 1e-12}
    u = model.solve(scale, backend="multigrid").u
    assert u.shape == ref.shape == (2, grid.n_nodes, grid.dim)
    err = torch.linalg.vector_norm(u - ref, dim=(1, 2)) / torch.linalg.vector_norm(ref, dim=(1, 2))
    # measured 1e-15 to 8e-12 over these shapes and seeds 0-2 (docs/performance.md)
    assert (err < 1e-10).all(), err
    mg = model.grid_multigrid(scale, coarse_size=60)
    assert len(mg.levels) >= 3


def test_csr_multigrid_backend_with_per_cell_material():
    """The assembled-matrix path (per-cell C) uses the hierarchy from per-cell matrices."""
    grid, model = cantilever((9, 6, 4))
    E = simp(grid.n_cells, 1e-3)
    C = Isotropic(E, 0.3).voigt(3)
    model.solver_options = {"coarse_size": 60, "rtol": 1e-12}
    ref = model.solve(C=C, backend="splu").u
    u = model.solve(C=C, backend="multigrid").u
    assert torch.linalg.vector_norm(u - ref) < 1e-9 * torch.linalg.vector_norm(ref)


@pytest.mark.parametrize("shape", [(5, 3), (6, 4, 3)])
def test_coarse_operators_are_exact_galerkin_products(shape):
    """Kc from the element-wise formula equals P̃ᵀ A P̃ assembled from explicit prolongation
    columns (odd sizes exercise the void padding, the clamp the masking)."""
    grid, model = cantilever(shape)
    scale = simp(grid.n_cells, 1e-2)
    mg = GridMultigrid(
        grid.element,
        grid.shape,
        model.fixed,
        Ke=model.element_stiffness()[0],
        scale=scale,
        precision=torch.float64,
        coarse_size=1,
    )
    fine, coarse = mg.levels[0], mg.levels[1]
    n_c = coarse.n_dofs
    eye = torch.eye(n_c).reshape(*coarse.node_shape, grid.dim, n_c)
    P = mg._prolong(fine, eye).reshape(-1, n_c)  # (n_fine, n_coarse)
    asm_values = model.assembler.values(model.element_stiffness(scale))
    A = model.assembler.pattern.torch(asm_values).to_dense()
    Pf = P[model.assembler.free_dofs]
    expected = Pf.T @ A @ Pf
    got = torch.stack([coarse.apply(eye[..., j : j + 1]).reshape(-1) for j in range(n_c)], dim=1)
    act = coarse.active.reshape(-1)
    assert torch.allclose(got[act][:, act], expected[act][:, act], atol=1e-12)
    # dofs that no fine free dof sees are identity rows
    assert torch.allclose(expected[~act].abs().sum(), torch.tensor(0.0))


def test_prolongation_and_restriction_are_transposes():
    x = torch.randn(4, 3)
    y = torch.randn(6, 3)  # odd fine size 7 cropped to 6 (padded level)
    lhs = (_prolong_axis(x, 0, 6) * y).sum()
    rhs = (x * _restrict_axis(y, 0, 4)).sum()
    assert torch.allclose(lhs, rhs)


def test_multigrid_is_a_fast_preconditioner():
    """Iterations stay low as the grid is refined (the point of multigrid)."""
    its = []
    for n in (8, 16):
        grid, model = cantilever((2 * n, n, n // 2))
        mg = model.grid_multigrid(torch.full((grid.n_cells,), 0.5), coarse_size=200)
        mg.solve(model.forces[0] * (~model.fixed), rtol=1e-8)
        its.append(mg.info["iterations"])
    assert its[1] <= its[0] + 4 and its[1] < 25, its


def test_gradcheck_compliance_and_displacement_through_matrix_free_path():
    grid, model = cantilever((4, 2), n_cases=2)
    model.solver_options = {"coarse_size": 10, "rtol": 1e-13, "precision": torch.float64}
    assert len(model.grid_multigrid(coarse_size=10).levels) >= 2
    s = (simp(grid.n_cells, 1e-3) + 0.2).requires_grad_()
    assert gradcheck(lambda x: model.solve(x, backend="multigrid").compliance(), (s,), atol=1e-6)
    grid3, model3 = cantilever((3, 2, 2))
    model3.solver_options = {"coarse_size": 30, "rtol": 1e-13, "precision": torch.float64}
    s3 = (simp(grid3.n_cells, 1e-3) + 0.2).requires_grad_()

    def tip(x):  # not self-adjoint: exercises the adjoint solve
        return model3.solve(x, backend="multigrid").u[0, -1]

    assert gradcheck(tip, (s3,), atol=1e-6, fast_mode=True)


def test_gradient_matches_direct_path_and_forces_flow():
    grid, model = cantilever((12, 6))
    s = simp(grid.n_cells, 1e-9).requires_grad_()
    F = model.forces.clone().requires_grad_()
    (model.solve(s, forces=F, backend="pardiso").u[0, -1, 1]).backward()
    gs, gF = s.grad.clone(), F.grad.clone()
    s.grad = F.grad = None
    model.solver_options = {"coarse_size": 40, "rtol": 1e-12}
    (model.solve(s, forces=F, backend="multigrid").u[0, -1, 1]).backward()
    assert torch.allclose(s.grad, gs, rtol=1e-6, atol=1e-9 * gs.abs().max())
    assert torch.allclose(F.grad, gF, rtol=1e-6, atol=1e-9 * gF.abs().max())


def test_convergence_error_on_too_few_iterations():
    grid, model = cantilever((16, 8, 4))
    model.solver_options = {"coarse_size": 60, "max_iter": 1}
    with pytest.raises(ConvergenceError, match="multigrid did not converge"):
        model.solve(simp(grid.n_cells), backend="multigrid")


@pytest.mark.parametrize("shape", [(9, 5), (9, 5, 3)], ids=["2d", "3d"])
def test_slabbed_products_and_coarsening_equal_whole_grid_ones(shape, monkeypatch):
    """Level products and the Galerkin coarsening in slabs (CHUNK_CELLS) give the whole-grid
    results: slab seams, odd sizes (void padding), masks and two right-hand sides."""
    from torchfem.linalg.multigrid import hierarchy
    from torchfem.linalg.multigrid.structured import group_children, local_prolongations

    grid, model = cantilever(shape)
    scale = simp(grid.n_cells, 1e-3)

    def build():
        return GridMultigrid(
            grid.element,
            grid.shape,
            model.fixed,
            Ke=model.element_stiffness()[0],
            scale=scale,
            precision=torch.float64,
            coarse_size=1,
        )

    monkeypatch.setattr(hierarchy, "CHUNK_CELLS", 10**9)
    whole = build()
    monkeypatch.setattr(hierarchy, "CHUNK_CELLS", 16)  # one first-axis layer per slab
    slabs = build()
    assert len(whole.levels) == len(slabs.levels) >= 3
    for a, b in zip(whole.levels[1:], slabs.levels[1:], strict=True):
        assert torch.allclose(a.cells, b.cells, rtol=1e-13, atol=1e-13 * a.cells.abs().max())
    u = torch.randn(grid.n_dofs, 2, dtype=torch.float64)
    for lvl in slabs.levels[:2]:
        x = u[: lvl.n_dofs].reshape(*lvl.node_shape, grid.dim, 2)
        monkeypatch.setattr(hierarchy, "CHUNK_CELLS", 10**9)
        ref = lvl.apply(x)
        monkeypatch.setattr(hierarchy, "CHUNK_CELLS", 16)
        assert torch.allclose(lvl.apply(x), ref, rtol=1e-13, atol=1e-13 * ref.abs().max())
    # the per-cell coarsening against the plain Σ_c P_cᵀ (D K_child D) P_c
    lvl, factors = slabs.levels[1], slabs.levels[1].factors
    P = local_prolongations(grid.element, factors).to(torch.float64)
    mask = hierarchy.gather(lvl.active[..., None].double(), lvl.shape, lvl.offsets)[..., 0]
    Kch = group_children(lvl.cells * (mask[:, :, None] * mask[:, None, :]), lvl.shape, factors)
    plain = (P.transpose(1, 2)[None] @ Kch @ P[None]).sum(1)
    got = hierarchy._galerkin_cells(lvl.cells, mask, lvl.shape, factors, P)
    assert torch.allclose(got, plain, rtol=1e-13, atol=1e-13 * plain.abs().max())
