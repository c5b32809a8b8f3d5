"""Filters, projections and interpolation laws: against brute force, top88's H, and gradcheck."""

import math
import sys
from pathlib import Path

import pytest
import torch

from torchfem import Grid, TorchFEMError
from torchfem.filters import (
    DensityFilter,
    Heaviside,
    SensitivityFilter,
    cone_kernel,
    cone_weights,
    heaviside,
)
from torchfem.interpolation import interpolate, pedersen, ramp, simp

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))


def brute_force_H(grid, r_min):
    c = grid.centroids()
    d = torch.cdist(c, c)
    return torch.clamp(r_min - d, min=0)


@pytest.mark.parametrize(
    "shape, h, r", [((7, 5), 1.0, 1.5), ((6, 4), (0.5, 1.0), 1.3), ((5, 4, 3), 1.0, 2.2)]
)
def test_cone_weights_match_brute_force(shape, h, r):
    grid = Grid(shape, cell_size=h)
    H, Hs = cone_weights(grid, r)
    ref = brute_force_H(grid, r)
    torch.testing.assert_close(H.to_dense(), ref, rtol=0, atol=1e-14)
    torch.testing.assert_close(Hs, ref.sum(1), rtol=0, atol=1e-13)
    # the stencil filter applies the same operator
    x = torch.rand(grid.n_cells)
    torch.testing.assert_close(DensityFilter(grid, r)(x), ref @ x / ref.sum(1))
    assert cone_kernel(grid, r).shape == tuple(
        2 * min(math.floor(r / hh), n - 1) + 1 for hh, n in zip(grid.cell_size, shape, strict=True)
    )


def test_density_filter_matches_top88_matrix():
    """top88 numbers elements column-wise from the top; ours is C order over (x, y) with y up."""
    from top88_numpy import filter_matrix

    nelx, nely, rmin = 9, 5, 2.5
    H, Hs = filter_matrix(nelx, nely, rmin)
    x88 = torch.rand(nely, nelx)  # MATLAB layout, row 0 at the top
    ref = (H @ x88.numpy().reshape(-1, order="F") / Hs).reshape(nely, nelx, order="F")
    ours_in = torch.flip(x88, dims=[0]).T.contiguous()  # -> [ix, iy]
    out = DensityFilter(Grid((nelx, nely)), rmin)(ours_in)
    torch.testing.assert_close(torch.flip(out.T, dims=[0]), torch.as_tensor(ref))


def test_constant_field_is_preserved_at_boundaries():
    grid = Grid((8, 3, 4))
    f = DensityFilter(grid, 2.5)
    torch.testing.assert_close(f(torch.full(grid.shape, 0.3)), torch.full(grid.shape, 0.3))


@pytest.mark.parametrize("shape", [(5, 4), (4, 3, 3)])
def test_density_filter_gradcheck(shape):
    f = DensityFilter(Grid(shape), 1.7)
    x = torch.rand(Grid(shape).n_cells, requires_grad=True)
    assert torch.autograd.gradcheck(f, (x,))
    assert torch.autograd.gradgradcheck(f, (x,))


def test_heaviside_gradcheck_and_limits():
    x = torch.rand(20, requires_grad=True)
    for beta in (1.0, 8.0):
        assert torch.autograd.gradcheck(lambda v, b=beta: heaviside(v, b, 0.4), (x,))
    y = heaviside(torch.tensor([0.0, 0.3, 0.5, 0.7, 1.0]), 64.0)
    torch.testing.assert_close(y[[0, 2, 4]], torch.tensor([0.0, 0.5, 1.0]))
    assert y[1] < 1e-5 and y[3] > 1 - 1e-5
    with pytest.raises(TorchFEMError, match="beta"):
        heaviside(x, -1.0)


def test_filter_then_projection_gradcheck():
    grid = Grid((6, 4))
    f, p = DensityFilter(grid, 1.5), Heaviside(4.0, 0.5)
    x = torch.rand(grid.n_cells, requires_grad=True)
    assert torch.autograd.gradcheck(lambda v: p(f(v)), (x,))


def test_heaviside_continuation():
    p = Heaviside(1.0, beta_max=8.0, every=3, tol=0.01)
    betas = []
    for change in (0.5, 0.5, 0.5, 0.005, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5):
        p.update(change)
        betas.append(p.beta)
    # doubles every 3 iterations, or at once when the change is below tol; stops at beta_max
    assert betas == [1, 1, 2, 4, 4, 4, 8, 8, 8, 8]
    assert p.converged


