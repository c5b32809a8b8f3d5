"""Material design from force–displacement pairs (Li & Zheng 2022): problem validation, the
fidelity's adjoint, ADMM pieces, quantization, the paper's bar experiments, CLI and output."""

from __future__ import annotations

import json
import subprocess
import sys
from itertools import product
from pathlib import Path

import numpy as np
import pytest
import torch

from designs.material import (
    Fidelity,
    LoadCase,
    Problem,
    Settings,
    bar_ground_truth,
    bar_problem,
    displacement_errors,
    distinct_values,
    face_adjacency,
    figure_problem,
    hard_threshold,
    load_problem,
    modulus_error,
    quantize,
    regions,
    run,
    write_result,
)
from torchfem import Grid, Mesh
from torchfem.errors import TorchFEMError

ROOT = Path(__file__).resolve().parents[2]
PAPER_EPS_U = {0: 0.0248, 1: 0.0061, 2: 0.0053}  # Li & Zheng 2022, Table 1 (bar)


def tiny_problem(**kw) -> Problem:
    """A 3 × 1 × 1 cantilever with a two-material ground truth and synthetic targets."""
    grid = Grid((3, 1, 1), cell_size=1.0)
    end = grid.select_nodes(lambda x: x[:, 0] > 3 - 1e-9)
    force = torch.tensor([[0.0, 0.0, -1.0]]).expand(len(end), 3).clone()
    fields = dict(
        mesh=grid,
        fixed=grid.select_nodes(lambda x: x[:, 0] < 1e-9),
        load_cases=(LoadCase(end, force, end),),
        E_min=0.1,
        E_max=10.0,
        E_ref=1.0,
        grid=grid,
        grid_cells=torch.arange(3),
    )
    fields.update(kw)
    return Problem(**fields).with_synthetic_targets(torch.tensor([2.0, 1.0, 1.0]))


# ---------------------------------------------------------------------------- adjacency, regions
def test_face_adjacency_matches_brute_force():
    grid = Grid((2, 3, 4))
    pairs = face_adjacency(grid)
    # closed form for a structured grid: (nx-1) ny nz + nx (ny-1) nz + nx ny (nz-1)
    assert len(pairs) == 1 * 3 * 4 + 2 * 2 * 4 + 2 * 3 * 3
    cells = [set(c) for c in grid.cells.tolist()]
    brute = {(i, j) for i, j in product(range(len(cells)), repeat=2) if i < j}
    brute = {(i, j) for i, j in brute if len(cells[i] & cells[j]) == 4}
    assert {tuple(p) for p in pairs.tolist()} == brute


def test_regions_and_distinct_values():
    grid = Grid((5, 1, 1))
    pairs = face_adjacency(grid)
    E = torch.tensor([1.0, 1.0, 2.0, 2.0, 1.0])
    n, labels = regions(E, pairs, tol=1e-6)
    assert n == 3  # the last cell has the first region's value but is not connected to it
    assert labels[0] == labels[1] != labels[2] == labels[3] != labels[4]
    assert distinct_values(E, 1e-6) == 2
    assert regions(E + torch.tensor([0, 1e-4, 0, 0, 0]), pairs, tol=1e-3)[0] == 3
    assert regions(E, pairs, tol=1.5)[0] == 1


def test_quantize_palette_snap_of_ground_truth_has_zero_error():
    p = tiny_problem()
    fid = Fidelity(p)
    E = torch.tensor([2.05, 0.97, 1.02])
    q = quantize(E, face_adjacency(p.mesh), tol=0.1, palette=[1.0, 2.0, 5.0], fidelity=fid)
    assert q.n_regions == 2 and q.n_values == 2
    assert q.E_snapped.tolist() == [2.0, 1.0, 1.0]
    assert max(q.eps_u_snapped) < 1e-10


# ---------------------------------------------------------------------------- fidelity
def test_fidelity_gradcheck():
    p = tiny_problem()
    fid = Fidelity(p)
    x = torch.tensor([1.3, 0.8, 1.7], requires_grad=True)
    assert torch.autograd.gradcheck(fid, (x,), eps=1e-6, atol=1e-8, rtol=1e-5)


