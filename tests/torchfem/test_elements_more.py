"""T4, T10, W6, W15 and the T3/T6/Q8 surface elements (plus Q4/H8 where a check covers all):
quadrature exactness, node orders, patch tests, rigid-body modes, consistent mass, shape
gradients, the top3d H8 closed form, and a T10 / W15 cantilever against Timoshenko."""

from math import factorial

import numpy as np
import pytest
import torch

from torchfem import Elasticity, Grid, Isotropic, Mesh, TorchFEMError
from torchfem.elements import (
    Hexa8,
    Quad4,
    Quad8,
    Tetra4,
    Tetra10,
    Tri3,
    Tri6,
    Wedge6,
    Wedge15,
    element_for,
)
from torchfem.elements.quadrature import gauss_box, tetrahedron, triangle, wedge
from torchfem.mesh_tools import hex_to_tetra, hex_to_wedge, quad_to_triangle, to_quadratic
from torchfem.verification import timoshenko_tip_deflection

SOLIDS = [Hexa8(), Tetra4(), Tetra10(), Wedge6(), Wedge15()]
PLANES = [Quad4(), Quad8(), Tri3(), Tri6()]
ALL = PLANES + SOLIDS


# ---------------------------------------------------------------- quadrature exactness
def simplex_monomial(powers) -> float:
    """∫ x^a y^b (z^c) over the unit simplex = a! b! c! / (a + b + c + dim)!."""
    return np.prod([factorial(p) for p in powers]) / factorial(sum(powers) + len(powers))


def line_monomial(p) -> float:
    """∫ z^p over [-1, 1]."""
    return 0.0 if p % 2 else 2.0 / (p + 1)


@pytest.mark.parametrize("degree", range(1, 9))
def test_simplex_rules_exact_to_their_degree(degree):
    """Including the collapsed (Stroud conical product) rules used from degree 3 (tets) and 5
    (triangles) on: every monomial of total degree ≤ degree is integrated to round-off."""
    for rule, dim in ((triangle, 2), (tetrahedron, 3)):
        pts, wts = rule(degree)
        assert (wts > 0).all()
        for powers in np.ndindex(*(degree + 1,) * dim):
            if sum(powers) > degree:
                continue
            approx = (wts * np.prod(pts ** np.array(powers), axis=1)).sum()
            assert approx == pytest.approx(simplex_monomial(powers), rel=1e-13, abs=1e-16)


def test_simplex_rule_not_exact_beyond_its_degree():
    """The collapsed rules are not over-claimed: degree 2n-1 rules miss a degree-2n monomial."""
    pts, wts = tetrahedron(3)  # 2 points per direction: exact to 3
    approx = (wts * pts[:, 0] ** 4).sum()
    assert abs(approx - simplex_monomial((4, 0, 0))) > 1e-6


@pytest.mark.parametrize("degree", range(1, 7))
def test_wedge_rule_exact_per_variable_degree(degree):
    pts, wts = wedge(degree)
    for a, b, c in np.ndindex(degree + 1, degree + 1, degree + 1):
        if a + b > degree:
            continue
        exact = simplex_monomial((a, b)) * line_monomial(c)
        approx = (wts * pts[:, 0] ** a * pts[:, 1] ** b * pts[:, 2] ** c).sum()
        assert approx == pytest.approx(exact, rel=1e-13, abs=1e-15)


def test_gauss_box_exact_per_variable_degree():
    pts, wts = gauss_box(3, 3)  # exact to degree 5 in each variable
    for powers in np.ndindex(6, 6, 6):
        exact = np.prod([line_monomial(p) for p in powers])
        approx = (wts * np.prod(pts ** np.array(powers), axis=1)).sum()
        assert approx == pytest.approx(exact, abs=1e-14)


