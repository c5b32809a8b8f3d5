"""Fast 2D solves on structured grids: PARDISO with the symbolic analysis kept per pattern,
warm-started iterative solves, and the 2D multigrid on SIMP-like high-contrast fields."""

import numpy as np
import pytest
import torch
from torch.autograd import gradcheck

from torchfem import Elasticity, Grid, Isotropic, TorchFEMError, UnderConstrainedError
from torchfem.linalg import factorize, solve
from torchfem.linalg.multigrid import GridMultigrid

pardiso = pytest.importorskip("torchfem.linalg.pardiso")
pytest.importorskip("pypardiso")


def bridge(shape):
    """Bottom corners clamped, a distributed downward load along the top edge."""
    nx, ny = shape
    model = Elasticity(Grid(shape), Isotropic(1.0, 0.3))
    model.fix(box=([0, 0], [nx // 10, 0]))
    model.fix(box=([nx - nx // 10, 0], [nx, 0]))
    model.add_force(box=([0, ny], [nx, ny]), force=[0.0, -1.0])
    return model


def cell_walls(shape, spacing=8.0, vol=0.35, e_min=1e-9, seed=0, chord=True):
    """SIMP stiffness (penalty 3) of a Voronoi wall pattern (like the appearance design's
    "cells" exemplar) between a solid deck and a solid bottom chord, smooth density transitions
    and E_min contrast."""
    nx, ny = shape
    g = torch.Generator().manual_seed(seed)
    n_sites = max(4, int(nx * ny / spacing**2))
    sites = torch.rand(n_sites, 2, generator=g) * torch.tensor([nx, ny], dtype=torch.float64)
    ix, iy = torch.meshgrid(torch.arange(nx) + 0.5, torch.arange(ny) + 0.5, indexing="ij")
    c = torch.stack([ix.reshape(-1), iy.reshape(-1)], 1).to(torch.float64)
    d = torch.cdist(c, sites).topk(2, dim=1, largest=False).values
    w = d[:, 1] - d[:, 0]  # distance to the nearest wall (bisector) times two
    rho = torch.sigmoid((torch.quantile(w, vol) - w) / 0.7).reshape(nx, ny)
    rho[:, int(0.9 * ny) :] = 1.0  # the loaded deck
    if chord:
        rho[:, :2] = 1.0  # a bottom chord over the supports: the walls carry the load to it
    return e_min + (1 - e_min) * rho.reshape(-1) ** 3


def reference(model, scale):
    """Displacements by SciPy's SuperLU (an independent direct solver)."""
    return model.solve(scale, backend="splu").u.reshape(-1)


# ---------------------------------------------------------------------------- PARDISO
def test_pardiso_cholesky_reuses_the_analysis_and_matches_superlu():
    model = bridge((24, 12))
    asm = model.assembler
    b = asm.reduce(model.forces).T.contiguous()
    chol = pardiso.PardisoCholesky.from_pattern(asm.pattern)
    for seed in (0, 1):
        s = cell_walls((24, 12), spacing=5.0, seed=seed)
        values = asm.values(model.element_stiffness(s))
        chol.factor(values)
        x = asm.expand(chol.solve(b).T.contiguous()).reshape(-1)
        ref = reference(model, s)
        assert torch.allclose(x, ref, rtol=0, atol=1e-8 * float(ref.abs().max()))
    assert chol.analysed and chol.factorizations == 2
    assert chol.timings["analysis"] > 0 and chol.timings["factor"] > 0


def test_pardiso_cholesky_on_an_upper_triangle_and_its_errors():
    import scipy.sparse as sp

    A = sp.csr_matrix(np.array([[4.0, 1.0, 0.0], [0.0, 3.0, 1.0], [0.0, 0.0, 2.0]]))
    chol = pardiso.PardisoCholesky(A.indptr, A.indices)
    chol.factor(A.data)
    full = (A + sp.triu(A, 1).T).toarray()
    b = np.array([[1.0, 0.0], [2.0, 1.0], [3.0, -1.0]])
    assert np.allclose(chol.solve(b), np.linalg.solve(full, b), atol=1e-14)
    with pytest.raises(TorchFEMError, match="expected"):
        chol.factor(np.ones(4))
    with pytest.raises(TorchFEMError, match="NaN"):
        chol.factor(np.array([1.0, np.nan, 1.0, 1.0, 1.0]))
    L = sp.csr_matrix(np.array([[1.0, 0.0], [1.0, 1.0]]))
    with pytest.raises(TorchFEMError, match="upper triangle"):
        pardiso.PardisoCholesky(L.indptr, L.indices)
    with pytest.raises(TorchFEMError, match="ordering"):
        pardiso.PardisoCholesky(A.indptr, A.indices, ordering="rcm")
    indefinite = sp.csr_matrix(np.array([[1.0, 2.0], [0.0, 1.0]]))
    bad = pardiso.PardisoCholesky(indefinite.indptr, indefinite.indices)
    with pytest.raises(UnderConstrainedError, match="positive definite"):
        bad.factor(indefinite.data)
    with pytest.raises(TorchFEMError, match="before factor"):
        bad.solve(np.ones(2))


def test_pardiso_backend_hands_the_analysed_solver_on_to_the_next_factorization():
    model = bridge((16, 8))
    asm = model.assembler
    pattern = asm.pattern
    b = asm.reduce(model.forces).T.contiguous()
    s0, s1 = cell_walls((16, 8), spacing=4.0), cell_walls((16, 8), spacing=4.0, seed=3)
    first = factorize(pattern, asm.values(model.element_stiffness(s0)), "pardiso")
    x0 = first.solve(b)
    chol = first.apply.__self__.chol
    # while the first solver is alive (e.g. kept for a backward pass) a second one is separate
    second = factorize(pattern, asm.values(model.element_stiffness(s1)), "pardiso")
    assert second.apply.__self__.chol is not chol
    assert torch.equal(first.solve(b), x0)
    del first, second
    third = factorize(pattern, asm.values(model.element_stiffness(s1)), "pardiso")
    assert third.apply.__self__.chol is chol  # analysed once, refactorized
    assert chol.factorizations == 2
    ref = asm.reduce(reference(model, s1)[None]).reshape(-1)
    assert torch.allclose(third.solve(b).reshape(-1), ref, atol=1e-8 * float(ref.abs().max()))


def test_gradients_through_the_pooled_pardiso_backend():
    model = bridge((6, 3))
    asm = model.assembler
    b = asm.reduce(model.forces).T.contiguous()
    w = torch.randn_like(b)
    s = (0.2 + torch.rand(18)).requires_grad_()

    def f(s, b):
        x = solve(asm.pattern, asm.values(model.element_stiffness(s)), b, "pardiso")
        return (w * x).sum(), (b * x).sum()

    assert gradcheck(f, (s, b.clone().requires_grad_()), eps=1e-6, atol=1e-7)


# ---------------------------------------------------------------------------- warm starts
def test_warm_started_multigrid_equals_direct_and_needs_fewer_iterations():
    shape = (32, 16)
    model = bridge(shape)
    Ke = model.element_stiffness()[0]
    s1 = cell_walls(shape, spacing=6.0, seed=0)
    rho = ((s1 - 1e-9) / (1 - 1e-9)) ** (1 / 3)
    s2 = 1e-9 + (1 - 1e-9) * (0.95 * rho + 0.05 * torch.rand(len(rho))) ** 3  # a design step
    b = (model.forces[0] * ~model.fixed)[:, None]
    mg1 = GridMultigrid(Grid(shape).element, shape, model.fixed, Ke=Ke, scale=s1, coarse_size=200)
    x1 = mg1.solve(b, rtol=1e-10)
    mg2 = GridMultigrid(Grid(shape).element, shape, model.fixed, Ke=Ke, scale=s2, coarse_size=200)
    cold = mg2.solve(b, rtol=1e-10)
    cold_iterations = mg2.info["iterations"]
    warm = mg2.solve(b, rtol=1e-10, x0=x1)
    assert mg2.info["iterations"] < cold_iterations
    ref = reference(model, s2)
    for x in (cold, warm):
        assert torch.allclose(x[:, 0], ref, rtol=0, atol=1e-8 * float(ref.abs().max()))
    mg2.solve(b, rtol=1e-10, x0=ref[:, None])  # the exact solution: no iteration at all
    assert mg2.info["iterations"] == 0
    with pytest.raises(TorchFEMError, match="x0 has shape"):
        mg2.solve(b, x0=ref)


def test_solve_takes_a_start_for_iterative_backends_and_ignores_it_for_direct_ones():
    model = bridge((12, 6))
    asm = model.assembler
    s = 0.2 + torch.rand(72)
    values = asm.values(model.element_stiffness(s))
    b = asm.reduce(model.forces).T.contiguous()
    exact = solve(asm.pattern, values, b, "pardiso")
    solver = factorize(asm.pattern, values, "pcg", rtol=1e-10)
    solver.solve(b)
    cold = solver.info["iterations"]
    x = solver.solve(b, x0=0.99 * exact)
    assert solver.info["iterations"] < cold
    assert torch.allclose(x, exact, atol=1e-8 * float(exact.abs().max()))
    # direct backends ignore x0; the differentiable solve passes it on and keeps its gradient
    start = torch.randn_like(b)
    assert torch.allclose(solve(asm.pattern, values, b, "pardiso", x0=start), exact)
    v = values.clone().requires_grad_()
    x = solve(asm.pattern, v, b, "pcg", x0=exact, rtol=1e-10)
    (x * b).sum().backward()
    grad_ref = -(exact[asm.pattern.row] * exact[asm.pattern.col]).sum(-1)
    assert torch.allclose(v.grad, grad_ref, rtol=1e-6, atol=1e-9 * float(grad_ref.abs().max()))
    with pytest.raises(ValueError, match="x0 has shape"):
        solve(asm.pattern, values, b, "pcg", x0=exact[:-1])


# ---------------------------------------------------------------------------- 2D multigrid
@pytest.mark.parametrize(
    "options, bound",
    [({}, 46), ({"degree": 4}, 38), ({"cycle": "W"}, 38)],
    ids=["V-degree2", "V-degree4", "W-degree2"],
)
def test_2d_multigrid_on_a_high_contrast_wall_pattern(options, bound):
    """A SIMP wall pattern with E_min = 1e-9 at rtol 1e-8: PARDISO's solution to 1e-8 within an
    iteration bound (measured 38, 31 and 30; a two-level hierarchy takes 18: thin walls are what
    bilinear coarse spaces represent worst, see docs/performance.md)."""
    shape = (64, 32)
    model = bridge(shape)
    s = cell_walls(shape, spacing=8.0)
    Ke = model.element_stiffness()[0]
    mg = GridMultigrid(
        model.mesh.element, shape, model.fixed, Ke=Ke, scale=s, coarse_size=600, **options
    )
    assert len(mg.levels) == 3
    b = (model.forces[0] * ~model.fixed)[:, None]
    x = mg.solve(b, rtol=1e-8)
    assert mg.info["iterations"] <= bound
    assert mg.info["residual"] <= 1e-7
    ref = model.solve(s, backend="pardiso").u.reshape(-1)
    assert torch.allclose(x[:, 0], ref, rtol=0, atol=1e-8 * float(ref.abs().max()))


def test_cg_restarts_from_the_true_residual_when_the_recursive_one_drifts():
    """Without the bottom chord the deck hangs on E_min = 1e-9 material at the supports
    (displacements ~1e8): the W-cycle's recursive residual then reaches 1e-8 while the true one
    is 1e-7 (measured); CG restarts from the true residual and converges."""
    shape = (64, 32)
    model = bridge(shape)
    s = cell_walls(shape, spacing=8.0, chord=False)
    Ke = model.element_stiffness()[0]
    mg = GridMultigrid(
        model.mesh.element, shape, model.fixed, Ke=Ke, scale=s, coarse_size=600, cycle="W"
    )
    b = (model.forces[0] * ~model.fixed)[:, None]
    x = mg.solve(b, rtol=1e-8)
    assert mg.info["restarts"] >= 1
    true = torch.linalg.vector_norm(b - mg.matvec(x)) / torch.linalg.vector_norm(b)
    assert true <= 1e-7


def test_cycle_is_validated():
    model = bridge((8, 4))
    Ke = model.element_stiffness()[0]
    with pytest.raises(TorchFEMError, match="cycle"):
        GridMultigrid(
            model.mesh.element, (8, 4), model.fixed, Ke=Ke, scale=torch.ones(32), cycle="F"
        )
