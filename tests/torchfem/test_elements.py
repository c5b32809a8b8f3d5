"""Element matrices: closed forms, patch tests, rigid-body modes."""

import numpy as np
import pytest
import torch

from torchfem import Elasticity, Grid, Isotropic, Mesh
from torchfem.elements import Hexa8, Quad4


def top88_KE(nu):
    """The element matrix of Andreassen et al.'s 88-line code (unit square, E = 1, plane stress)."""
    A11 = np.array([[12, 3, -6, -3], [3, 12, 3, 0], [-6, 3, 12, -3], [-3, 0, -3, 12]])
    A12 = np.array([[-6, -3, 0, 3], [-3, -6, -3, -6], [0, -3, -6, 3], [3, -6, 3, -6]])
    B11 = np.array([[-4, 3, -2, 9], [3, -4, -9, 4], [-2, -9, -4, -3], [9, 4, -3, -4]])
    B12 = np.array([[2, -3, 4, -9], [-3, 2, 9, -2], [4, 9, 2, 3], [-9, -2, 3, 2]])
    A = np.block([[A11, A12], [A12.T, A11]])
    B = np.block([[B11, B12], [B12.T, B11]])
    return (A + nu * B) / (1 - nu**2) / 24


def test_q4_equals_top88_closed_form():
    coords = torch.tensor([[[0.0, 0], [1, 0], [1, 1], [0, 1]]])
    C = Isotropic(1.0, 0.3).voigt(2, "stress")[0]
    K = Quad4().stiffness(coords, C)[0].numpy()
    # top88 orders the element's nodes lower-left, lower-right, upper-right, upper-left: ours.
    np.testing.assert_allclose(K, top88_KE(0.3), atol=1e-14)


@pytest.mark.parametrize(
    "element,coords",
    [
        (Quad4(), [[0.1, 0.0], [1.3, 0.2], [1.1, 1.4], [-0.2, 0.9]]),
        (Hexa8(), (Hexa8.ref_nodes + 1) / 2 + 0.1 * np.sin(np.arange(24)).reshape(8, 3)),
    ],
)
def test_rigid_body_modes_count(element, coords):
    coords = torch.as_tensor(np.asarray(coords, dtype=float))[None]
    C = Isotropic(1.0, 0.3).voigt(element.dim)[0]
    K = element.stiffness(coords, C)[0]
    ev = torch.linalg.eigvalsh(K)
    n_zero = int((ev.abs() < 1e-10 * ev.max()).sum())
    assert n_zero == (3 if element.dim == 2 else 6)
    assert (ev > -1e-12).all()


def distorted(grid, amount=0.15):
    """Interior nodes of a grid moved pseudo-randomly; the boundary stays straight."""
    x = grid.nodes.clone()
    lo, hi = x.min(0).values, x.max(0).values
    interior = ((x > lo + 1e-9) & (x < hi - 1e-9)).all(1)
    g = torch.Generator().manual_seed(3)
    x[interior] += amount * (torch.rand(int(interior.sum()), grid.dim, generator=g) - 0.5)
    return Mesh(x, grid.cells, grid.cell_type)


@pytest.mark.parametrize("shape", [(4, 3), (3, 3, 2)])
def test_patch_test_constant_strain(shape):
    """Linear displacement on the boundary of a distorted mesh gives the exact linear field
    inside (constant strain) to round-off."""
    mesh = distorted(Grid(shape))
    d = mesh.dim
    A = torch.tensor(np.random.default_rng(1).normal(size=(d, d)) * 1e-3)
    u_exact = mesh.nodes @ A.T
    model = Elasticity(mesh, Isotropic(1.0, 0.3))
    x = mesh.nodes
    on_boundary = ((x < x.min(0).values + 1e-9) | (x > x.max(0).values - 1e-9)).any(1)
    model.fix(where=on_boundary)
    # impose the boundary displacement through equivalent loads: f = -K_fc u_c on free dofs
    Ke = model.element_stiffness()
    ue = u_exact.reshape(-1)[mesh.cell_dofs]
    fixed = model.fixed[mesh.cell_dofs]
    fe = -torch.einsum("cij,cj->ci", Ke, torch.where(fixed, ue, 0.0))
    f = torch.zeros(mesh.n_dofs).index_add(0, mesh.cell_dofs.reshape(-1), fe.reshape(-1))
    sol = model.solve(forces=f)
    u = sol.u[0] + torch.where(model.fixed.reshape(-1, d), u_exact, 0.0)
    np.testing.assert_allclose(u.numpy(), u_exact.numpy(), atol=1e-13)


def test_mesh_validation_errors():
    from torchfem import TorchFEMError

    nodes = torch.tensor([[0.0, 0], [1, 0], [1, 1], [0, 1]])
    with pytest.raises(TorchFEMError, match="inverted"):
        Mesh(nodes, torch.tensor([[0, 3, 2, 1]]))
    with pytest.raises(TorchFEMError, match="unused"):
        Mesh(torch.cat([nodes, torch.tensor([[5.0, 5]])]), torch.tensor([[0, 1, 2, 3]]))
    with pytest.raises(TorchFEMError, match="out of range"):
        Mesh(nodes, torch.tensor([[0, 1, 2, 7]]))
    with pytest.raises(TorchFEMError, match="degenerate"):
        Mesh(torch.tensor([[0.0, 0], [1, 0], [2, 0], [3, 0]]), torch.tensor([[0, 1, 2, 3]]))