# ---------------------------------------------------------------- shape functions
@pytest.mark.parametrize(
    "el", ALL + [element_for("line"), element_for("line3")], ids=lambda e: e.cell_type
)
def test_shape_functions(el):
    """Kronecker delta at the nodes, partition of unity, reproduction of x (and of x² for the
    quadratic elements), and gradients equal to central differences."""
    N = el.shape(el.ref_nodes)
    np.testing.assert_allclose(N, np.eye(el.n_nodes), atol=1e-15)
    pts = el.rule(3)[0] * 0.9 + 0.05 * el.centroid
    Np = el.shape(pts)
    np.testing.assert_allclose(Np.sum(1), 1, atol=1e-14)
    np.testing.assert_allclose(Np @ el.ref_nodes, pts, atol=1e-14)
    if el.n_nodes > 2**el.dim or el.cell_type == "tetra10":
        np.testing.assert_allclose(Np @ el.ref_nodes**2, pts**2, atol=1e-14)
    h = 1e-6
    fd = np.stack(
        [(el.shape(pts + h * e) - el.shape(pts - h * e)) / (2 * h) for e in np.eye(el.dim)], -1
    )
    np.testing.assert_allclose(el.shape_grad(pts), fd, atol=1e-8)


VTK_CELLS = {
    "tetra": "vtkTetra",
    "tetra10": "vtkQuadraticTetra",
    "wedge": "vtkWedge",
    "wedge15": "vtkQuadraticWedge",
    "triangle": "vtkTriangle",
    "triangle6": "vtkQuadraticTriangle",
    "quad8": "vtkQuadraticQuad",
    "hexahedron": "vtkHexahedron",
}


@pytest.mark.parametrize("cell_type", sorted(VTK_CELLS))
def test_node_order_is_vtk(cell_type):
    """Our reference nodes are VTK's parametric coordinates (VTK's [0, 1] mapped to our [-1, 1]
    on the axes where we use [-1, 1]): the node orders agree with VTK/meshio's."""
    vtk = pytest.importorskip("vtk")
    cell = getattr(vtk, VTK_CELLS[cell_type])()
    n = cell.GetNumberOfPoints()
    p = cell.GetParametricCoords()
    theirs = np.array([p[i] for i in range(3 * n)]).reshape(n, 3)
    el = element_for(cell_type)
    ours = el.ref_nodes.copy()
    interval = (el.ref_nodes.min(0) == -1) & (el.ref_nodes.max(0) == 1)  # axes on [-1, 1]
    ours[:, interval] = (ours[:, interval] + 1) / 2
    np.testing.assert_array_equal(ours, theirs[:, : el.dim])


@pytest.mark.parametrize("el", SOLIDS + PLANES, ids=lambda e: e.cell_type)
def test_faces_outward_and_complete(el):
    """Each face's corner normal (right-hand rule) points away from the centroid, face corners
    are the element's boundary, and the face element matches the face size."""
    x = el.ref_nodes
    c = el.centroid[0]
    for face in el.faces:
        fe = el.face_element(face)
        assert fe.n_nodes == len(face)
        # mid-edge nodes of a quadratic face sit where the face element puts them: at the
        # middles of its corners, in its local order
        linear = {"triangle6": "triangle", "quad8": "quad", "line3": "line"}
        low = element_for(linear.get(fe.cell_type, fe.cell_type))
        expected = low.shape(fe.ref_nodes) @ x[list(face[: low.n_nodes])]
        np.testing.assert_allclose(x[list(face)], expected, atol=1e-15)
        p = x[list(face)]
        if el.dim == 3:
            normal = np.cross(p[1] - p[0], p[2] - p[0])
        else:
            t = p[1] - p[0]
            normal = np.array([t[1], -t[0]])
        assert normal @ (p[0] - c) > 0


# ---------------------------------------------------------------- meshes for the patch test
def distorted(mesh, amount=0.15):
    """Interior nodes moved pseudo-randomly; boundary nodes stay."""
    x = mesh.nodes.clone()
    lo, hi = x.min(0).values, x.max(0).values
    interior = ((x > lo + 1e-9) & (x < hi - 1e-9)).all(1)
    g = torch.Generator().manual_seed(3)
    x[interior] += amount * (torch.rand(int(interior.sum()), mesh.dim, generator=g) - 0.5)
    return Mesh(x, mesh.cells, mesh.cell_type)