def test_fidelity_is_zero_at_ground_truth_and_best_uniform_is_exact():
    p = tiny_problem()
    fid = Fidelity(p)
    assert float(fid(torch.tensor([2.0, 1.0, 1.0]))) < 1e-25
    # homogeneous truth: the closed-form uniform fit recovers it exactly
    q = p.with_synthetic_targets(torch.full((3,), 3.7))
    assert Fidelity(q).best_uniform() == pytest.approx(3.7, rel=1e-12)


@pytest.mark.parametrize("as_mesh", [False, True])
def test_direct_path_matches_torch_autograd(as_mesh):
    """The optimizers' direct path (precomputed K_e⁰, PARDISO analysis once) against the torch
    path through the core's adjoint solve (SuperLU): value, gradient and displacements, on a
    Grid (one shared element matrix) and on a general mesh (one matrix per cell)."""
    pytest.importorskip("pypardiso")
    grid = Grid((3, 2, 2), cell_size=(1.0, 0.5, 0.7))
    mesh = Mesh(grid.nodes * torch.tensor([1.0, 1.0, 1.3]), grid.cells) if as_mesh else grid
    end = mesh.select_nodes(lambda x: x[:, 0] > 3 - 1e-9)
    mid = mesh.select_nodes(lambda x: (x[:, 0] - 1.0).abs() < 1e-9)
    f1 = torch.tensor([[0.0, 0.0, -1.0]]).expand(len(end), 3).clone()
    f2 = torch.tensor([[0.0, 0.5, 0.0]]).expand(len(end), 3).clone()
    p = Problem(
        mesh=mesh,
        fixed=mesh.select_nodes(lambda x: x[:, 0] < 1e-9),
        load_cases=(LoadCase(end, f1, torch.cat([end, mid])), LoadCase(end, f2, end)),
        E_min=0.1,
        E_max=10.0,
        E_ref=1.0,
    ).with_synthetic_targets(torch.linspace(1.0, 3.0, 12))
    fast, ref = Fidelity(p), Fidelity(p, backend="splu")
    assert fast.direct is not None and ref.direct is None
    x = np.random.default_rng(1).uniform(0.5, 4.0, 12)
    f_fast, g_fast = fast.value_and_grad(x)
    f_ref, g_ref = ref.value_and_grad(x)
    assert f_fast == pytest.approx(f_ref, rel=1e-10)
    np.testing.assert_allclose(g_fast, g_ref, rtol=1e-8, atol=1e-12 * np.abs(g_ref).max())
    torch.testing.assert_close(
        fast.displacements(torch.tensor(x)), ref.displacements(torch.tensor(x))
    )
    # the same x again is served from the cache: no new factorization
    n = fast.factorizations
    fast.value_and_grad(x)
    assert fast.factorizations == n


