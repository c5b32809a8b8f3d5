"""Mass properties of surfaces (divergence theorem) and volume meshes against trimesh's and
closed forms; gradients by gradcheck."""

import numpy as np
import pytest
import torch
from helpers import volume_meshes

from torchfem import Grid, Mesh, TorchFEMError, mass_properties, surface_mass_properties
from torchfem.mesh_tools import boundary_faces_by_size, to_quadratic

trimesh = pytest.importorskip("trimesh")


def rotation(seed=0):
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def shapes():
    """Surfaces of known shape: a box, an icosphere, and a rotated, shifted, non-convex annulus."""
    box = trimesh.creation.box(extents=[1.0, 2.0, 3.0])
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.8)
    ring = trimesh.creation.annulus(r_min=0.4, r_max=1.0, height=0.5, sections=24)
    T = np.eye(4)
    T[:3, :3] = rotation(1)
    T[:3, 3] = [5.0, -3.0, 12.0]
    ring.apply_transform(T)
    return {"box": box, "icosphere": sphere, "moved_annulus": ring}


@pytest.mark.parametrize("name", ["box", "icosphere", "moved_annulus"])
def test_surface_mass_properties_match_trimesh(name):
    m = shapes()[name]
    assert m.is_watertight and m.is_winding_consistent
    m.density = 2.7
    ref = m.mass_properties
    out = surface_mass_properties(torch.as_tensor(m.vertices), torch.as_tensor(m.faces), 2.7)
    assert float(out["volume"]) == pytest.approx(ref.volume, rel=1e-13)
    assert float(out["mass"]) == pytest.approx(ref.mass, rel=1e-13)
    assert float(out["area"]) == pytest.approx(m.area, rel=1e-13)
    scale = np.abs(ref.center_mass).max() + 1
    np.testing.assert_allclose(out["center"].numpy(), ref.center_mass, atol=1e-13 * scale)
    np.testing.assert_allclose(
        out["inertia"].numpy(), ref.inertia, atol=1e-12 * np.abs(ref.inertia).max()
    )


def test_surface_box_closed_form():
    """A box a × b × c: V = abc, I_xx = m (b² + c²) / 12, …, centre at its middle."""
    m = trimesh.creation.box(extents=[1.0, 2.0, 3.0])
    x = torch.as_tensor(m.vertices) + torch.tensor([1.0, 2.0, 3.0])
    out = surface_mass_properties(x, torch.as_tensor(m.faces), density=2.0)
    mass = 2.0 * 6.0
    ref = np.diag([mass * (4 + 9) / 12, mass * (1 + 9) / 12, mass * (1 + 4) / 12])
    np.testing.assert_allclose(out["inertia"].numpy(), ref, atol=1e-13)
    np.testing.assert_allclose(out["center"].numpy(), [1.0, 2.0, 3.0], atol=1e-14)


def test_surface_mass_properties_gradcheck():
    m = trimesh.creation.icosphere(subdivisions=1)
    x = torch.as_tensor(m.vertices).clone().requires_grad_(True)
    f = torch.as_tensor(m.faces)
    rho = torch.tensor(1.3, requires_grad=True)

    def fn(x, rho):
        out = surface_mass_properties(x, f, rho)
        return out["volume"], out["mass"], out["center"], out["inertia"], out["area"]

    assert torch.autograd.gradcheck(fn, (x, rho))


def test_surface_errors():
    m = trimesh.creation.box()
    x, f = torch.as_tensor(m.vertices), torch.as_tensor(m.faces)
    with pytest.raises(TorchFEMError, match="not closed"):
        surface_mass_properties(x, f[1:])
    with pytest.raises(TorchFEMError, match="inward"):
        surface_mass_properties(x, f[:, [0, 2, 1]])
    flipped = f.clone()
    flipped[0] = flipped[0, [0, 2, 1]]
    with pytest.raises(TorchFEMError, match="inconsistently oriented"):
        surface_mass_properties(x, flipped)
    with pytest.raises(TorchFEMError, match="out of range"):
        surface_mass_properties(x, f + 100)
    with pytest.raises(TorchFEMError, match=r"\(n_vertices, 3\)"):
        surface_mass_properties(x[:, :2], f)


def box_volume_meshes():
    """The box [0, 1] × [0, 2] × [0, 3] as H8, T4, T10, W6 and W15 meshes, nodes rotated and
    shifted (the same rigid motion as the reference trimesh box)."""
    return volume_meshes(Grid((2, 3, 4), cell_size=(0.5, 2 / 3, 0.75)))


@pytest.mark.parametrize("kind", ["hexahedron", "tetra", "tetra10", "wedge", "wedge15"])
def test_volume_mass_properties_match_trimesh(kind):
    mesh = box_volume_meshes()[kind]
    R, t = torch.as_tensor(rotation(2)), torch.tensor([3.0, -1.0, 7.0])
    nodes = mesh.nodes @ R.T + t
    moved = Mesh(nodes, mesh.cells, mesh.cell_type)
    out = mass_properties(moved, density=2.7)
    box = trimesh.creation.box(extents=[1.0, 2.0, 3.0])
    T = np.eye(4)
    T[:3, 3] = [0.5, 1.0, 1.5]  # trimesh's box is centred at the origin; ours starts there
    box.apply_transform(T)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R.numpy(), t.numpy()
    box.apply_transform(T)
    box.density = 2.7
    ref = box.mass_properties
    assert float(out["volume"]) == pytest.approx(ref.volume, rel=1e-13)
    assert float(out["mass"]) == pytest.approx(ref.mass, rel=1e-13)
    np.testing.assert_allclose(out["center"].numpy(), ref.center_mass, atol=1e-13)
    np.testing.assert_allclose(out["inertia"].numpy(), ref.inertia, atol=1e-12)
    # and the surface of the same mesh gives the same numbers
    triangles = []  # boundary faces as triangles (corners only: the faces are flat)
    for f in boundary_faces_by_size(moved).values():
        triangles.append(f[:, :3] if f.shape[1] in (3, 6) else f[:, [0, 1, 2, 0, 2, 3]])
    faces = torch.cat([t.reshape(-1, 3) for t in triangles])
    surf = surface_mass_properties(nodes, faces, 2.7)
    np.testing.assert_allclose(surf["inertia"].numpy(), ref.inertia, atol=1e-12)


def test_volume_mass_properties_gradcheck():
    corners = torch.tensor([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    mesh = to_quadratic(Mesh(corners, torch.tensor([[0, 1, 2, 3]])))
    x = mesh.nodes + 0.02 * torch.sin(torch.arange(mesh.n_nodes * 3.0)).reshape(-1, 3)
    x = x.clone().requires_grad_(True)
    rho = torch.full((mesh.n_cells,), 1.5, requires_grad=True)

    def fn(x, rho):
        out = mass_properties(mesh, rho, nodes=x)
        return out["volume"], out["mass"], out["center"], out["inertia"]

    assert torch.autograd.gradcheck(fn, (x, rho))