def patch_mesh(cell_type):
    """A distorted mesh of straight-edged cells of the given type."""
    if cell_type in ("quad", "quad8", "triangle", "triangle6"):
        base = distorted(Grid((4, 3)))
        if cell_type == "quad":
            return base
        if cell_type == "quad8":
            return to_quadratic(base)
        return quad_to_triangle(base, order=1 if cell_type == "triangle" else 2)
    base = distorted(Grid((3, 3, 2)))
    if cell_type == "hexahedron":
        return base
    order = 2 if cell_type in ("tetra10", "wedge15") else 1
    split = hex_to_tetra if cell_type.startswith("tetra") else hex_to_wedge
    return split(base, order)


def patch_solution(mesh, seed=1):
    """The linear displacement u = A x imposed on the boundary of ``mesh`` (as equivalent loads
    f = -K_fc u_c on the free dofs): the FE displacements, the exact ones and A."""
    d = mesh.dim
    A = torch.tensor(np.random.default_rng(seed).normal(size=(d, d)) * 1e-3)
    u_exact = mesh.nodes @ A.T
    model = Elasticity(mesh, Isotropic(1.0, 0.3))
    x = mesh.nodes
    on_boundary = ((x < x.min(0).values + 1e-9) | (x > x.max(0).values - 1e-9)).any(1)
    model.fix(where=on_boundary)
    Ke = model.element_stiffness()
    ue = u_exact.reshape(-1)[mesh.cell_dofs]
    fixed = model.fixed[mesh.cell_dofs]
    fe = -torch.einsum("cij,cj->ci", Ke, torch.where(fixed, ue, 0.0))
    f = torch.zeros(mesh.n_dofs).index_add(0, mesh.cell_dofs.reshape(-1), fe.reshape(-1))
    sol = model.solve(forces=f)
    u = sol.u[0] + torch.where(model.fixed.reshape(-1, d), u_exact, 0.0)
    assert int((~on_boundary).sum()) > 0
    return u, u_exact, A


@pytest.mark.parametrize("el", ALL, ids=lambda e: e.cell_type)
def test_patch_test_constant_strain(el):
    """A linear displacement imposed on the boundary of a distorted mesh is reproduced inside to
    round-off (constant strain and stress)."""
    mesh = patch_mesh(el.cell_type)
    d = mesh.dim
    u, u_exact, A = patch_solution(mesh)
    np.testing.assert_allclose(u.numpy(), u_exact.numpy(), atol=1e-13)
    # the strain at every Gauss point is the imposed constant one
    dNdx = el.gradients(mesh.cell_coords())[0]
    eps = torch.einsum("cqvi,ci->cqv", el.strain_displacement(dNdx), u.reshape(-1)[mesh.cell_dofs])
    E = 0.5 * (A + A.T)
    voigt = (
        [E[0, 0], E[1, 1], 2 * E[0, 1]]
        if d == 2
        else [E[0, 0], E[1, 1], E[2, 2], 2 * E[1, 2], 2 * E[0, 2], 2 * E[0, 1]]
    )
    np.testing.assert_allclose(eps.numpy(), torch.stack(voigt).expand_as(eps).numpy(), atol=1e-13)


CORNERS = {"tetra10": 4, "triangle6": 3, "quad8": 4}


def curved(mesh, amount=0.15):
    """``mesh`` with its interior mid-edge nodes moved pseudo-randomly: curved cells (the
    corners, and every boundary node, stay)."""
    x = mesh.nodes.clone()
    mid = torch.ones(len(x), dtype=torch.bool)
    mid[torch.unique(mesh.cells[:, : CORNERS[mesh.cell_type]])] = False
    lo, hi = x.min(0).values, x.max(0).values
    move = mid & ((x > lo + 1e-9) & (x < hi - 1e-9)).all(1)
    g = torch.Generator().manual_seed(3)
    x[move] += amount * (torch.rand(int(move.sum()), mesh.dim, generator=g) - 0.5)
    return Mesh(x, mesh.cells, mesh.cell_type)


