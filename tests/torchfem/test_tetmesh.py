"""torchfem.tetmesh: reading, diagnosing and tet-meshing closed surfaces (fTetWild)."""

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from torchfem import TorchFEMError
from torchfem.tetmesh import (
    check_surface,
    read_surface,
    surface_of,
    surface_report,
    tetrahedralize,
    tetrahedralize_file,
)

trimesh = pytest.importorskip("trimesh")
pytest.importorskip("pytetwild")
pv = pytest.importorskip("pyvista")
EXAMPLES = Path(pv.__file__).parent / "examples"


def _volumes(mesh):
    return mesh.volumes().detach().numpy()


# --- diagnostics -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "surface",
    [
        trimesh.creation.icosphere(subdivisions=3),
        trimesh.creation.box((1.0, 2.0, 3.0)),
        trimesh.creation.capsule(height=1.0, radius=0.3),
    ],
    ids=["icosphere", "box", "capsule"],
)
def test_clean_surfaces_are_ok(surface):
    r = surface_report(surface.vertices, surface.faces)
    assert r.ok and r.problems == [] and r.warnings == []
    assert (r.open_edges, r.nonmanifold_edges, r.misoriented_edges) == (0, 0, 0)
    assert (r.self_intersections, r.degenerate_faces, r.bodies) == (0, 0, 1)
    assert r.volume == pytest.approx(surface.volume, rel=1e-12)
    assert check_surface(surface.vertices, surface.faces) == r


def test_open_surface():
    box = trimesh.creation.box()
    faces = box.faces[2:]  # one side (two triangles) removed
    r = surface_report(box.vertices, faces)
    assert r.open_edges == 4 and not r.is_watertight and not r.ok
    with pytest.raises(
        TorchFEMError, match=r"surface is open: 4 boundary edges \(a hole\).*fill_holes"
    ):
        check_surface(box.vertices, faces)


def test_flipped_triangle():
    box = trimesh.creation.box()
    faces = box.faces.copy()
    faces[0] = faces[0][::-1]
    r = surface_report(box.vertices, faces)
    assert r.misoriented_edges == 3 and r.open_edges == 0
    with pytest.raises(TorchFEMError, match="inconsistently oriented: 3 edges.*fix_winding"):
        check_surface(box.vertices, faces)


def test_inside_out_surface():
    box = trimesh.creation.box()
    r = surface_report(box.vertices, box.faces[:, ::-1])
    assert r.misoriented_edges == 0 and r.volume == pytest.approx(-1.0)
    with pytest.raises(TorchFEMError, match="inside out.*fix_inversion"):
        check_surface(box.vertices, box.faces[:, ::-1])


def test_overlapping_boxes_intersect():
    a = trimesh.creation.box()
    b = trimesh.creation.box()
    b.apply_translation([0.5, 0.3, 0.2])
    both = trimesh.util.concatenate([a, b])
    r = surface_report(both.vertices, both.faces)
    # each box's 3 faces that cut into the other: 14 triangle pairs cross (VTK's contacts)
    assert r.self_intersections == 14 and r.bodies == 2 and r.is_watertight
    pairs = r.intersecting_pairs
    assert pairs.shape == (14, 2) and ((pairs[:, 0] < 12) & (pairs[:, 1] >= 12)).all()
    with pytest.raises(TorchFEMError, match="intersects itself: 14 triangle pairs.*union"):
        check_surface(both.vertices, both.faces)
    # the union is clean
    union = trimesh.boolean.union([a, b], engine="manifold")
    assert surface_report(union.vertices, union.faces).ok


def test_two_disjoint_bodies_are_a_warning_only():
    a = trimesh.creation.box()
    b = trimesh.creation.box()
    b.apply_translation([3.0, 0.0, 0.0])
    both = trimesh.util.concatenate([a, b])
    r = surface_report(both.vertices, both.faces)
    assert r.ok and r.bodies == 2 and r.warnings == ["2 separate bodies"]


def test_nonmanifold_and_degenerate_counts():
    box = trimesh.creation.box()
    v = np.vstack([box.vertices, [[2.0, 2.0, 2.0]]])
    e = box.edges_unique[0]
    fin = np.array([[e[0], e[1], len(box.vertices)]])  # a third triangle on one edge
    faces = np.vstack([box.faces, fin, [[0, 0, 1]]])
    r = surface_report(v, faces)
    assert r.nonmanifold_edges == 1 and r.degenerate_faces == 1
    assert any("non-manifold: 1 edge shared" in p for p in r.problems)


