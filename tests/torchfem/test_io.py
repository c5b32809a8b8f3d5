"""Mesh files: round trips through every supported format keeping node numbers, clear errors,
no side effects on meshio or the process, and a VTK file from another code (pyvista's
hexbeam.vtk) read and solved."""

import os

import meshio
import numpy as np
import pytest
import torch
from helpers import volume_meshes

from torchfem import Elasticity, Grid, Isotropic, Mesh, TorchFEMError
from torchfem.io import read_mesh, read_mesh_compact, write_mesh
from torchfem.mesh_tools import hex_to_tetra, hex_to_wedge
from torchfem.verification import timoshenko_tip_deflection


def shuffled(mesh, seed=0):
    """The mesh with its nodes renumbered at random and moved off the grid, so that a reader or
    writer that renumbered or rounded nodes would be caught."""
    g = torch.Generator().manual_seed(seed)
    perm = torch.randperm(mesh.n_nodes, generator=g)
    inv = torch.empty_like(perm)
    inv[perm] = torch.arange(mesh.n_nodes)
    x = mesh.nodes + 0.01 * torch.sin(torch.arange(mesh.nodes.numel()) * 1.0).reshape(-1, mesh.dim)
    return Mesh(x[perm], inv[mesh.cells], mesh.cell_type)


def meshes():
    g = Grid((2, 2, 1), cell_size=(0.5, 0.4, 0.3), origin=(1.0, -2.0, 0.5))
    return {**volume_meshes(g), "quad": Grid((3, 2), cell_size=0.25)}


FORMATS = {
    "vtu": (".vtu", None),
    "vtk": (".vtk", None),
    "gmsh41": (".msh", None),
    "gmsh22": (".msh", "gmsh22"),
    "abaqus": (".inp", None),
    "medit": (".mesh", None),
}
MEDIT_TYPES = ("hexahedron", "tetra", "wedge", "quad")
# meshio 5.3 cannot hold wedge15 cells (nschloe/meshio#1505): VTK writes and reads them
VTK_ONLY = {"wedge15": ("vtu", "vtk")}


@pytest.mark.parametrize("fmt", sorted(FORMATS))
@pytest.mark.parametrize("kind", ["hexahedron", "tetra", "tetra10", "wedge", "wedge15", "quad"])
def test_round_trip_keeps_nodes_and_cells(tmp_path, fmt, kind):
    suffix, file_format = FORMATS[fmt]
    mesh = shuffled(meshes()[kind])
    path = tmp_path / f"m{suffix}"
    if (fmt == "medit" and kind not in MEDIT_TYPES) or fmt not in VTK_ONLY.get(kind, (fmt,)):
        with pytest.raises(TorchFEMError, match=f"cannot store '{kind}' cells"):
            write_mesh(path, mesh, file_format=file_format)
        assert os.listdir(tmp_path) == []
        return
    assert write_mesh(path, mesh, file_format=file_format) == path
    back = read_mesh(path)
    assert back.cell_type == mesh.cell_type
    assert torch.equal(back.cells, mesh.cells)
    np.testing.assert_allclose(back.nodes.numpy(), mesh.nodes.numpy(), rtol=1e-14, atol=1e-15)
    assert os.listdir(tmp_path) == [path.name], "a temporary file was left behind"
    assert os.stat(path).st_mode & 0o777 == 0o666 & ~_umask()


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


@pytest.mark.parametrize("suffix", [".vtu", ".vtk"])
@pytest.mark.parametrize("kind", ["hexahedron", "tetra", "tetra10", "wedge", "wedge15"])
def test_vtk_files_hold_positive_cells_in_vtk_order(tmp_path, kind, suffix):
    """VTK itself reads the files and measures every cell's volume as the mesh does: the node
    orders are VTK's. For wedges VTK's bottom triangle faces the other way than ours (and
    gmsh's), so their corners 1, 2 and 4, 5 are swapped in the file; unswapped, VTK's volumes
    come out negative (as in meshio's wedge15 files)."""
    pv = pytest.importorskip("pyvista")
    mesh = meshes()[kind]
    path = tmp_path / f"m{suffix}"
    write_mesh(path, mesh, point_data={"u": mesh.nodes * 2.0}, cell_data={"s": mesh.volumes()})
    grid = pv.read(path)
    vtk_volumes = grid.compute_cell_sizes(length=False, area=False)["Volume"]
    np.testing.assert_allclose(vtk_volumes, mesh.volumes().numpy(), rtol=1e-12)
    assert float(mesh.volumes().sum()) == pytest.approx(1.0 * 0.8 * 0.3, rel=1e-12)
    (cells,) = grid.cells_dict.values()
    swap = {
        "wedge": [0, 2, 1, 3, 5, 4],
        "wedge15": [0, 2, 1, 3, 5, 4, 8, 7, 6, 11, 10, 9, 12, 14, 13],
    }
    np.testing.assert_array_equal(cells, mesh.cells[:, swap.get(kind, slice(None))])
    np.testing.assert_array_equal(grid.point_data["u"], 2.0 * mesh.nodes.numpy())
    np.testing.assert_array_equal(grid.cell_data["s"], mesh.volumes().numpy())