def test_sensitivity_filter_is_identity_forward_and_top88_backward():
    grid = Grid((7, 4))
    sens = SensitivityFilter(grid, 1.5)
    x = (torch.rand(grid.n_cells) * 0.9 + 1e-4).requires_grad_(True)
    x.data[0] = 1e-5  # below eps: top88 divides by max(1e-3, x)
    y = sens(x)
    torch.testing.assert_close(y, x)
    w = torch.randn(grid.n_cells)
    (y * w).sum().backward()
    H = brute_force_H(grid, 1.5)
    expected = H @ (x.detach() * w) / H.sum(1) / torch.clamp(x.detach(), min=1e-3)
    torch.testing.assert_close(x.grad, expected)
    torch.testing.assert_close(sens.filter_gradient(x.detach(), w), expected)


def test_filters_validate():
    with pytest.raises(TorchFEMError, match="r_min"):
        DensityFilter(Grid((3, 3)), 0.0)
    with pytest.raises(TorchFEMError, match="9 cell values"):
        DensityFilter(Grid((3, 3)), 1.5)(torch.ones(4))


def test_interpolation_laws():
    x = torch.linspace(0, 1, 11, dtype=torch.float64)
    for law in (simp, ramp, pedersen):
        e = law(x, E_min=1e-3)
        torch.testing.assert_close(e[[0, -1]], torch.tensor([1e-3, 1.0], dtype=torch.float64))
        assert (e.diff() > 0).all()
    torch.testing.assert_close(simp(x, 3.0, E_min=0.0), x**3)
    torch.testing.assert_close(ramp(x, 8.0, E_min=0.0), x / (1 + 8 * (1 - x)))
    # Pedersen: linear below mu, continuous at mu, SIMP above (Martínez et al. 2015, eq. 3)
    p = pedersen(x, 3.0, 0.25, E_min=0.0)
    torch.testing.assert_close(p[x <= 0.25], x[x <= 0.25] * 0.25**2)
    torch.testing.assert_close(p[x > 0.25], x[x > 0.25] ** 3)
    mu = torch.tensor([0.25 - 1e-12, 0.25 + 1e-12], dtype=torch.float64)
    a, b = pedersen(mu, 3.0, 0.25).tolist()
    assert abs(a - b) < 1e-10
    torch.testing.assert_close(interpolate("simp", x, penal=2.0), simp(x, 2.0))
    with pytest.raises(TorchFEMError, match="unknown interpolation"):
        interpolate("nope", x)


def test_interpolation_gradcheck():
    x = (torch.rand(12) * 0.9 + 0.05).requires_grad_(True)
    x.data[:3] = torch.tensor([0.1, 0.2, 0.3])  # both branches of the Pedersen law
    for law in (simp, ramp, pedersen):
        assert torch.autograd.gradcheck(law, (x,))


def test_pedersen_gradient_at_zero_is_the_linear_branch_slope():
    """Below mu the law is E_min + x mu^(p-1) (E0 - E_min): slope mu^(p-1) (E0 - E_min) at 0."""
    x = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    pedersen(x, 3.0, 0.25, E_min=1e-9).sum().backward()
    torch.testing.assert_close(x.grad, torch.full((3,), 0.25**2 * (1 - 1e-9), dtype=torch.float64))


def test_stencil_equals_sparse_on_all_offsets():
    grid = Grid((4, 4, 2), cell_size=(1.0, 2.0, 1.0))
    for r in (0.5, 1.0, 2.01, 3.0):
        H, Hs = cone_weights(grid, r)
        x = torch.rand(grid.n_cells)
        torch.testing.assert_close(DensityFilter(grid, r)(x), (H @ x) / Hs)


@pytest.mark.parametrize(
    "shape, h, r", [((7, 5), 1.0, 1.5), ((6, 4), (0.5, 1.0), 1.3), ((5, 4, 3), 1.0, 2.2)]
)
def test_filter_on_cell_centres_equals_the_grid_stencil(shape, h, r):
    """The same cells given as points: sparse k-d tree weights, the stencil's numbers."""
    grid = Grid(shape, cell_size=h)
    centres = grid.centroids()
    H, Hs = cone_weights(centres, r)
    ref = brute_force_H(grid, r)
    torch.testing.assert_close(H.to_dense(), ref, rtol=0, atol=1e-14)
    torch.testing.assert_close(Hs, ref.sum(1), rtol=0, atol=1e-13)
    x = torch.rand(grid.n_cells, dtype=torch.float64)
    on_points, on_grid = DensityFilter(centres, r), DensityFilter(grid, r)
    torch.testing.assert_close(on_points(x), on_grid(x), rtol=1e-14, atol=1e-15)
    w = torch.randn(grid.n_cells, dtype=torch.float64)
    torch.testing.assert_close(
        SensitivityFilter(centres, r).filter_gradient(x, w),
        SensitivityFilter(grid, r).filter_gradient(x, w),
        rtol=1e-13,
        atol=1e-15,
    )