def test_empty_and_malformed_surfaces():
    r = surface_report(np.zeros((0, 3)), np.zeros((0, 3), dtype=int))
    assert r.problems == [
        "surface is empty: it has no triangles; mesh a closed triangulated surface"
    ]
    with pytest.raises(TorchFEMError, match="surface is empty"):
        tetrahedralize(np.zeros((0, 3)), np.zeros((0, 3), dtype=int))
    with pytest.raises(TorchFEMError, match="out of range"):
        surface_report(np.zeros((3, 3)), [[0, 1, 3]])
    with pytest.raises(TorchFEMError, match=r"vertices must be \(n_vertices, 3\)"):
        surface_report(np.zeros((3, 2)), [[0, 1, 2]])
    with pytest.raises(TorchFEMError, match="NaN or inf"):
        surface_report(np.full((3, 3), np.nan), [[0, 1, 2]])


def test_no_false_crossings_on_a_20k_triangle_sphere():
    # neighbours touch along every edge; none of that counts as a crossing
    sphere = trimesh.creation.icosphere(subdivisions=5)
    r = surface_report(sphere.vertices, sphere.faces)
    assert r.n_faces == 20480 and r.ok


# --- reading -----------------------------------------------------------------------------------


def test_read_surface_merges_stl_vertices(tmp_path):
    box = trimesh.creation.box((1.0, 2.0, 3.0))
    path = tmp_path / "box.stl"
    box.export(path)
    v, f = read_surface(path)
    assert v.dtype == np.float64 and f.dtype == np.int64
    assert v.shape == (8, 3) and f.shape == (12, 3)  # STL's 36 corners merged to 8
    assert surface_report(v, f).volume == pytest.approx(6.0, rel=1e-6)


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".off"])
def test_read_surface_formats(tmp_path, suffix):
    sphere = trimesh.creation.icosphere(subdivisions=2)
    path = tmp_path / f"sphere{suffix}"
    sphere.export(path)
    v, f = read_surface(path)
    assert f.shape == sphere.faces.shape
    assert surface_report(v, f).volume == pytest.approx(sphere.volume, rel=1e-5)


def test_read_surface_errors(tmp_path):
    with pytest.raises(TorchFEMError, match=r"cannot read surface .*nope\.stl: no such file"):
        read_surface(tmp_path / "nope.stl")
    (tmp_path / "part.step").write_text("ISO-10303-21;")
    with pytest.raises(TorchFEMError, match=r"part\.step: unknown suffix '\.step'; use one of"):
        read_surface(tmp_path / "part.step")
    (tmp_path / "empty.stl").write_bytes(b"")
    with pytest.raises(TorchFEMError, match=r"cannot read surface .*empty\.stl"):
        read_surface(tmp_path / "empty.stl")
    (tmp_path / "junk.off").write_text("this is not an OFF file\n1 2 3\n")
    with pytest.raises(TorchFEMError, match=r"cannot read surface .*junk\.off"):
        read_surface(tmp_path / "junk.off")


def test_pyvista_example_files():
    """pyvista ships four PLYs: the nut and the sphere are closed solids; the ant is closed but
    is 15 overlapping shells; the airplane is open (and not manifold)."""
    reports = {n: surface_report(*read_surface(EXAMPLES / f"{n}.ply")) for n in
               ("ant", "airplane", "nut", "sphere")}  # fmt: skip
    assert reports["nut"].ok and reports["sphere"].ok
    assert reports["ant"].is_watertight and reports["ant"].bodies == 15
    assert reports["ant"].self_intersections > 50
    assert reports["airplane"].open_edges > 100 and reports["airplane"].nonmanifold_edges >= 1
    with pytest.raises(TorchFEMError, match=r"airplane\.ply: surface is open: \d+ boundary edges"):
        tetrahedralize_file(EXAMPLES / "airplane.ply")
    with pytest.raises(TorchFEMError, match=r"ant\.ply: surface intersects itself: \d+ triangle"):
        tetrahedralize_file(EXAMPLES / "ant.ply")


# --- meshing -----------------------------------------------------------------------------------


def test_sphere_volume_and_orientation():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.5)  # 0.2 % below the sphere
    mesh = tetrahedralize(sphere.vertices, sphere.faces, edge_length=0.1, order=1, threads=1,
                          quality="fast")  # fmt: skip
    assert mesh.cell_type == "tetra" and mesh.dtype == torch.float64
    vol = _volumes(mesh)
    assert (vol > 0).all()
    assert vol.sum() == pytest.approx(sphere.volume, rel=3e-3)  # the surface's own volume
    assert vol.sum() == pytest.approx(4 / 3 * math.pi * 0.5**3, rel=1e-2)  # the sphere's
    r = np.linalg.norm(mesh.nodes.numpy(), axis=1)
    assert r.max() < 0.5 * (1 + 2e-3)