def _two_case_cantilever(shape=(6, 3, 3)):
    """A cantilever grid with two load cases (one also observed at mid-length) and a linearly
    varying synthetic ground truth."""
    mesh = Grid(shape, cell_size=1.0)
    lx = shape[0]
    end = mesh.select_nodes(lambda x: x[:, 0] > lx - 1e-9)
    mid = mesh.select_nodes(lambda x: (x[:, 0] - lx // 2).abs() < 1e-9)
    f1 = torch.tensor([[0.0, 0.0, -1.0]]).expand(len(end), 3).clone()
    f2 = torch.tensor([[0.0, 0.5, 0.0]]).expand(len(end), 3).clone()
    return Problem(
        mesh=mesh,
        fixed=mesh.select_nodes(lambda x: x[:, 0] < 1e-9),
        load_cases=(LoadCase(end, f1, torch.cat([end, mid])), LoadCase(end, f2, end)),
        E_min=0.1,
        E_max=10.0,
        E_ref=1.0,
    ).with_synthetic_targets(torch.linspace(1.0, 3.0, mesh.n_cells))


def test_factor_reuse_by_pcg_matches_the_exact_path():
    """Factorization reuse: at a new x the forward and adjoint systems are solved by CG
    preconditioned with the stale factor of an earlier x. Value and gradient must equal those
    of a fresh factorization to 1e-8 relative; past the contrast bound, or when CG would need
    more than ``max_cg`` iterations, the path refactorizes and is exact again."""
    pytest.importorskip("pypardiso")
    p = _two_case_cantilever()
    fast, ref = Fidelity(p), Fidelity(p)
    fast.direct.reuse, ref.direct.reuse = True, False
    fast.direct.adaptive = False  # the time-based rule is tested below
    rng = np.random.default_rng(3)
    x0 = rng.uniform(0.5, 4.0, p.mesh.n_cells)
    fast.value_and_grad(x0)
    assert fast.factorizations == 1 and fast.cg_iterations == 0
    # contrast max(x1/x0)/min(x1/x0) ≈ 1.7 ≤ 2: served by CG on the factor of x0
    x1 = x0 * rng.uniform(0.75, 1.3, p.mesh.n_cells)
    f, g = fast.value_and_grad(x1)
    fr, gr = ref.value_and_grad(x1)
    assert fast.factorizations == 1 and fast.cg_solves == 2  # forward and adjoint
    assert 2 <= fast.cg_iterations <= 2 * fast.direct.max_cg
    assert f == pytest.approx(fr, rel=1e-8)
    np.testing.assert_allclose(g, gr, rtol=1e-8, atol=1e-8 * np.abs(gr).max())
    u, ur = (fid.displacements(torch.tensor(x1)).numpy() for fid in (fast, ref))
    np.testing.assert_allclose(u, ur, rtol=1e-9, atol=1e-10 * np.abs(ur).max())
    # a contrast of 3 exceeds the bound: a new factorization, no CG
    x2 = x0 * np.where(np.arange(p.mesh.n_cells) % 2 == 0, 1.0, 3.0)
    it = fast.cg_iterations
    f, g = fast.value_and_grad(x2)
    fr, gr = ref.value_and_grad(x2)
    assert fast.factorizations == 2 and fast.cg_iterations == it
    assert f == pytest.approx(fr, rel=1e-12)
    # CG capped at one iteration misses its tolerance: it gives up and refactorizes, still exact
    fast.direct.max_cg = 1
    x3 = x2 * rng.uniform(0.8, 1.2, p.mesh.n_cells)
    f, g = fast.value_and_grad(x3)
    fr, gr = ref.value_and_grad(x3)
    assert fast.factorizations == 3 and fast.cg_iterations == it + 1
    assert f == pytest.approx(fr, rel=1e-12)
    np.testing.assert_allclose(g, gr, rtol=1e-10, atol=1e-10 * np.abs(gr).max())


def test_factor_reuse_refactorizes_when_cg_costs_more_than_the_average():
    """The adaptive rule: once an evaluation's CG took longer than the average evaluation of
    the factor's cycle (its factorization included), the next new x is factorized."""
    pytest.importorskip("pypardiso")
    p = _two_case_cantilever()
    fid = Fidelity(p)
    fid.direct.reuse, fid.direct.adaptive = True, True
    rng = np.random.default_rng(4)
    x0 = rng.uniform(0.5, 4.0, p.mesh.n_cells)
    fid.value_and_grad(x0)
    fid.value_and_grad(x0 * rng.uniform(0.9, 1.1, p.mesh.n_cells))
    assert fid.factorizations == 1 and fid.cg_solves == 2
    fid.direct._eval_time = 1e3  # as if that CG had been slow: far above the cycle's average
    it = fid.cg_iterations
    fid.value_and_grad(x0 * rng.uniform(0.9, 1.1, p.mesh.n_cells))
    assert fid.factorizations == 2 and fid.cg_iterations == it
    # right after a factorization CG is tried again
    fid.value_and_grad(x0 * rng.uniform(0.9, 1.1, p.mesh.n_cells))
    assert fid.factorizations == 2 and fid.cg_iterations > it


def test_factor_reuse_in_admm_keeps_the_result():
    """A short L0 run with reuse forced on ends where the exact path ends, with fewer
    factorizations; the counters reach the result."""
    pytest.importorskip("pypardiso")
    from designs.material import direct

    p = _two_case_cantilever((8, 2, 2))
    settings = Settings(max_iterations=3, inner_iterations=5, refit_iterations=0)
    saved = direct.REUSE_ABOVE, direct.ADAPTIVE
    try:
        direct.REUSE_ABOVE, direct.ADAPTIVE = sys.maxsize, False
        exact = run(p, settings)
        direct.REUSE_ABOVE = 0
        reused = run(p, settings)
    finally:
        direct.REUSE_ABOVE, direct.ADAPTIVE = saved
    assert exact.cg_iterations == 0 and reused.cg_iterations > 0 and reused.cg_solves > 0
    assert reused.factorizations < exact.factorizations
    assert reused.summary()["cg_iterations"] == reused.cg_iterations
    np.testing.assert_allclose(reused.E.numpy(), exact.E.numpy(), rtol=1e-6)


def test_projected_gradient_norm_closed_form():
    from scipy.optimize import Bounds

    from designs.material.optimize import _projected_norm

    b = Bounds(np.zeros(3), np.ones(3))
    # interior: the gradient itself; at a bound with the gradient pushing out: 0
    assert _projected_norm(np.array([0.5, 0.0, 1.0]), np.array([0.2, 0.3, -0.4]), b) == 0.2
    assert _projected_norm(np.array([0.5, 0.0, 1.0]), np.array([0.0, -0.3, 0.0]), b) == 0.3


# ---------------------------------------------------------------------------- ADMM pieces
def test_hard_threshold_minimizes_eq12_pointwise():
    rng = np.random.default_rng(0)
    mu, r_p = 0.3, 2.0
    d, lam = rng.normal(size=200), rng.normal(size=200)
    P = hard_threshold(d + lam / r_p, mu, r_p)

    def g(P):
        return mu * (P != 0) + 0.5 * r_p * (d - P) ** 2 + lam * (d - P)

    # the minimizer over P != 0 is d + lam / r_p; compare with P = 0
    best = np.minimum(g(np.zeros_like(d)), g(d + lam / r_p))
    np.testing.assert_allclose(g(P), best)


# ---------------------------------------------------------------------------- validation
def _bar_like(**kw):
    grid = Grid((2, 1, 1))
    end = torch.tensor([9, 10, 11])
    fields = dict(
        mesh=grid,
        fixed=torch.tensor([0, 1, 2, 3]),
        load_cases=(LoadCase(end, torch.ones(3, 3), end, torch.ones(3, 3)),),
    )
    fields.update(kw)
    return Problem(**fields)


@pytest.mark.parametrize(
    "kw, message",
    [
        (dict(fixed=torch.tensor([0, 99])), "vertex index 99 out of range"),
        (
            dict(
                load_cases=(
                    LoadCase(
                        torch.tensor([9]), torch.zeros(1, 3), torch.tensor([9]), torch.ones(1, 3)
                    ),
                )
            ),
            "targets without forces",
        ),
        (dict(mesh=Grid((2, 1))), "all-hexahedron"),
        (dict(E_min=1e8, E_max=1e7), "E_min must be below E_max"),
        (dict(fixed=torch.tensor([], dtype=torch.long)), "no fixed vertices"),
    ],
)
def test_problem_errors(kw, message):
    with pytest.raises(TorchFEMError, match=message):
        _bar_like(**kw)


def test_underconstrained_fixing_is_reported():
    from torchfem.errors import UnderConstrainedError

    with pytest.raises(UnderConstrainedError):
        run(_bar_like(fixed=torch.tensor([0])), Settings(max_iterations=1))


# ---------------------------------------------------------------------------- metrics
def test_metrics_closed_forms():
    t = [torch.tensor([[3.0, 4.0, 0.0], [1.0, 0.0, 0.0]])]
    s = [torch.tensor([[3.0, 4.0, 0.5], [1.0, 0.0, 0.02]])]
    assert displacement_errors(s, t) == [pytest.approx(0.1)]
    assert modulus_error(torch.tensor([1.0, 3.0]), torch.tensor([2.0, 2.0])) == pytest.approx(0.5)


# ---------------------------------------------------------------------------- the paper's bar
def test_bar_geometry_and_ground_truth():
    p = bar_problem(2)
    assert (p.mesh.n_nodes, p.mesh.n_cells) == (825, 512)
    assert p.mesh.size == pytest.approx((0.5, 0.05, 0.05))
    assert len(p.fixed) == 25 and len(p.load_cases[0].target_vertices) == 75
    E = bar_ground_truth(p.mesh).reshape(32, 4, 4)[:, 0, 0]
    assert float(E[0]) == pytest.approx(6e7 - 4e7 / 32)  # linear: 6e7 at 0, 2e7 at 0.25 m
    assert float(E[-1]) == pytest.approx(0.5e7 + 1.5e7 / 32)


@pytest.mark.parametrize("extra", [0, 1, 2])
def test_bar_reaches_paper_eps_u_with_reduced_iterations(extra):
    r = run(
        bar_problem(extra), Settings(max_iterations=10, inner_iterations=10, refit_iterations=60)
    )
    assert r.eps_u_max <= PAPER_EPS_U[extra]
    assert r.eps_E is not None and np.isfinite(r.eps_E)


@pytest.mark.slow
@pytest.mark.parametrize("extra", [0, 1, 2])
def test_bar_full_settings(extra):
    r = run(bar_problem(extra))
    assert r.eps_u_max <= PAPER_EPS_U[extra]
    assert r.n_regions < 512


def test_l0_gives_fewer_regions_than_l2_on_three_materials():
    p0 = figure_problem(20, mu=1e-6, r_p=1e-5, weights="sum")
    p2 = figure_problem(20, regularization="l2", mu=1e-6, weights="sum")
    r0 = run(p0, Settings(max_iterations=8, inner_iterations=10, refit_iterations=30))
    r2 = run(p2, Settings(l2_iterations=80))
    assert r0.n_regions < r2.n_regions
    assert r0.eps_u_max < 0.05


def test_mean_weights_are_the_summed_weights_times_observed_over_pairs():
    """weights="mean" reads μ, r_p per observed component and per adjacent pair: the run equals
    the paper-form ("sum") run with both multiplied by n_obs / n_pairs."""
    p = bar_problem(1, mu=3e-6, r_p=2e-4)
    n_pairs = len(face_adjacency(p.mesh))
    assert n_pairs == 31 * 16 + 32 * 2 * 3 * 4  # 4 x 4 x 32 cells: x-, y- and z-faces
    assert p.n_observed == 3 * 2 * 25  # the free end and the mid-length section
    scale = p.n_observed / n_pairs
    assert p.weight_scale(n_pairs) == pytest.approx(scale)
    settings = Settings(max_iterations=2, inner_iterations=3, refit_iterations=0)
    mean = run(p, settings)
    summed = run(bar_problem(1, mu=3e-6 * scale, r_p=2e-4 * scale, weights="sum"), settings)
    assert mean.summary()["mu_sum"] == pytest.approx(3e-6 * scale)
    assert mean.summary()["r_p_sum"] == pytest.approx(2e-4 * scale)
    np.testing.assert_allclose(mean.E.numpy(), summed.E.numpy(), rtol=1e-12)
    with pytest.raises(TorchFEMError, match="weights must be one of"):
        bar_problem(0, weights="total")


def test_merge_small_regions_joins_the_closest_neighbour():
    from designs.material.optimize import merge_small_regions

    # a chain of 7 cells and a separate cell 7: regions {0,1,2}, {3}, {4,5,6}, {7}
    pairs = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 6]])
    labels = np.array([0, 0, 0, 1, 2, 2, 2, 3])
    x = np.array([1.0, 1.0, 1.0, 1.9, 2.0, 2.0, 2.0, 5.0])
    out, merged = merge_small_regions(labels, pairs, x, min_cells=2)
    # cell 3 (1.9) joins {4,5,6} (mean 2.0), not {0,1,2} (1.0); cell 7 has no neighbour: kept
    assert merged == 1
    assert len(set(out[[3, 4, 5, 6]])) == 1 and out[3] != out[0] and len(np.unique(out)) == 3
    # a chain where the smallest goes first and the merged region may still be small
    labels = np.array([0, 1, 2, 2, 2, 2, 2, 3])
    out, merged = merge_small_regions(labels, pairs, x, min_cells=3)
    assert merged == 2 and len(np.unique(out[:7])) == 1