@pytest.mark.parametrize("cell_type", ["tetra10", "triangle6", "quad8"])
def test_patch_test_curved_quadratic_cells(cell_type):
    """Isoparametric cells with curved edges still reproduce a linear field, if the quadrature
    integrates ∫ ∇N_a dV = ∫ cof(J) ∇_ξN_a dξ exactly: degree 3 for the T10 (degree 2, enough
    for straight edges, leaves ~1e-4 of the displacement), degree 2 for the T6, 2×2 for the Q8."""
    straight = patch_mesh(cell_type)
    mesh = curved(straight)
    assert float((mesh.nodes - straight.nodes).abs().max()) > 0.03  # mid nodes off their edges
    u, u_exact, _ = patch_solution(mesh)
    scale = float(u_exact.abs().max())
    assert float((u - u_exact).abs().max()) < 1e-10 * scale
    if cell_type == "tetra10":  # the rule of straight-edged cells is not enough here
        mesh.element.stiffness_degree = 2
        u, u_exact, _ = patch_solution(mesh)
        assert float((u - u_exact).abs().max()) > 1e-6 * scale


def one_cell(el, amount=0.1, seed=0):
    """The reference cell, shrunk and with its corners moved at random; the mid-edge nodes of
    quadratic elements are put back at their edges' middles (straight edges)."""
    rng = np.random.default_rng(seed)
    x = el.ref_nodes * 0.7 + amount * rng.normal(size=el.ref_nodes.shape)
    linear = {"tetra10": "tetra", "wedge15": "wedge", "triangle6": "triangle", "quad8": "quad"}
    if el.cell_type in linear:
        low = element_for(linear[el.cell_type])
        x = low.shape(el.ref_nodes) @ x[: low.n_nodes]
    return torch.as_tensor(x)[None]


@pytest.mark.parametrize("el", ALL, ids=lambda e: e.cell_type)
def test_rigid_body_modes(el):
    """Exactly 3 (2D) or 6 (3D) zero eigenvalues, the rest positive (no spurious modes)."""
    coords = one_cell(el)
    K = el.stiffness(coords, Isotropic(1.0, 0.3).voigt(el.dim)[0])[0]
    ev = torch.linalg.eigvalsh(K)
    n_zero = int((ev.abs() < 1e-10 * ev.max()).sum())
    assert n_zero == (3 if el.dim == 2 else 6)
    assert (ev > -1e-12 * ev.max()).all()


def affine_cell(el, seed=0):
    """The reference cell under a random affine map with positive determinant."""
    rng = np.random.default_rng(seed)
    A = np.eye(el.dim) + 0.3 * rng.normal(size=(el.dim, el.dim))
    if np.linalg.det(A) < 0:
        A[0] *= -1
    return torch.as_tensor(el.ref_nodes @ A.T + rng.normal(size=el.dim))[None]


@pytest.mark.parametrize("el", ALL, ids=lambda e: e.cell_type)
def test_mass_total_and_quadrature_exact(el):
    """Consistent mass: each direction's entries sum to ρV; on affine cells both the mass and
    the stiffness are integrated exactly (a rule 4 degrees higher changes nothing)."""
    coords = affine_cell(el)
    rho = 2.5
    M = el.mass(coords, density=rho)[0]
    V = float(el.volume(coords)[0])
    for axis in range(el.dim):
        dofs = torch.arange(axis, el.n_dofs, el.dim)
        assert float(M[dofs][:, dofs].sum()) == pytest.approx(rho * V, rel=1e-13)
        other = torch.arange((axis + 1) % el.dim, el.n_dofs, el.dim)
        assert float(M[dofs][:, other].abs().max()) == 0.0
    C = Isotropic(1.0, 0.3).voigt(el.dim)[0]

    class Finer(type(el)):
        stiffness_degree = el.stiffness_degree + 4
        mass_degree = el.mass_degree + 4

    np.testing.assert_allclose(Finer().mass(coords, rho)[0], M, rtol=1e-13, atol=1e-15)
    K = el.stiffness(coords, C)[0]
    np.testing.assert_allclose(Finer().stiffness(coords, C)[0], K, rtol=1e-12, atol=1e-13)


