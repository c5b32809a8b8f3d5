"""Element matrices: closed forms, patch tests, rigid-body modes."""

import numpy as np
import pytest
import torch

from torchfem import Isotropic, Mesh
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
