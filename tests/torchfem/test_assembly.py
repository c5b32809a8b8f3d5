"""Assembly of K(s) = Σ_e s_e K_e through the linear scale map, for meshes whose cells differ:
against an independent dense assembly (numpy) to round-off, and gradcheck."""

import numpy as np
import pytest
import torch
from torch.autograd import gradcheck

from torchfem import Elasticity, Grid, Isotropic, Mesh, TorchFEMError
from torchfem.linalg import solve
from torchfem.mesh_tools import hex_to_tetra


def distorted(shape, seed=0):
    """A Grid's cells on jittered nodes: every cell has its own element matrix."""
    g = Grid(shape)
    gen = torch.Generator().manual_seed(seed)
    nodes = g.nodes + 0.15 * (torch.rand(g.nodes.shape, generator=gen, dtype=g.dtype) - 0.5)
    return Mesh(nodes, g.cells, "quad" if len(shape) == 2 else "hexahedron")


def model_on(mesh):
    fe = Elasticity(mesh, Isotropic(E=1.0, nu=0.3))
    fe.fix(where=lambda x: x[:, 0] < 0.1)
    fe.fix(where=lambda x: x[:, 0] > x[:, 0].max() - 0.1, dofs="y")  # some dofs of a node
    return fe


MESHES = {
    "quad": lambda: distorted((5, 3)),
    "hexa": lambda: distorted((3, 2, 2)),
    "tetra": lambda: hex_to_tetra(distorted((2, 2, 1))),
}


def dense_reference(mesh, fixed, Ke, s):
    """K(s) on the free dofs by looping over the cells with numpy (no shared code)."""
    n = mesh.n_dofs
    K = np.zeros((n, n))
    dofs = mesh.cell_dofs.numpy()
    for e in range(mesh.n_cells):
        K[np.ix_(dofs[e], dofs[e])] += float(s[e]) * Ke[e].numpy()
    free = ~fixed.numpy()
    return K[np.ix_(free, free)]


@pytest.mark.parametrize("kind", sorted(MESHES))
def test_per_cell_scale_map_equals_dense_assembly(kind):
    mesh = MESHES[kind]()
    fe = model_on(mesh)
    asm, Ke = fe.assembler, fe.element_stiffness()
    assert not torch.allclose(Ke[0], Ke[1])  # the cells differ
    s = torch.rand(mesh.n_cells, dtype=mesh.dtype) + 0.1
    ref = dense_reference(mesh, fe.fixed, Ke, s)
    scatter = asm.values(Ke * s[:, None, None])
    for _ in range(2):  # "always": the map from the first call on
        v = asm.scaled_values(Ke, s, scale_map="always")
        assert asm._shared[1] is not None
        np.testing.assert_allclose(asm.pattern.scipy(v).toarray(), ref, rtol=0, atol=1e-14)
        torch.testing.assert_close(v, scatter, rtol=0, atol=1e-15)
    # the map itself: P @ s, one column per cell holding that cell's matrix
    P = asm.scale_map(Ke).to_dense()
    assert P.shape == (asm.pattern.nnz, mesh.n_cells)
    torch.testing.assert_close(P @ s, v, rtol=0, atol=1e-15)
    e = 1
    unit = torch.zeros(mesh.n_cells, dtype=mesh.dtype)
    unit[e] = 1.0
    np.testing.assert_allclose(
        asm.pattern.scipy(P[:, e]).toarray(),
        dense_reference(mesh, fe.fixed, Ke, unit),
        rtol=0,
        atol=1e-15,
    )


def test_scale_map_modes():
    fe = model_on(distorted((4, 2)))
    asm, Ke = fe.assembler, fe.element_stiffness()
    s = torch.rand(fe.mesh.n_cells, dtype=fe.mesh.dtype) + 0.1
    asm.scaled_values(Ke, s)  # "auto": a one-off call scatters
    assert asm._shared[1] is None
    asm.scaled_values(Ke, s)
    assert asm._shared[1] is not None  # the second call with the same Ke builds the map
    other = Ke.clone()  # another tensor: a new map (identity, not equality, keys it)
    asm.scaled_values(other, s, scale_map="never")
    assert asm._shared[0] is Ke
    asm.scaled_values(other, s, scale_map="always")
    assert asm._shared[0] is other and asm._shared[1] is not None
    with pytest.raises(TorchFEMError, match="scale_map must be 'auto', 'always' or 'never'"):
        asm.scaled_values(Ke, s, scale_map="sometimes")
    with pytest.raises(TorchFEMError, match=r"element matrices must have shape \(8, 8\)"):
        asm.scaled_values(Ke[:3], s)
    with pytest.raises(TorchFEMError, match=r"scale must have shape \(8,\), got \(7,\)"):
        asm.scaled_values(Ke, s[:7])