def test_t4_t10_mass_closed_forms():
    """T4: ρV/20 (1 + δ_ab). T10 (e.g. Zienkiewicz & Taylor): corner diagonal 6, corner–corner 1,
    corner–adjacent edge −4, corner–opposite edge −6, edge diagonal 32, edges sharing a corner
    16, opposite edges 8, all times ρV/420."""
    coords4 = affine_cell(Tetra4())
    V = float(Tetra4().volume(coords4)[0])
    M4 = Tetra4().mass(coords4)[0, ::3, ::3].numpy()
    np.testing.assert_allclose(M4, V / 20 * (np.ones((4, 4)) + np.eye(4)), rtol=1e-13)
    edges = ((0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3))
    ref = np.zeros((10, 10))
    for a in range(4):
        for b in range(4):
            ref[a, b] = 6 if a == b else 1
        for e, pair in enumerate(edges):
            ref[a, 4 + e] = ref[4 + e, a] = -4 if a in pair else -6
    for e, p in enumerate(edges):
        for f, q in enumerate(edges):
            ref[4 + e, 4 + f] = 32 if e == f else (16 if set(p) & set(q) else 8)
    el = Tetra10()
    coords = torch.as_tensor(el.ref_nodes @ np.array([[1.0, 0.2, 0], [0, 0.9, 0.1], [0, 0, 1.3]]))
    V = float(el.volume(coords[None])[0])
    M = el.mass(coords[None])[0, ::3, ::3].numpy()
    np.testing.assert_allclose(M, ref * V / 420, rtol=1e-12, atol=1e-15)


def test_w6_mass_closed_form():
    """Right prism = triangle × segment: the mass is the Kronecker product of the T3 mass
    A/12 (1 + δ) and the line mass h/6 [[2, 1], [1, 2]]."""
    tri = np.array([[0.0, 0.0], [2.0, 0.5], [0.3, 1.5]])
    h = 0.7
    x = np.concatenate([np.c_[tri, np.zeros(3)], np.c_[tri, np.full(3, h)]])
    el = Wedge6()
    M = el.mass(torch.as_tensor(x)[None])[0, ::3, ::3].numpy()
    e1, e2 = tri[1] - tri[0], tri[2] - tri[0]
    A = 0.5 * abs(e1[0] * e2[1] - e1[1] * e2[0])
    ref = np.kron(h / 6 * np.array([[2, 1], [1, 2]]), A / 12 * (np.ones((3, 3)) + np.eye(3)))
    np.testing.assert_allclose(M, ref, rtol=1e-13)


@pytest.mark.parametrize(
    "el", [Tetra10(), Wedge15(), Tetra4(), Wedge6()], ids=lambda e: e.cell_type
)
def test_stiffness_gradcheck_wrt_node_coordinates(el):
    coords = one_cell(el).clone().requires_grad_(True)
    C = Isotropic(1.0, 0.3).voigt(3)[0]
    # fast mode checks random projections vᵀ J u of the full Jacobian (the slow mode takes one
    # backward pass per entry of K: minutes for the W15)
    assert torch.autograd.gradcheck(lambda x: el.stiffness(x, C), (coords,), fast_mode=True)