# ---------------------------------------------------------------------------- TOML, CLI, output
TOML = """
name = "tiny"
[mesh]
grid = {{ shape = [4, 1, 1], cell_size = 1.0 }}
unit = "m"
[material]
nu = 0.3
E_min = 0.1
E_max = 10.0
E_ref = 1.0
[regularization]
type = "l0"
mu = 1e-4
r_p = 1e-3
[fixed]
vertices = {{ box = [[0, 0, 0], [0, 1, 1]] }}
[[load_cases]]
force_vertices = {force_vertices}
force = [0.0, 0.0, -1.0]
target_vertices = {{ box = [[4, 0, 0], [4, 1, 1]] }}
[ground_truth]
E = [3.0, 3.0, 1.0, 1.0]
"""


def test_toml_problem(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TOML.format(force_vertices="{ box = [[4, 0, 0], [4, 1, 1]] }"))
    p = load_problem(path)
    assert p.mesh.n_cells == 4 and len(p.fixed) == 4 and p.length_unit == "m"
    assert p.load_cases[0].targets.shape == (4, 3)
    assert load_problem(path, mu=0.5).mu == 0.5
    path.write_text(TOML.format(force_vertices="[17, 18, 19, 400]"))
    with pytest.raises(TorchFEMError, match="out of range"):
        load_problem(path)