def test_filters_on_an_unstructured_mesh_and_given_weights():
    from torchfem import Mesh

    grid = Grid((5, 4, 2))
    gen = torch.Generator().manual_seed(1)
    nodes = grid.nodes + 0.2 * (torch.rand(grid.nodes.shape, generator=gen) - 0.5).double()
    mesh = Mesh(nodes, grid.cells, "hexahedron")
    c = mesh.centroids()
    ref = torch.clamp(1.6 - torch.cdist(c, c, compute_mode="donot_use_mm_for_euclid_dist"), min=0)
    x = (torch.rand(mesh.n_cells, generator=gen, dtype=torch.float64) * 0.9 + 0.05).requires_grad_()
    dens = DensityFilter(mesh, 1.6)
    torch.testing.assert_close(dens(x), ref @ x / ref.sum(1), rtol=1e-14, atol=1e-15)
    assert torch.autograd.gradcheck(dens, (x,))
    assert torch.autograd.gradgradcheck(dens, (x,))
    # Sigmund's filter with the sparse weights (the planes model's): the backward formula
    sens = SensitivityFilter.from_weights(ref.to_sparse(), eps=1e-3)
    w = torch.randn(mesh.n_cells, generator=gen, dtype=torch.float64)
    (sens(x) * w).sum().backward()
    xd = x.detach()
    expected = ref @ (xd * w) / ref.sum(1) / torch.clamp(xd, min=1e-3)
    torch.testing.assert_close(x.grad, expected, rtol=1e-13, atol=1e-15)
    torch.testing.assert_close(DensityFilter.from_weights(ref)(xd), dens(xd), rtol=1e-14, atol=0)


def test_coincident_centres_get_the_full_weight():
    c = torch.tensor([[0.0, 0.0], [0.0, 0.0], [0.5, 0.0]], dtype=torch.float64)
    H, Hs = cone_weights(c, 1.0)
    assert H.to_dense().tolist() == [[1.0, 1.0, 0.5], [1.0, 1.0, 0.5], [0.5, 0.5, 1.0]]
    assert Hs.tolist() == [2.5, 2.5, 2.0]


def test_filter_weights_are_buffers():
    """dtype and device moves and state_dict go through nn.Module's buffers."""
    for domain in (Grid((5, 3)), Grid((5, 3)).centroids()):
        f = DensityFilter(domain, 1.5)
        x = torch.rand(15, dtype=torch.float64)
        y64 = f(x)
        names = {"kernel", "Hs"} if isinstance(domain, Grid) else {"crow", "cols", "weights", "Hs"}
        assert set(f.state_dict()) == names
        f32 = f.to(torch.float32)
        assert f32 is f and f.Hs.dtype == torch.float32
        assert all(b.dtype in (torch.float32, torch.long) for b in f.buffers())
        y32 = f(x.float())
        assert y32.dtype == torch.float32
        torch.testing.assert_close(y32.double(), y64, rtol=1e-6, atol=1e-7)
        g = DensityFilter(domain, 1.5).double()
        with torch.no_grad():
            for b in g.buffers():
                if torch.is_floating_point(b):
                    b.zero_()
        g.load_state_dict(DensityFilter(domain, 1.5).state_dict())
        torch.testing.assert_close(g(x), y64, rtol=0, atol=0)


def test_given_weights_are_validated():
    good = torch.tensor([[2.0, 1.0], [1.0, 2.0]])
    with pytest.raises(TorchFEMError, match="symmetric"):
        DensityFilter.from_weights(torch.tensor([[2.0, 1.0], [0.0, 2.0]]))
    with pytest.raises(TorchFEMError, match="non-negative"):
        DensityFilter.from_weights(-good)
    with pytest.raises(TorchFEMError, match="row 1 sums to 0"):
        DensityFilter.from_weights(torch.tensor([[1.0, 0.0], [0.0, 0.0]]))
    with pytest.raises(TorchFEMError, match=r"square \(n, n\) tensor, got \(2, 3\)"):
        DensityFilter.from_weights(torch.ones(2, 3))
    with pytest.raises(TorchFEMError, match="tensor of cell centres, got list"):
        DensityFilter([[0.0, 0.0]], 1.0)
    with pytest.raises(TorchFEMError, match="r_min must be a positive number, got None"):
        DensityFilter(Grid((2, 2)).centroids())
    with pytest.raises(TorchFEMError, match="eps"):
        SensitivityFilter(Grid((2, 2)), 1.5, eps=0.0)