# ---------------------------------------------------------------- H8: top3d closed form
def top3d_lk_H8(nu):
    """``lk_H8(nu)`` of top3d (Liu & Tovar 2014, Struct Multidisc Optim 50, 1175), E = 1, the unit
    cube; transcribed from its MATLAB source."""
    A = np.array(
        [
            [32, 6, -8, 6, -6, 4, 3, -6, -10, 3, -3, -3, -4, -8],
            [-48, 0, 0, -24, 24, 0, 0, 0, 12, -12, 0, 12, 12, 12],
        ],
        dtype=float,
    )
    k = np.concatenate([[0.0], A.T @ np.array([1.0, nu]) / 144])  # k[1..14] as in MATLAB

    def blk(rows):
        """A 6 × 6 block of k: one word per row, one hex digit per index (a = 10 … e = 14)."""
        return k[np.array([[int(i, 16) for i in row] for row in rows.split()])]

    K1 = blk("122355 212467 221476 344188 567812 576821")
    K2 = blk("98c647 89c535 aad746 65b92a 43529c b46cad")
    K3 = blk("6749c8 764ada 5538c9 9a26b5 cdab64 2c9453")
    K4 = blk("ebbdaa bebc98 bbec89 dcce77 a987eb a897be")
    K5 = blk("128354 21846b 8815b6 345182 56b818 4b6281")
    K6 = blk("eb7dac be7c92 77ea29 dcae7b a927e7 c29b7e")
    KE = np.block([[K1, K2, K3, K4], [K2.T, K5, K6, K3.T], [K3.T, K6, K5.T, K2.T],
                   [K4, K3, K2, K1.T]])  # fmt: skip
    return KE / ((nu + 1) * (1 - 2 * nu))


@pytest.mark.parametrize("nu", [0.3, 0.0, 0.45])
def test_h8_equals_top3d_closed_form(nu):
    """Our H8 on the unit cube, E = 1, equals top3d's ``lk_H8``. Node order: top3d's local nodes
    1–4 go counter-clockwise round the bottom face (z = 0) from the origin and 5–8 lie above
    them, with dofs interleaved (x, y, z per node) — that is VTK's order, so the permutation is
    the identity. (A search over all 8! node orderings finds only two that reproduce KE: the
    identity and the point reflection through the centre, which leaves every quadratic form
    unchanged.)"""
    coords = torch.as_tensor((Hexa8.ref_nodes + 1) / 2)[None]
    K = Hexa8().stiffness(coords, Isotropic(1.0, nu).voigt(3)[0])[0].numpy()
    perm = np.arange(8)  # top3d node i is our node perm[i]
    dofs = (3 * perm[:, None] + np.arange(3)).reshape(-1)
    np.testing.assert_allclose(K[np.ix_(dofs, dofs)], top3d_lk_H8(nu), atol=1e-14)


# ---------------------------------------------------------------- cantilever (Timoshenko)
def cantilever_tip(mesh):
    """The verification cantilever (L = 10, 1 × 1, E = 1000, ν = 0.3, clamped at x = 0, unit
    downward end traction): mean end-face u_y, and the total applied load."""
    from torchfem.mesh_tools import boundary_faces_by_size

    L = 10.0
    model = Elasticity(mesh, Isotropic(E=1000.0, nu=0.3))
    model.fix(where=lambda x: x[:, 0] < 1e-9)
    for faces in boundary_faces_by_size(mesh).values():
        end = faces[(mesh.nodes[faces][..., 0] > L - 1e-9).all(1)]
        if len(end):
            model.add_traction(end, [0.0, -1.0, 0.0])
    u = model.solve().u[0]
    tip = mesh.select_nodes(lambda x: x[:, 0] > L - 1e-9)
    return -float(u[tip, 1].mean()), float(model.forces[0].reshape(-1, 3)[:, 1].sum())


@pytest.mark.parametrize(
    "convert, expected",
    [
        (lambda g: hex_to_tetra(g, 2), (-0.04472, -0.02421, -0.01096)),
        (lambda g: hex_to_wedge(g, 2), (-0.03909, -0.02110, -0.01063)),
    ],
    ids=["T10", "W15"],
)
def test_quadratic_cantilever_converges_to_timoshenko(convert, expected):
    """Tip deflection on refined meshes (hex grids 5×1×1, 10×1×1, 20×2×2 split into T10 or W15;
    40×4×4 gives −0.8 % for both): the signed error to Timoshenko's deflection, held at the
    measured values, falls with refinement to about −1.1 %. (The clamped 3D beam is slightly
    stiffer than beam theory, so the limit lies just below.)"""
    ref = timoshenko_tip_deflection(1.0, 10.0, 1000.0, 0.3, 1.0, 1.0)
    errors = []
    for shape in ((5, 1, 1), (10, 1, 1), (20, 2, 2)):
        g = Grid(shape, cell_size=(10.0 / shape[0], 1.0 / shape[1], 1.0 / shape[2]))
        tip, total = cantilever_tip(convert(g))
        assert total == pytest.approx(-1.0, rel=1e-12)  # consistent loads sum to the force
        errors.append((tip - ref) / ref)
    assert errors == pytest.approx(expected, abs=1e-5)
    assert abs(errors[2]) < abs(errors[1]) < abs(errors[0])