def _cli_inprocess(capsys, *args):
    """Run ``torchfem run material ARGS`` in this process: (exit code, stderr)."""
    from cli.main import main

    try:
        code = main(["run", "material", *args])
    except SystemExit as exc:
        code = exc.code
    return code, capsys.readouterr().err


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "cli.main", "run", "material", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )


def test_cli_bar_json_and_result_directory(tmp_path):
    from fabrication import read_result

    out = tmp_path / "bar"
    proc = _cli(
        "--problem",
        "bar",
        "--max-iterations",
        "2",
        "--inner-iterations",
        "5",
        "--out",
        str(out),
        "--json",
        "--palette",
        "5e6",
        "2e7",
        "6e7",
    )
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert {
        "eps_u",
        "eps_E",
        "n_regions",
        "iterations",
        "time_s",
        "factorizations",
        "cg_iterations",
    } <= set(report)
    data = read_result(out)
    assert data.design == "material" and data.grid_shape == (32, 4, 4)
    assert data.arrays["youngs_modulus"].shape == (512,)
    assert data.anchors[0].all() and data.anchors[-1].all() and not data.anchors[10].any()
    assert (out / "material.vtu").exists()
    assert report["eps_u_snapped"] >= 0


@pytest.mark.parametrize(
    "edit, message",
    [
        ("vertices = [0, 1, 2, 3, 999]", "out of range"),
        ("E_min = 20.0", "E_min must be below E_max"),
        ("force = [0.0, 0.0, 0.0]", "targets without forces"),
        ("vertices = []", "no fixed vertices"),
    ],
)
def test_cli_errors(tmp_path, capsys, edit, message):
    text = TOML.format(force_vertices="{ box = [[4, 0, 0], [4, 1, 1]] }")
    key = edit.split(" = ")[0]
    lines = text.splitlines()
    idx = next(i for i, line in enumerate(lines) if line.startswith(key + " ="))
    lines[idx] = edit
    path = tmp_path / "bad.toml"
    path.write_text("\n".join(lines))
    code, err = _cli_inprocess(capsys, "--config", str(path), "--out", str(tmp_path / "o"))
    assert code == 2
    assert message in err and err.count("\n") == 1