def test_meshio_and_stdout_are_left_alone(tmp_path, capfd):
    """Reading and writing change nothing outside the call: meshio's cell table is as it was,
    and nothing is printed on stdout (``--json`` output stays one object), even for a file no
    reader accepts (``meshio.read`` would print there and call ``sys.exit``)."""
    import sys

    from meshio import _mesh

    table = dict(_mesh.topological_dimension)
    stdout = sys.stdout
    for kind, mesh in meshes().items():
        write_mesh(tmp_path / f"{kind}.vtu", mesh)
        assert read_mesh(tmp_path / f"{kind}.vtu").cell_type == kind
    bad = tmp_path / "bad.msh"
    bad.write_text("$MeshFormat\nnot a mesh\n")
    with pytest.raises(TorchFEMError, match="cannot read mesh"):
        read_mesh(bad)
    assert _mesh.topological_dimension == table
    assert sys.stdout is stdout
    assert capfd.readouterr().out == ""


def test_wedge15_in_a_format_meshio_cannot_read_is_a_clear_error(tmp_path):
    """An Abaqus file of one C3D15 wedge: meshio 5.3 fails on the cell type; the message says
    why and what to use."""
    nodes = "\n".join(f"{i + 1}, {i * 0.1}, {i % 3 * 0.2}, {i % 5 * 0.3}" for i in range(15))
    elems = ", ".join(str(i + 1) for i in range(15))
    (tmp_path / "w.inp").write_text(f"*NODE\n{nodes}\n*ELEMENT, TYPE=C3D15\n1, {elems}\n")
    with pytest.raises(TorchFEMError, match=r"cannot hold wedge15 cells.*\.vtu or \.vtk"):
        read_mesh(tmp_path / "w.inp")


def test_gmsh_versions(tmp_path):
    """``.msh`` is gmsh 4.1 by default (meshio alone might write ANSYS); 2.2 on request."""
    mesh = meshes()["tetra10"]
    for file_format, version in ((None, "4.1"), ("gmsh22", "2.2")):
        path = tmp_path / f"m{version}.msh"
        write_mesh(path, mesh, file_format=file_format)
        with open(path, "rb") as f:
            head = f.read(30).decode("ascii", "replace")
        assert head.startswith(f"$MeshFormat\n{version}"), head
        assert meshio.read(path).cells[0].type == "tetra10"


def test_fields_round_trip(tmp_path):
    mesh = meshes()["tetra"]
    u = torch.randn(mesh.n_nodes, 3)
    s = torch.randn(mesh.n_cells)
    write_mesh(tmp_path / "f.vtu", mesh, point_data={"u": u}, cell_data={"s": s})
    m = meshio.read(tmp_path / "f.vtu")
    np.testing.assert_array_equal(m.point_data["u"], u.numpy())
    np.testing.assert_array_equal(m.cell_data["s"][0], s.numpy())


def test_gmsh_file_with_boundary_cells(tmp_path):
    """Boundary triangles and edges beside the volume cells (as gmsh writes) are ignored."""
    mesh = meshes()["tetra"]
    tris = mesh.boundary_faces.numpy()
    path = tmp_path / "b.msh"
    meshio.write(
        path,
        meshio.Mesh(mesh.nodes.numpy(), [("triangle", tris), ("tetra", mesh.cells.numpy())]),
        file_format="gmsh22",
    )
    back = read_mesh(path)
    assert back.cell_type == "tetra" and torch.equal(back.cells, mesh.cells)


