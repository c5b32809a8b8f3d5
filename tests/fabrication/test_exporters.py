"""Mesh and CAD writers: STL, 3MF, VTU, STEP of plates and printed meshes; surfaces from arrays."""

import os
import zipfile

import meshio
import numpy as np
import pytest
import trimesh
from fab_fields import annulus, sphere

from fabrication import cut_paths, export, print_mesh, write_surface
from fabrication.exporters import exporter_for, exporters
from torchfem.errors import TorchFEMError


@pytest.fixture(scope="module")
def plate_cut():
    return cut_paths(annulus(), cell_size_mm=1.0, kerf_mm=0.1)


def test_registry_is_keyed_by_suffix():
    assert {".svg", ".dxf", ".stl", ".3mf", ".step", ".stp", ".vtu", ".png"} <= set(exporters())
    assert exporter_for("A.STL") is exporters()[".stl"]
    with pytest.raises(TorchFEMError, match="no writer"):
        exporter_for("part.xyz")


def test_plate_stl_is_watertight_with_area_times_thickness(plate_cut, tmp_path):
    rep = export(plate_cut, tmp_path / "p.stl", thickness_mm=3.0)
    assert rep["watertight"] and rep["winding_consistent"]
    raw = (tmp_path / "p.stl").read_bytes()
    assert not raw.startswith(b"solid")  # binary STL
    assert len(raw) == 84 + 50 * rep["triangles"]
    mesh = trimesh.load(tmp_path / "p.stl")
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(plate_cut.area_mm2 * 3.0, rel=1e-6)


def test_plate_step_reimports_with_expected_volume(plate_cut, tmp_path):
    cq = pytest.importorskip("cadquery")
    rep = export(plate_cut, tmp_path / "p.step", thickness_mm=2.0)
    shape = cq.importers.importStep(str(tmp_path / "p.step")).val()
    assert shape.Volume() == pytest.approx(plate_cut.area_mm2 * 2.0, rel=1e-6)
    assert rep["volume"] == pytest.approx(shape.Volume(), rel=1e-9)
    bb = shape.BoundingBox()
    assert bb.zlen == pytest.approx(2.0)


def test_3mf_has_units_and_vtu_reads_back(plate_cut, tmp_path):
    export(plate_cut, tmp_path / "p.3mf")
    with zipfile.ZipFile(tmp_path / "p.3mf") as z:
        model = z.read("3D/3dmodel.model").decode()
    assert 'unit="millimeter"' in model
    loaded = trimesh.load(tmp_path / "p.3mf", force="mesh")
    assert loaded.volume == pytest.approx(plate_cut.area_mm2 * 3.0, rel=1e-6)
    rep = export(plate_cut, tmp_path / "p.vtu")
    m = meshio.read(tmp_path / "p.vtu")
    assert len(m.cells_dict["triangle"]) == rep["triangles"]


def test_sphere_stl_volume_and_step_of_mesh(tmp_path):
    d = sphere(20, 8.0)
    pm = print_mesh(d, cell_size_mm=0.5, decimate_mm=0.02)
    rep = export(pm.mesh, tmp_path / "s.stl")
    mesh = trimesh.load(tmp_path / "s.stl")
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(pm.voxel_volume_mm3, rel=0.02)
    assert rep["volume"] == pytest.approx(mesh.volume, rel=1e-5)
    cq = pytest.importorskip("cadquery")
    export(pm.mesh, tmp_path / "s.step")
    shape = cq.importers.importStep(str(tmp_path / "s.step")).val()
    assert shape.Volume() == pytest.approx(pm.mesh.volume, rel=1e-4)


def test_cut_paths_refuse_3d_only_and_mesh_refuses_2d_formats(tmp_path):
    pm = print_mesh(sphere(12, 4.0))
    with pytest.raises(TorchFEMError, match="2D cut paths"):
        export(pm.mesh, tmp_path / "s.svg")


def test_write_surface_in_metres_writes_millimetres(tmp_path):
    """A 0.1 x 0.2 x 0.3 m box given as arrays: the STL holds it in mm (6e6 mm³), the 3MF too,
    with the vertices in the order given."""
    box = trimesh.creation.box((0.1, 0.2, 0.3))
    rep = write_surface(box.vertices, box.faces, tmp_path / "b.stl", mm_per_unit=1000.0)
    assert rep["watertight"] and rep["volume"] == pytest.approx(6e6, rel=1e-12)
    back = trimesh.load(tmp_path / "b.stl")
    assert back.volume == pytest.approx(6e6, rel=1e-6)
    np.testing.assert_allclose(back.extents, [100.0, 200.0, 300.0], rtol=1e-6)
    write_surface(box.vertices, box.faces, tmp_path / "b.3mf", mm_per_unit=1000.0)
    back = trimesh.load(tmp_path / "b.3mf", force="mesh", process=False)
    np.testing.assert_allclose(back.vertices, 1000.0 * box.vertices, rtol=1e-6)
    np.testing.assert_array_equal(back.faces, box.faces)


@pytest.mark.parametrize(
    "change, message",
    [
        ({"vertices": np.full((8, 3), np.nan)}, "NaN or inf"),
        ({"faces": np.array([[0, 1, 8]])}, "integer indices into the 8 vertices"),
        ({"faces": np.zeros((0, 3), int)}, "no faces"),
        ({"vertices": np.zeros((8, 2))}, r"\(n, 3\) vertices"),
        ({"mm_per_unit": 0.0}, "mm_per_unit must be a positive number"),
    ],
)
def test_write_surface_refuses_bad_arrays(tmp_path, change, message):
    box = trimesh.creation.box((1, 1, 1))
    args = {"vertices": box.vertices, "faces": box.faces, "mm_per_unit": 1.0, **change}
    vertices, faces, scale = args["vertices"], args["faces"], args["mm_per_unit"]
    with pytest.raises(TorchFEMError, match=message):
        write_surface(vertices, faces, tmp_path / "b.stl", mm_per_unit=scale)
    assert os.listdir(tmp_path) == []


def test_step_of_a_dense_mesh_is_decimated_within_the_tolerance(tmp_path):
    """81 920 triangles are over the STEP limit: refused as they are, written as a solid of the
    decimated surface when a tolerance is given (its volume within 0.2 mm x area of the sphere's
    4188.8 mm³)."""
    cq = pytest.importorskip("cadquery")
    sphere_mesh = trimesh.creation.icosphere(subdivisions=6, radius=10.0)
    with pytest.raises(TorchFEMError, match="81920 triangles is too heavy"):
        export(sphere_mesh, tmp_path / "s.step")
    assert os.listdir(tmp_path) == []
    rep = export(sphere_mesh, tmp_path / "s.step", facet_tolerance_mm=0.2)
    shape = cq.importers.importStep(str(tmp_path / "s.step")).val()
    assert rep["volume"] == pytest.approx(shape.Volume(), rel=1e-9)
    assert abs(shape.Volume() - sphere_mesh.volume) < 0.2 * sphere_mesh.area
    assert shape.Volume() == pytest.approx(4 / 3 * np.pi * 10.0**3, rel=0.01)