def test_cli_rejects_non_hex_mesh(tmp_path, capsys):
    import meshio

    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    meshio.write(tmp_path / "tet.vtu", meshio.Mesh(pts, [("tetra", np.array([[0, 1, 2, 3]]))]))
    text = TOML.format(force_vertices="[1]").replace(
        "grid = { shape = [4, 1, 1], cell_size = 1.0 }", 'file = "tet.vtu"'
    )
    text = text.replace("{ box = [[0, 0, 0], [0, 1, 1]] }", "[0]").replace(
        "{ box = [[4, 0, 0], [4, 1, 1]] }", "[1]"
    )
    (tmp_path / "tet.toml").write_text(text)
    code, err = _cli_inprocess(capsys, "--config", str(tmp_path / "tet.toml"), "--out", "o")
    assert code == 2
    assert "hexahedron" in err and err.count("\n") == 1


def test_region_stls(tmp_path):
    import trimesh

    p = tiny_problem()
    r = run(p, Settings(max_iterations=2, inner_iterations=5))
    paths = write_result(tmp_path / "r", r, stl=True)
    stls = sorted(paths.glob("region_*.stl"))
    assert len(stls) == r.n_regions
    vol = sum(trimesh.load(s).volume for s in stls)
    assert vol == pytest.approx(3.0, rel=1e-6)  # three unit cubes (length unit "model")


