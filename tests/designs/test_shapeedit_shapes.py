"""designs.shapeedit.shapes: the opener and bird parts of paper 004's experiments."""

import math

import numpy as np
import pytest

from torchfem import TorchFEMError

m3d = pytest.importorskip("manifold3d")
pytest.importorskip("trimesh")

from designs.shapeedit.shapes import Part, bird, opener  # noqa: E402
from torchfem.tetmesh import surface_report  # noqa: E402

SEGMENT_AREA = (96 / (2 * math.pi)) * math.sin(2 * math.pi / 96)  # 96-gon area / circle area


def _solid(part: Part):
    s = part.surface
    mesh = m3d.Mesh64(vert_properties=np.asarray(s.vertices), tri_verts=s.faces.astype(np.uint64))
    return m3d.Manifold(mesh)


def _inside(part: Part, points) -> np.ndarray:
    return np.asarray(_solid(part).winding_number(np.asarray(points, dtype=float))) != 0


@pytest.fixture(scope="module")
def parts():
    return {"opener": opener(), "bird": bird()}


@pytest.mark.parametrize("name", ["opener", "bird"])
def test_valid_solid(parts, name):
    part = parts[name]
    assert part.name == name
    s = part.surface
    assert s.is_watertight and s.is_winding_consistent and s.volume > 0
    r = surface_report(s.vertices, s.faces)
    assert r.ok and r.warnings == [] and r.degenerate_faces == 0
    solid = _solid(part)
    assert solid.status() == m3d.Error.NoError
    assert solid.genus() == 1  # the opener's hole; the loop base-leg-body-leg


@pytest.mark.parametrize("make", [opener, bird])
def test_deterministic(make):
    a, b = make().surface, make().surface
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)


def test_opener_volume_and_features(parts):
    sharp = opener(fillet=0.0)
    f = sharp.features
    ro, ri, w, t = (f[k] for k in ("ring_outer_radius", "ring_inner_radius", "neck_width",
                                   "thickness"))  # fmt: skip
    cx = f["ring_centre"][0]
    area = (
        f["x_handle_neck"] * f["handle_width"]
        + (f["x_neck_head"] - f["x_handle_neck"]) * w
        + math.pi * (ro**2 - ri**2) * SEGMENT_AREA
    )
    assert sharp.volume == pytest.approx(area * t, rel=5e-3)
    # fillets add material in the four reentrant corners, no more than their squares
    filleted = parts["opener"]
    added = filleted.volume - sharp.volume
    r = filleted.features["fillet"]
    assert 0 < added < 4 * r**2 * t
    # extents: x from the clamped end to the ring, the ring's width, thickness about z = 0
    lo, hi = filleted.surface.bounds
    np.testing.assert_allclose(lo, [0.0, -ro, -t / 2], atol=1e-5)
    np.testing.assert_allclose(hi, [f["length"], ro, t / 2], atol=1e-5)
    assert cx + ro == pytest.approx(f["length"])
    # the clamped face is the handle's full end: a handle_width x thickness rectangle at x = 0
    s = filleted.surface
    at_zero = np.abs(s.vertices[s.faces][:, :, 0]).max(axis=1) < 1e-12
    assert s.area_faces[at_zero].sum() == pytest.approx(f["handle_width"] * t, rel=1e-9)
    # the neck is the thin part: width neck_width halfway along it; the hole is empty
    xm = 0.5 * (f["x_handle_neck"] + f["x_neck_head"])
    ys = np.linspace(-0.9 * ro, 0.9 * ro, 181)
    section = _inside(filleted, np.stack([np.full_like(ys, xm), ys, 0 * ys], axis=1))
    assert np.ptp(ys[section]) == pytest.approx(w, abs=2 * (ys[1] - ys[0]))
    points = [
        (cx, 0.0, 0.0),  # hole
        (cx, 0.0, 0.9 * t / 2),  # hole, near the top face
        (cx + 0.5 * (ro + ri), 0.0, 0.0),  # the ring's material
        (cx, -0.5 * (ro + ri), 0.0),
        (0.5 * f["x_handle_neck"], 0.45 * f["handle_width"], 0.0),  # handle
        (xm, 0.0, 0.6 * t),  # above the plate
        (xm, 0.6 * w, 0.0),  # beside the neck
    ]
    assert _inside(filleted, points).tolist() == [False, False, True, True, True, False, False]