@pytest.mark.parametrize("kind", ["quad", "tetra"])
def test_per_cell_scale_map_gradcheck(kind):
    mesh = MESHES[kind]()
    fe = model_on(mesh)
    asm, Ke = fe.assembler, fe.element_stiffness()
    s = (torch.rand(mesh.n_cells, dtype=mesh.dtype) + 0.5).requires_grad_(True)
    assert gradcheck(lambda t: asm.scaled_values(Ke, t, scale_map="always"), (s,))
    # through the solve: the compliance of K(s) u = f
    fe.add_force(where=lambda x: x[:, 0] > x[:, 0].max() - 0.1, force=[0.0] + [-1.0] * (fe.dim - 1))
    b = asm.reduce(fe.forces).T.contiguous()

    def compliance(t):
        values = asm.scaled_values(Ke, t, scale_map="always")
        return (b * solve(asm.pattern, values, b, "splu")).sum()

    assert gradcheck(compliance, (s,))


def test_scale_gradient_and_cell_bilinear_are_the_adjoint_gather():
    mesh = MESHES["hexa"]()
    fe = model_on(mesh)
    asm, Ke = fe.assembler, fe.element_stiffness()
    gen = torch.Generator().manual_seed(3)
    g = torch.randn(asm.pattern.nnz, generator=gen, dtype=mesh.dtype)
    s = torch.ones(mesh.n_cells, dtype=mesh.dtype, requires_grad=True)
    (auto,) = torch.autograd.grad(asm.values(Ke * s[:, None, None]) @ g, s)  # the scatter path
    torch.testing.assert_close(asm.scale_gradient(g, Ke), auto, rtol=1e-13, atol=1e-14)
    # d(λᵀ K(s) u)/ds_e = λ_eᵀ K_e u_e, against the dense per-cell reference
    lam = torch.randn(asm.n_free, 2, generator=gen, dtype=mesh.dtype)
    u = torch.randn(asm.n_free, 2, generator=gen, dtype=mesh.dtype)
    ref = torch.zeros(mesh.n_cells, 2, dtype=mesh.dtype)
    for e in range(mesh.n_cells):
        unit = torch.zeros(mesh.n_cells, dtype=mesh.dtype)
        unit[e] = 1.0
        Ke_free = torch.as_tensor(dense_reference(mesh, fe.fixed, Ke, unit))
        ref[e] = torch.einsum("ik,ij,jk->k", lam, Ke_free, u)
    torch.testing.assert_close(asm.cell_bilinear(Ke, lam, u), ref.sum(1), rtol=1e-12, atol=1e-13)
    one_case = asm.cell_bilinear(Ke, lam[:, 0], u[:, 0])
    torch.testing.assert_close(one_case, ref[:, 0], rtol=1e-12, atol=1e-13)
    with pytest.raises(TorchFEMError, match="free dofs"):
        asm.cell_bilinear(Ke, lam[:-1], u[:-1])


def test_element_matrices_with_gradients_keep_the_scatter():
    """Ke that requires grad (a material parameter) is not frozen into a map: both get
    gradients."""
    fe = model_on(distorted((3, 2)))
    asm = fe.assembler
    E = torch.tensor(2.0, dtype=torch.float64, requires_grad=True)
    s = (torch.rand(fe.mesh.n_cells, dtype=torch.float64) + 0.5).requires_grad_(True)

    def f(E, s):
        Ke = fe.element_stiffness() * E
        return asm.scaled_values(Ke, s, scale_map="always")

    assert gradcheck(f, (E, s))
    assert asm._shared is None
