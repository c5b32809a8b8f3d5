"""designs.shapeedit and torchfem.domain_stiffness (paper 004): the closed-form stiffness against
direct assembly, the local update, the sensitivities against finite differences, the editor
against a fresh solve, and the two experiments at reduced size."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from designs.shapeedit import Domains, ShapeEditor, builtin, optimize_scaling
from designs.shapeedit import optimize as sqp
from designs.shapeedit.editor import PLA
from torchfem import Elasticity, Grid
from torchfem.domain_stiffness import DomainStiffness
from torchfem.errors import TorchFEMError
from torchfem.materials import Isotropic
from torchfem.mesh_tools import hex_to_tetra


def _bar(n=12):
    mesh = hex_to_tetra(Grid((n, 2, 2), cell_size=0.005), order=2)
    model = Elasticity(mesh, PLA).fix(where=lambda x: x[:, 0] < 1e-9)
    model.add_force(where=lambda x: x[:, 0] > 0.005 * n - 1e-9, force=[0, 0, -5.0], total=True)
    cuts = [([0.02, 0, 0], [1, 0, 0]), ([0.04, 0, 0], [1, 0, 0])]
    return model, Domains.from_planes(mesh, cuts, blend=0.008)


def _upper(model, nodes):
    asm = model.assembler
    _, _, slots = asm.pattern.upper_triangle
    Ke = model.mesh.element.stiffness(nodes, model.voigt()[0])
    return asm.values(Ke).numpy()[slots]


def test_closed_form_stiffness_equals_direct_assembly_of_the_scaled_cells():
    mesh = hex_to_tetra(Grid((6, 3, 2)), order=2)
    domain = (mesh.centroids()[:, 0] // 2).long()
    frames = torch.tensor(Rotation.random(3, random_state=1).as_matrix())
    model = Elasticity(mesh, Isotropic(1.0, 0.3)).fix(where=lambda x: x[:, 0] < 1e-9)
    ds = DomainStiffness(mesh, Isotropic(1.0, 0.3), domain, frames=frames, free=~model.fixed)
    s = torch.tensor([[1, 1, 1], [1.3, 0.8, 1.1], [0.7, 1.2, 1.5]], dtype=torch.float64)
    R = torch.tensor(Rotation.random(3, random_state=2).as_matrix())
    coords = mesh.nodes[mesh.cells]
    moved = torch.empty_like(coords)
    for d in range(3):  # each cell scaled in its domain's frame, then turned
        Q = frames[d]
        moved[domain == d] = coords[domain == d] @ Q @ torch.diag(s[d]) @ Q.T @ R[d].T
    ref = _upper(model, moved)
    got = ds.values(scales=s, rotations=R).numpy()
    assert np.abs(got - ref).max() <= 1e-13 * np.abs(ref).max()
    # the direct assembly from coordinates, and the local update of one domain
    assert np.abs(ds.direct_values(mesh.nodes).numpy() - _upper(model, coords)).max() < 1e-13
    ds.values(scales=s, rotations=R)  # update() edits the last assembled state
    s2 = s.clone()
    s2[1] = torch.tensor([0.9, 1.4, 1.0])
    local = ds.update([1], scales=s2, rotations=R).clone()
    assert torch.equal(local, ds.values(scales=s2, rotations=R))


def test_stiffness_derivative_from_the_same_coefficients():
    mesh = hex_to_tetra(Grid((4, 2, 2)), order=2)
    ds = DomainStiffness(mesh, Isotropic(1.0, 0.3), torch.zeros(mesh.n_cells, dtype=torch.long))
    s = torch.tensor([[1.2, 0.9, 1.1]], dtype=torch.float64)
    u = torch.randn(
        mesh.n_nodes, 3, 1, dtype=torch.float64, generator=torch.Generator().manual_seed(0)
    )
    for axis in range(3):
        dK = ds.derivative_blocks(0, s, axis)
        h = 1e-6
        sp_, sm = s.clone(), s.clone()
        sp_[0, axis] += h
        sm[0, axis] -= h
        fd = (
            ds.evaluate(ds._coef[0], _m(sp_[0]), None) - ds.evaluate(ds._coef[0], _m(sm[0]), None)
        ) / (2 * h)
        assert torch.allclose(dK, fd, rtol=1e-7, atol=1e-9 * float(dK.abs().max()))
        y = ds.block_matvec(0, dK, u)
        assert y.shape == u.shape


def _m(s):
    from torchfem.domain_stiffness import scale_monomials

    return scale_monomials(s)


def test_editor_matches_a_fresh_solve_after_scaling_turning_and_moving():
    model, domains = _bar()
    editor = ShapeEditor(model, domains)
    a = editor.analyse()
    assert abs(a.max_von_mises - editor.check().max_von_mises) <= 1e-9 * a.max_von_mises
    editor.scale(domains.names[2], [1, 1.3, 1.3])
    editor.rotate(domains.names[4], [0, 0.2, 0])
    editor.translate(domains.names[4], [0, 0.001, 0])
    a, fresh = editor.analyse(), editor.check()
    assert float((a.von_mises - fresh.von_mises).abs().max()) <= 1e-8 * fresh.max_von_mises
    editor.undo()
    editor.undo()
    editor.undo()
    back = editor.analyse().max_von_mises
    assert abs(back - editor.check().max_von_mises) <= 1e-8 * back
    with pytest.raises(TorchFEMError, match="blends between"):
        editor.scale(domains.names[1], [1, 2, 2])
    with pytest.raises(TorchFEMError, match="nothing to undo"):
        editor.undo()


def test_stress_sensitivities_match_finite_differences():
    model, domains = _bar()
    editor = ShapeEditor(model, domains, solver="direct")
    S = editor.state.scales.clone()
    S[0, 1], S[2, 2], S[4, 1] = 1.2, 0.9, 1.1
    editor._replace_scales(S)
    a = editor.analyse()
    variables = [(0, 1), (0, 2), (2, 1), (2, 2), (4, 2)]
    vertices = [a.argmax, 100, 300]
    rhs = sqp._sensitivity_rhs(editor, variables, a.displacements.reshape(-1))
    du = torch.zeros(editor.mesh.n_dofs, len(variables), dtype=torch.float64)
    du[editor.free] = editor.solve_many(rhs)
    _, J = sqp._stress_jacobian(editor, variables, vertices, a.displacements, du)
    h = 1e-5
    for c, (d, k) in enumerate(variables):
        plus, minus = S.clone(), S.clone()
        plus[d, k] += h
        minus[d, k] -= h
        editor._replace_scales(plus)
        vp = editor.analyse().von_mises[vertices]
        editor._replace_scales(minus)
        vm = editor.analyse().von_mises[vertices]
        fd = (vp - vm) / (2 * h)
        assert torch.allclose(J[:, c], fd, rtol=1e-4, atol=1e-4 * float(fd.abs().max()) + 1e-3)


def test_touching_scalable_domains_are_refused():
    mesh = hex_to_tetra(Grid((4, 1, 1)), order=2)
    labels = (mesh.centroids()[:, 0] > 2).long().numpy()
    with pytest.raises(TorchFEMError, match="touch and are both scalable"):
        Domains.from_labels(mesh, labels, kinds=("R", "R"))
    with pytest.raises(TorchFEMError, match="one per cell"):
        Domains.from_labels(mesh, labels[:-1])
    with pytest.raises(TorchFEMError, match="do not cut"):
        Domains.from_planes(mesh, [([10.0, 0, 0], [1, 0, 0])], blend=0.5)


@pytest.mark.slow
def test_opener_scaling_brings_the_stress_to_the_limit_checked_by_a_fresh_solve():
    setup = builtin("opener", edge_length=0.003)
    editor = ShapeEditor(setup.model, setup.domains)
    result = optimize_scaling(editor, 55e6, max_iter=10)
    assert result.max_von_mises_before > 100e6  # the neck region is overstressed
    # the meshes of fTetWild differ slightly from run to run: bounds, not exact values
    assert result.iterations <= 10
    fresh = editor.check()
    assert fresh.max_von_mises <= 55e6 * 1.005
    assert fresh.max_von_mises >= 55e6 * 0.95  # no more material than needed
    assert {"neck", "handle"} & set(result.domains_optimized)
    # the paper's variant (σ linearized, only the new peak constrained) gets there too
    paper = ShapeEditor(setup.model, setup.domains)
    slow = optimize_scaling(paper, 55e6, max_iter=12, linearization="stress", grow="peak", step=0.5)
    assert paper.check().max_von_mises <= 55e6 * 1.005 and slow.iterations <= 12


@pytest.mark.slow
def test_bird_leg_scaling_brings_the_stress_under_the_limit():
    setup = builtin("bird", edge_length=0.0012)
    editor = ShapeEditor(setup.model, setup.domains)
    result = optimize_scaling(editor, 55e6, max_iter=10)
    assert result.max_von_mises_before > 55e6
    assert result.iterations <= 10
    assert editor.check().max_von_mises <= 55e6 * 1.005
    assert "leg0" in result.domains_optimized


def test_cli_shape_edit_mistakes_are_one_line(tmp_path, capsys):
    from cli.main import main

    cases = [
        (
            [
                "--mesh",
                str(tmp_path / "none.stl"),
                "--fix",
                "0,0,0:1,1,1",
                "--load",
                "0,0,0:1,1,1:0,0,1",
                "--domains",
                "planes:x=0.5",
            ],
            "none.stl",
        ),
        (["--problem", "opener", "--mesh", "a.stl"], "not both"),
        (["--mesh", "a.stl"], "needs --fix"),
        (["--problem", "opener", "--threshold-mpa", "-3"], "threshold"),
    ]
    for extra, message in cases:
        with pytest.raises(SystemExit) as exc:
            main(["run", "shape-edit", *extra, "--out", str(tmp_path / "o")])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err and err.count("\n") == 1


def test_meshing_leaves_no_file_in_the_working_directory(tmp_path, monkeypatch):
    import trimesh

    from torchfem.tetmesh import tetrahedralize

    monkeypatch.chdir(tmp_path)
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    mesh = tetrahedralize(box.vertices, box.faces, edge_length=0.5)
    assert mesh.n_cells > 0
    assert list(tmp_path.iterdir()) == []  # fTetWild's __tracked_surface.stl went elsewhere


def test_docstring_examples_of_the_editor():
    import doctest

    import designs.shapeedit.editor as editor_module

    result = doctest.testmod(editor_module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


@pytest.mark.slow
def test_the_guide_pages_example_runs(tmp_path, monkeypatch, capsys):
    import re
    from pathlib import Path

    from designs.shapeedit import opener

    page = (Path(__file__).parents[2] / "docs" / "shapeedit.md").read_text(encoding="utf-8")
    code = re.search(r"```python\n(.*?)```", page, re.S).group(1)
    opener().surface.export(tmp_path / "opener.stl")
    monkeypatch.chdir(tmp_path)
    exec(code.replace("edge_length=0.002", "edge_length=0.004"), {})  # a coarser mesh
    printed = [float(line.split()[0]) for line in capsys.readouterr().out.splitlines()]
    before, thicker, after = printed
    assert thicker < before and after <= 55.3


@pytest.mark.slow
def test_cli_shape_edit_writes_its_files_and_one_json_object(tmp_path, capsys):
    import json

    from cli.main import main

    out = tmp_path / "opener"
    assert main(["run", "shape-edit", "--problem", "opener", "--edge-length", "0.004",
                 "--out", str(out), "--json"]) == 0  # fmt: skip
    report = json.loads(capsys.readouterr().out)
    for key in ("max_von_mises_before", "max_von_mises_after", "iterations",
                "constrained_vertices", "domains_optimized", "scales", "time_s"):  # fmt: skip
        assert key in report
    assert report["max_von_mises_after"] <= 55e6 * 1.005 < report["max_von_mises_before"]
    for name in ("edited.stl", "edited.vtu", "stress.png", "result.json"):
        assert (out / name).stat().st_size > 0
    import meshio

    vtu = meshio.read(out / "edited.vtu")
    assert {"von_mises_before", "von_mises_after"} <= set(vtu.point_data)
    assert "error_eta" in vtu.cell_data