def test_bird_volume_and_features(parts):
    headless = bird(head_radius=0.0)
    f = headless.features
    (a, b, c), (bx, by, bz), r = f["body_radii"], f["base_size"], f["leg_radius"]
    # a sphere of `quality` segments is an octahedron refined: a little under the sphere
    body = 4 / 3 * math.pi * a * b * c
    legs = 2 * math.pi * r**2 * f["leg_length"] * SEGMENT_AREA
    expected = bx * by * bz + body + legs
    assert headless.volume == pytest.approx(expected, rel=1e-2)
    with_head = parts["bird"]
    g = with_head.features
    head = 4 / 3 * math.pi * g["head_radius"] ** 3
    assert headless.volume < with_head.volume < headless.volume + head
    assert "head_centre" not in f and len(g["head_centre"]) == 3
    # the legs: vertical bones from the base's top to the body's underside, inside the solid
    assert f["base_top"] == pytest.approx(bz)
    for start, end in f["leg_axes"]:
        assert start[:2] == end[:2] and start[2] == pytest.approx(f["base_top"])
        assert end[2] - start[2] == pytest.approx(f["leg_length"])
        # the leg's top is on the body's surface
        x, y, z = np.subtract(end, f["body_centre"])
        assert (x / a) ** 2 + (y / b) ** 2 + (z / c) ** 2 == pytest.approx(1.0)
        zs = np.linspace(start[2], end[2], 7)
        on_axis = np.stack([np.full(7, start[0]), np.full(7, start[1]), zs], axis=1)
        assert _inside(with_head, on_axis).all()
        beside = on_axis[1:-1] + [1.5 * r, 0.0, 0.0]  # just outside the leg
        assert not _inside(with_head, beside).any()
    ys = [end[1] for _, end in f["leg_axes"]]
    assert ys[0] == pytest.approx(-ys[1]) and ys[1] > r  # separated in y
    # a cut through the legs: two discs of radius leg_radius
    mid = 0.5 * (f["leg_axes"][0][0][2] + f["leg_axes"][0][1][2])
    cut = _solid(with_head).slice(mid)
    assert cut.num_contour() == 2
    assert cut.area() == pytest.approx(2 * math.pi * r**2, rel=1e-2)
    # the clamped base bottom at z = 0
    lo, hi = with_head.surface.bounds
    np.testing.assert_allclose(lo, [-bx / 2, -by / 2, 0.0], atol=1e-12)
    assert _inside(with_head, [g["body_centre"], g["head_centre"]]).all()


def test_argument_errors():
    with pytest.raises(TorchFEMError, match="neck_width .* must be less than handle_width"):
        opener(neck_width=0.04)
    with pytest.raises(TorchFEMError, match="ring_inner_radius .* must be less"):
        opener(ring_inner_radius=0.03)
    with pytest.raises(TorchFEMError, match="leaves no handle"):
        opener(length=0.06)
    with pytest.raises(TorchFEMError, match="thickness must be a positive length"):
        opener(thickness=0.0)
    with pytest.raises(TorchFEMError, match="fillet must lie in"):
        opener(fillet=0.02)
    with pytest.raises(TorchFEMError, match="outside the body"):
        bird(leg_spacing=0.03)
    with pytest.raises(TorchFEMError, match="head_radius must lie in"):
        bird(head_radius=0.02)


@pytest.mark.parametrize(
    "name, edge_length, epsilon", [("opener", 0.004, 1e-3), ("bird", 0.006, 3e-3)]
)
def test_meshes_at_a_coarse_size(parts, name, edge_length, epsilon):
    pytest.importorskip("pytetwild")
    from torchfem.tetmesh import tetrahedralize

    part = parts[name]
    s = part.surface
    mesh = tetrahedralize(s.vertices, s.faces, edge_length=edge_length, epsilon=epsilon,
                          order=2, quality="fast", threads=1)  # fmt: skip
    assert mesh.cell_type == "tetra10" and 500 < mesh.n_cells < 10_000
    vol = mesh.volumes().numpy()
    assert (vol > 0).all()
    # the envelope (epsilon x diagonal) bounds the error; thin legs lose the most
    assert vol.sum() == pytest.approx(part.volume, rel=5e-3 if name == "opener" else 2e-2)
    # the clamped face survives meshing flat and whole
    x = mesh.nodes.numpy()
    faces = mesh.boundary_faces[:, :3].numpy()
    axis, value = (0, 0.0) if name == "opener" else (2, 0.0)
    # fTetWild keeps most of a flat face's nodes on its plane and moves some within its
    # envelope (epsilon x bounding-box diagonal): select with that tolerance
    tol = epsilon * float(np.linalg.norm(np.ptp(s.vertices, axis=0)))
    flat = (np.abs(x[faces][:, :, axis] - value) < tol).all(axis=1)
    tri = x[faces[flat]]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    f = part.features
    clamp = (f["handle_width"] * f["thickness"] if name == "opener"
             else f["base_size"][0] * f["base_size"][1])  # fmt: skip
    assert area.sum() == pytest.approx(clamp, rel=1e-2)  # corners move within the envelope


def test_docstring_example():
    import doctest

    import designs.shapeedit.shapes

    result = doctest.testmod(designs.shapeedit.shapes, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