def test_box_volume_t10():
    box = trimesh.creation.box((1.0, 2.0, 3.0))
    mesh = tetrahedralize(box.vertices, box.faces, edge_length=0.5, order=2, threads=1)
    assert mesh.cell_type == "tetra10"
    vol = _volumes(mesh)
    assert (vol > 0).all() and vol.sum() == pytest.approx(6.0, rel=1e-9)
    # flat faces stay flat: boundary nodes within the envelope of the planes
    lo, hi = mesh.nodes.min(0).values.numpy(), mesh.nodes.max(0).values.numpy()
    np.testing.assert_allclose(lo, [-0.5, -1.0, -1.5], atol=1e-9)
    np.testing.assert_allclose(hi, [0.5, 1.0, 1.5], atol=1e-9)
    # T10 node count: corners, then one node per unique edge, at its midpoint
    cells = mesh.cells.numpy()
    corners = cells[:, :4]
    n_corner = len(np.unique(corners))
    pairs = [(0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3)]  # VTK T10 order of nodes 4..9
    edges = np.sort(np.stack([corners[:, [a, b]] for a, b in pairs], axis=1), axis=2)
    n_edges = len(np.unique(edges.reshape(-1, 2), axis=0))
    assert mesh.n_nodes == n_corner + n_edges and cells[:, 4:].min() == n_corner
    x = mesh.nodes.numpy()
    mids = 0.5 * (x[corners[:, [a for a, _ in pairs]]] + x[corners[:, [b for _, b in pairs]]])
    np.testing.assert_allclose(x[cells[:, 4:]], mids, atol=1e-12)


def test_surface_of_round_trip(tmp_path):
    box = trimesh.creation.box((1.0, 2.0, 3.0))
    mesh = tetrahedralize(box.vertices, box.faces, edge_length=0.5, order=2, threads=1)
    v, f = surface_of(mesh)
    r = surface_report(v, f)
    assert r.ok and r.volume == pytest.approx(6.0, rel=1e-9)  # outward, closed
    assert len(v) == len(np.unique(mesh.boundary_faces[:, :3].numpy()))
    path = tmp_path / "edited.stl"
    trimesh.Trimesh(v, f, process=False).export(path)
    v2, f2 = read_surface(path)
    assert surface_report(v2, f2).volume == pytest.approx(6.0, rel=1e-6)
    linear = tetrahedralize_file(path, edge_length=0.75, order=1, threads=1, quality="fast")
    assert linear.cell_type == "tetra" and _volumes(linear).sum() == pytest.approx(6.0)
    with pytest.raises(TorchFEMError, match="surface_of needs a tetra"):
        from torchfem import Grid

        surface_of(Grid((1, 1, 1)))


def test_check_false_meshes_overlapping_parts():
    a = trimesh.creation.box()
    b = trimesh.creation.box()
    b.apply_translation([0.5, 0.0, 0.0])
    both = trimesh.util.concatenate([a, b])
    with pytest.raises(TorchFEMError, match="intersects itself"):
        tetrahedralize(both.vertices, both.faces, edge_length=0.5)
    mesh = tetrahedralize(both.vertices, both.faces, edge_length=0.5, order=1, check=False,
                          threads=1, quality="fast")  # fmt: skip
    assert _volumes(mesh).sum() == pytest.approx(1.5, rel=1e-6)  # fTetWild fills the union


def test_argument_errors():
    box = trimesh.creation.box()
    for kw, match in [
        ({"order": 3}, "order must be 1"),
        ({"quality": "best"}, "quality must be one of"),
        ({"edge_length": -1.0}, "edge_length must be a positive"),
        ({"epsilon": 0.0}, "epsilon must lie in"),
        ({"threads": 0}, "threads must be a positive"),
    ]:
        with pytest.raises(TorchFEMError, match=match):
            tetrahedralize(box.vertices, box.faces, **kw)


def test_missing_pytetwild_gives_install_hint(monkeypatch):
    import builtins

    real = builtins.__import__

    def fake(name, *args, **kwargs):
        if name == "pytetwild":
            raise ImportError(name)
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake)
    box = trimesh.creation.box()
    with pytest.raises(TorchFEMError, match=r"pip install 'torchfem-design\[shapeedit\]'"):
        tetrahedralize(box.vertices, box.faces)


def test_docstring_example():
    import doctest

    import torchfem.tetmesh

    result = doctest.testmod(torchfem.tetmesh, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