def test_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such mesh file"):
        read_mesh(tmp_path / "missing.vtu")
    bad = tmp_path / "bad.vtu"
    bad.write_text("this is not a VTU file")
    with pytest.raises(TorchFEMError, match="cannot read mesh"):
        read_mesh(bad)
    mesh = meshes()["hexahedron"]
    with pytest.raises(TorchFEMError, match="unknown mesh file suffix"):
        write_mesh(tmp_path / "m.nosuchformat", mesh)
    with pytest.raises(TorchFEMError, match="folder .* does not exist"):
        write_mesh(tmp_path / "no" / "m.vtu", mesh)
    unknown = tmp_path / "m.nosuchformat"
    unknown.write_text("x")
    with pytest.raises(TorchFEMError, match="unknown mesh file suffix"):
        read_mesh(unknown)
    # two solid cell types in one file
    w = hex_to_wedge(mesh)
    mixed = meshio.Mesh(
        mesh.nodes.numpy(), [("hexahedron", mesh.cells.numpy()), ("wedge", w.cells.numpy())]
    )
    meshio.write(tmp_path / "mixed.vtu", mixed)
    with pytest.raises(TorchFEMError, match=r"mixes cell types \['hexahedron', 'wedge'\]"):
        read_mesh(tmp_path / "mixed.vtu")
    wedges, _ = read_mesh_compact(tmp_path / "mixed.vtu", cell_type="wedge")
    assert wedges.n_cells == 8 and torch.equal(wedges.nodes, mesh.nodes)
    # a surface mesh is not a solid mesh
    surf = meshio.Mesh(mesh.nodes.numpy(), [("triangle", hex_to_tetra(mesh).boundary_faces)])
    meshio.write(tmp_path / "surf.vtu", surf)
    with pytest.raises(TorchFEMError, match="surface mesh"):
        read_mesh(tmp_path / "surf.vtu")
    with pytest.raises(TorchFEMError, match="not a solid cell type"):
        read_mesh(tmp_path / "mixed.vtu", cell_type="line")


def test_unused_nodes_explicit(tmp_path):
    """A node used by no cell is an error for read_mesh; read_mesh_compact drops it and says
    where each node came from."""
    mesh = meshes()["tetra"]
    extra = np.vstack([[[9.0, 9.0, 9.0]], mesh.nodes.numpy()])
    meshio.write(tmp_path / "u.vtu", meshio.Mesh(extra, [("tetra", mesh.cells.numpy() + 1)]))
    with pytest.raises(TorchFEMError, match="unused"):
        read_mesh(tmp_path / "u.vtu")
    compact, index = read_mesh_compact(tmp_path / "u.vtu")
    assert torch.equal(compact.cells, mesh.cells)
    assert torch.equal(index, torch.arange(1, mesh.n_nodes + 1))


def test_pyvista_hexbeam_read_and_solved():
    """pyvista's shipped hexbeam.vtk (a VTK 9 legacy file that meshio alone cannot parse: it
    holds vtktypeint64 arrays) is the beam [0, 1]² × [0, 5] in 2 × 2 × 10 hexahedra, numbered
    its own way. Clamped at z = 0 and pulled sideways at z = 5, it deflects exactly as our Grid
    of the same cells does (same element matrices, different numbering)."""
    pv = pytest.importorskip("pyvista")
    path = os.path.join(os.path.dirname(pv.examples.__file__), "hexbeam.vtk")
    beam = read_mesh(path)
    assert (beam.cell_type, beam.n_cells, beam.n_nodes) == ("hexahedron", 40, 99)
    assert float(beam.volumes().sum()) == pytest.approx(5.0, rel=1e-14)

    def tip(mesh):
        model = Elasticity(mesh, Isotropic(E=1000.0, nu=0.3))
        model.fix(where=lambda x: x[:, 2] < 1e-9)
        model.add_traction(mesh.select_faces(lambda x: x[:, 2] > 5 - 1e-9), [1.0, 0.0, 0.0])
        sol = model.solve()
        end = mesh.select_nodes(lambda x: x[:, 2] > 5 - 1e-9)
        return float(sol.u[0, end, 0].mean()), float(sol.compliance())

    ours = tip(Grid((2, 2, 10), cell_size=0.5))
    theirs = tip(beam)
    assert theirs[0] == pytest.approx(ours[0], rel=1e-10)
    assert theirs[1] == pytest.approx(ours[1], rel=1e-10)
    # fully integrated H8 on 2 × 2 × 10 is too stiff in bending (measured −14.3 %), and no
    # more than 15 % below Timoshenko's tip deflection of the 5 × 1 × 1 beam under P = 1
    timoshenko = timoshenko_tip_deflection(1.0, 5.0, 1000.0, 0.3, 1.0, 1.0)
    assert 0.85 * timoshenko < theirs[0] < timoshenko