# ---------------------------------------------------------------- mesh conversions
def test_mesh_tools_doctests():
    import doctest

    import torchfem.mesh_tools

    assert doctest.testmod(torchfem.mesh_tools).failed == 0


def test_conversions_keep_nodes_volume_and_conformity():
    g = Grid((3, 2, 2), cell_size=(0.5, 0.4, 0.3))
    for mesh, n_cells in (
        (hex_to_tetra(g), 72),
        (hex_to_tetra(g, 2), 72),
        (hex_to_wedge(g), 24),
        (hex_to_wedge(g, 2), 24),
    ):
        assert mesh.n_cells == n_cells
        assert torch.equal(mesh.nodes[: g.n_nodes], g.nodes)  # corner numbering kept
        assert float(mesh.volumes().sum()) == pytest.approx(1.5 * 0.8 * 0.6, rel=1e-14)
        # a Kuhn split gives 6 tets, a prism split 2 wedges, of equal volume per hexahedron
        share = 0.5 * 0.4 * 0.3 / (n_cells // g.n_cells)
        torch.testing.assert_close(
            mesh.volumes(), torch.full((n_cells,), share, dtype=g.dtype), rtol=1e-13, atol=0
        )
    # T10 of a Kuhn split is the regular refinement: (2·3+1)(2·2+1)(2·2+1) nodes
    assert hex_to_tetra(g, 2).n_nodes == 7 * 5 * 5
    # a hexahedron numbered from another corner makes the split non-conforming: caught
    cells = g.cells.clone()
    cells[0] = cells[0, [1, 2, 3, 0, 5, 6, 7, 4]]
    with pytest.raises(TorchFEMError, match="not oriented consistently"):
        hex_to_tetra(Mesh(g.nodes, cells, "hexahedron"))
    with pytest.raises(TorchFEMError, match="order must be 1 or 2"):
        hex_to_tetra(g, order=3)
    with pytest.raises(TorchFEMError, match="needs a mesh of"):
        hex_to_tetra(Grid((2, 2)))


def test_layered_wedges_between_surfaces():
    """A wall between a triangulated square and its offset by t: volume = area × t, and its
    derivative with respect to the offset is the area (gradients flow through the mesh)."""
    sq = Grid((3, 3), cell_size=1 / 3)
    tri = quad_to_triangle(sq).cells
    lower = torch.cat([sq.nodes, torch.zeros(sq.n_nodes, 1)], dim=1)
    t = torch.tensor(0.05, requires_grad=True)
    upper = lower + torch.stack([torch.zeros(()), torch.zeros(()), t]).expand_as(lower)
    from torchfem.mesh_tools import layered_wedges

    for order, kind in ((1, "wedge"), (2, "wedge15")):
        wall = layered_wedges(lower, upper, tri, layers=2, order=order)
        assert wall.cell_type == kind and wall.n_cells == 2 * len(tri)
        V = wall.volumes().sum()
        assert float(V.detach()) == pytest.approx(0.05, rel=1e-13)
        (dV,) = torch.autograd.grad(V, t)
        assert float(dV) == pytest.approx(1.0, rel=1e-13)
    with pytest.raises(TorchFEMError, match="counter-clockwise seen from the upper"):
        layered_wedges(lower, upper, tri[:, [0, 2, 1]])