def test_mesh_from_file_roundtrip(tmp_path):
    from torchfem.io import write_mesh

    grid = Grid((3, 1, 1))
    write_mesh(tmp_path / "bar.vtu", Mesh(grid.nodes, grid.cells, "hexahedron"))
    text = (
        TOML.format(force_vertices="{ box = [[3, 0, 0], [3, 1, 1]] }")
        .replace("grid = { shape = [4, 1, 1], cell_size = 1.0 }", 'file = "bar.vtu"')
        .replace("[4, 0, 0], [4, 1, 1]", "[3, 0, 0], [3, 1, 1]")
        .replace("E = [3.0, 3.0, 1.0, 1.0]", "E = [3.0, 1.0, 1.0]")
    )
    (tmp_path / "f.toml").write_text(text)
    p = load_problem(tmp_path / "f.toml")
    assert p.grid is None and p.mesh.n_cells == 3
    r = run(p, Settings(max_iterations=2, inner_iterations=5))
    from fabrication import read_result

    data = read_result(write_result(tmp_path / "res", r))
    assert data.grid_shape == (1, 1, 1) and data.cells.shape == (3, 8)


def test_example_runs_small(tmp_path):
    import os

    env = dict(os.environ, TORCHFEM_EXAMPLE_SMALL="1", TORCHFEM_EXAMPLE_OUT=str(tmp_path))
    proc = subprocess.run(
        [sys.executable, str(ROOT / "docs/examples/material_l0_vs_l2.py")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert "L0: eps_u" in proc.stdout and "mu/r_p = 1:" in proc.stdout
    assert (tmp_path / "material_l0_vs_l2.png").stat().st_size > 10_000
    assert (tmp_path / "material_tradeoff.png").exists()


def test_figure_problem_rejects_heights_that_fall_apart():
    # at 16 cells the arms separate from the torso: a clear error instead of PARDISO's
    # under-constrained message from the first solve
    with pytest.raises(TorchFEMError, match="2 separate pieces.*at least 18"):
        figure_problem(16)
    with pytest.raises(TorchFEMError, match="empty"):
        figure_problem(8)
    assert figure_problem(18).mesh.n_cells > 0
