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
from helpers import run_example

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
)
from torchfem import Grid, Mesh
from torchfem.errors import TorchFEMError

ROOT = Path(__file__).resolve().parents[2]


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
    p = _two_case_cantilever((3, 2, 2), mesh)  # 12 cells, observed also at x = 1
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


def _two_case_cantilever(shape=(6, 3, 3), mesh=None):
    """A cantilever (by default a grid of unit cells; ``mesh``: a mesh of ``shape[0]`` unit cells
    along x) with two load cases (one also observed at mid-length) and a linearly varying
    synthetic ground truth."""
    mesh = Grid(shape, cell_size=1.0) if mesh is None else mesh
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

    from designs.material.admm import projected_norm

    b = Bounds(np.zeros(3), np.ones(3))
    # interior: the gradient itself; at a bound with the gradient pushing out: 0
    assert projected_norm(np.array([0.5, 0.0, 1.0]), np.array([0.2, 0.3, -0.4]), b) == 0.2
    assert projected_norm(np.array([0.5, 0.0, 1.0]), np.array([0.0, -0.3, 0.0]), b) == 0.3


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


# What the bar runs reach, and the bounds the tests hold (Li & Zheng's Table 1 has ε_u 2.48 %,
# 0.61 %, 0.53 %). ADMM's hard threshold amplifies round-off (summation order, a 1e-13 relative
# change of the targets) into other region splits, so each bound is about 1.3-2x the largest of
# six such perturbed runs (min-max of the six in the comments, docs/material.md).
#: extra sets -> (ε_u, median |E − Ē|/Ē) bounds for Settings(max_iterations=10,
#: inner_iterations=10, refit_iterations=60)
REDUCED_BOUNDS = {
    0: (3e-4, 0.35),  # ε_u 2.2e-5 - 1.7e-4, median 0.25 - 0.30
    1: (1.2e-3, 0.30),  # 3.6e-4 - 8.0e-4, 0.16 - 0.23
    2: (2.5e-3, 0.25),  # 1.2e-3 - 1.6e-3, 0.19 - 0.19
}
#: extra sets -> (ε_u, median, max error over the 448 cells off the last four cross-sections,
#: regions) bounds for Settings() (the defaults, converged)
FULL_BOUNDS = {
    0: (5e-5, 0.25, None, 22),  # ε_u 2.4e-5 - 2.9e-5, median 0.21 - 0.21, 16 - 18 regions
    1: (6e-4, 0.09, 0.27, 23),  # 3.2e-4 - 3.7e-4, 0.057 - 0.070, 0.20 - 0.22, 17 - 19
    2: (4e-3, 0.06, 0.26, 24),  # 7.5e-4 - 3.0e-3, 0.028 - 0.043, 0.17 - 0.21, 18 - 20
}


def _independent_eps_u(result) -> float:
    """ε_u of the result's moduli through the core's torch path (SuperLU), not the direct path
    the optimizer used."""
    ref = Fidelity(result.problem, backend="splu")
    u = ref.displacements(result.E / result.problem.e_ref)
    return max(displacement_errors(ref.observed(u), ref.targets))


@pytest.mark.parametrize("extra", [0, 1, 2])
def test_bar_with_reduced_iterations(extra):
    r = run(
        bar_problem(extra),
        Settings(max_iterations=10, inner_iterations=10, refit_iterations=60, progress=False),
    )
    eps_u, median = REDUCED_BOUNDS[extra]
    assert r.eps_u_max <= eps_u
    assert _independent_eps_u(r) == pytest.approx(r.eps_u_max, rel=1e-6)
    rel = ((r.E - r.problem.E_true).abs() / r.problem.E_true).numpy()
    assert np.median(rel) <= median
    assert r.eps_E == pytest.approx(rel.max(), rel=1e-12)
    assert r.iterations == 10 and not r.converged


@pytest.mark.slow
@pytest.mark.parametrize("extra", [0, 1, 2])
def test_bar_full_settings(extra):
    r = run(bar_problem(extra), Settings(progress=False))
    eps_u, median, observed, n_regions = FULL_BOUNDS[extra]
    assert r.converged and r.iterations <= 12
    assert r.eps_u_max <= eps_u
    assert _independent_eps_u(r) == pytest.approx(r.eps_u_max, rel=1e-6)
    rel = ((r.E - r.problem.E_true).abs() / r.problem.E_true).numpy()
    assert np.median(rel) <= median
    if observed is not None:  # the cells the extra sets observe, at the paper's ε_E level
        assert rel[: 28 * 16].max() <= observed
    assert r.n_regions <= n_regions
    # the refit makes E piecewise constant: one value per region
    labels = r.quantization.labels
    E = r.E.numpy()
    assert all(np.ptp(E[labels == k]) <= 1e-12 * E.max() for k in range(r.n_regions))


def test_l0_gives_fewer_regions_than_l2_on_three_materials():
    p0 = figure_problem(20, mu=1e-6, r_p=1e-5, weights="sum")
    p2 = figure_problem(20, regularization="l2", mu=1e-6, weights="sum")
    r0 = run(p0, Settings(max_iterations=8, inner_iterations=10, refit_iterations=30))
    r2 = run(p2, Settings(l2_iterations=80))
    # reached: L0 2 regions (2 values), L2 75 regions (38 values); ε_u 0.11 % and 0.10 %
    assert r0.n_regions <= 4 and r0.quantization.n_values <= 4
    assert r2.n_regions >= 40 and r2.quantization.n_values >= 20
    assert r0.eps_u_max < 3e-3 and r2.eps_u_max < 3e-3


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
    with pytest.raises(TorchFEMError, match="weights = 'total': Input should be 'mean' or 'sum'"):
        bar_problem(0, weights="total")


def test_merge_small_regions_joins_the_closest_neighbour():
    from designs.material.admm import merge_small_regions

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
    """The CLI run equals the same run in this process (same numbers in the report and in
    result.npz), its snapped ε_u is that of an independent solve with the snapped moduli, and
    material.vtu holds the moduli and displacements of result.npz."""
    import meshio

    from fabrication import read_result

    out = tmp_path / "bar"
    args = ["--max-iterations", "2", "--inner-iterations", "5", "--palette", "5e6,2e7,6e7"]
    proc = _cli("--problem", "bar", *args, "--out", str(out), "--json", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    settings = Settings(max_iterations=2, inner_iterations=5, palette=(5e6, 2e7, 6e7))
    here = run(bar_problem(), settings.replace(progress=False))
    for key in ("eps_u", "eps_E", "n_regions", "n_values", "iterations", "evaluations"):
        assert report[key] == pytest.approx(here.summary()[key], rel=1e-9), key
    assert report["factorizations"] > 0 and report["cg_iterations"] == 0  # 2.4k dofs: no reuse
    data = read_result(out)
    assert data.design == "material" and data.grid_shape == (32, 4, 4)
    E = data.arrays["youngs_modulus"]
    np.testing.assert_allclose(E, here.E.numpy(), rtol=1e-9)
    assert data.anchors[0].all() and data.anchors[-1].all() and not data.anchors[10].any()
    # the snapped design, solved again through the core's torch path (SuperLU)
    snapped = data.arrays["youngs_modulus_snapped"]
    assert set(np.unique(snapped)) <= {5e6, 2e7, 6e7}
    ref = Fidelity(bar_problem(), backend="splu")
    u = ref.displacements(torch.as_tensor(snapped) / 1e7)
    assert report["eps_u_snapped"] == pytest.approx(
        max(displacement_errors(ref.observed(u), ref.targets)), rel=1e-8
    )
    vtu = meshio.read(out / "material.vtu")
    np.testing.assert_allclose(vtu.cell_data["E"][0], E, rtol=1e-12)
    np.testing.assert_allclose(vtu.point_data["u_0"], data.arrays["displacement"][0], rtol=1e-12)
    assert report["files"]["material.vtu"] == str(out / "material.vtu")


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
    """One closed STL per region, each enclosing exactly its cells (unit cubes here)."""
    import trimesh

    p = tiny_problem()
    settings = Settings(max_iterations=2, inner_iterations=5, stl=True, progress=False)
    r = run(p, settings, out=tmp_path / "r")
    stls = sorted((tmp_path / "r").glob("region_*.stl"))
    assert len(stls) == r.n_regions
    counts = np.bincount(r.quantization.labels)
    for k in range(r.n_regions):
        part = trimesh.load(tmp_path / "r" / f"region_{k}.stl")
        assert part.is_watertight
        assert part.volume == pytest.approx(counts[k], rel=1e-9)  # length unit "model"
    assert {f"region_{k}.stl" for k in range(r.n_regions)} <= set(r.files)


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
    r = run(p, Settings(max_iterations=2, inner_iterations=5, progress=False), out=tmp_path / "res")
    from fabrication import read_result

    data = read_result(tmp_path / "res")
    assert data.grid_shape == (1, 1, 1) and data.cells.shape == (3, 8)
    np.testing.assert_array_equal(data.cells, p.mesh.cells.numpy())
    np.testing.assert_array_equal(data.arrays["youngs_modulus"], r.E.numpy())


def test_example_runs_small(tmp_path):
    proc = run_example("plot_material_l0_vs_l2.py", tmp_path)
    import re

    from matplotlib.image import imread

    runs = {
        name: (float(eps) / 100, int(regions), int(values))
        for name, eps, regions, values in re.findall(
            r"(L[02]): eps_u = ([\d.]+)%, .*regions = (\d+), distinct values = (\d+)", proc.stdout
        )
    }
    # reached in the small setting (4 ADMM iterations, 20 cells high): L0 14.5 %, 19 regions,
    # 18 values; L2 8.2 %, 149 regions, 72 values
    assert runs["L0"][0] <= 0.2 and runs["L2"][0] <= 0.12
    assert runs["L0"][1] * 4 < runs["L2"][1] and runs["L0"][2] * 2 < runs["L2"][2]
    trade = dict(re.findall(r"mu/r_p = ([\d.]+): (\d+) regions", proc.stdout))
    assert int(trade["1"]) * 2 < int(trade["0.01"])  # a larger ratio ties more neighbours
    for name, shape in (
        ("material_l0_vs_l2.png", (550, 1100)),
        ("material_tradeoff.png", (385, 550)),
    ):
        image = imread(tmp_path / name)
        assert image.shape[:2] == shape  # figsize x dpi 110
        assert image[..., :3].std() > 0.1  # drawn, not blank


def test_figure_problem_rejects_heights_that_fall_apart():
    # at 16 cells the arms separate from the torso: a clear error instead of PARDISO's
    # under-constrained message from the first solve
    with pytest.raises(TorchFEMError, match="2 separate pieces.*at least 18"):
        figure_problem(16)
    with pytest.raises(TorchFEMError, match="empty"):
        figure_problem(8)
    assert figure_problem(18).mesh.n_cells > 0


# ---------------------------------------------------------------------------- the contract
@pytest.mark.parametrize(
    "edit, message",
    [
        ('mu = "big"', "regularization.mu = 'big': Input should be a valid number"),
        ("mu = nan", "regularization.mu = nan: Input should be a finite number"),
        ("nu = 0.5", "material.nu = 0.5: Input should be less than 0.5"),
        ("E_mx = 1.0", "unknown key 'material.E_mx'; valid keys: nu, E_min, E_max, E_ref, E_init"),
        ('type = "l1"', "regularization.type = 'l1': Input should be 'l0' or 'l2'"),
        ("force = [0.0, -1.0]", "load_cases[0].force = [0.0, -1.0]: List should have at least 3"),
    ],
)
def test_toml_keys_are_checked_by_the_validation_layer(tmp_path, edit, message):
    """Every key of the problem file is checked for type and range, and an unknown key names the
    valid ones; the message starts with the file."""
    text = TOML.format(force_vertices="{ box = [[4, 0, 0], [4, 1, 1]] }")
    key = edit.split(" = ")[0]
    lines = text.splitlines()
    hits = [i for i, line in enumerate(lines) if line.startswith(key + " =")]
    if hits:
        lines[hits[0]] = edit
    else:  # a key the file does not have: add it to [material]
        lines.insert(lines.index("[material]") + 1, edit)
    path = tmp_path / "bad.toml"
    path.write_text("\n".join(lines))
    with pytest.raises(TorchFEMError) as info:
        load_problem(path)
    assert str(info.value).startswith(f"{path}: ")
    assert message in str(info.value)


def test_problem_and_settings_fields_are_typed():
    with pytest.raises(TorchFEMError, match="mu = -1.0: Input should be greater than or equal"):
        tiny_problem(mu=-1.0)
    with pytest.raises(TorchFEMError, match="E_ref = 0.0: Input should be greater than 0"):
        tiny_problem(E_ref=0.0)
    with pytest.raises(TorchFEMError, match="inner_iterations = 0: Input should be greater"):
        Settings(inner_iterations=0)
    with pytest.raises(TorchFEMError, match="palette\\[1\\] = -5.0: Input should be greater"):
        Settings(palette=(1e6, -5.0))
    with pytest.raises(TorchFEMError, match="backend = 'fast': choose one of default"):
        Settings(backend="fast")
    assert Settings(palette=[1e6, 2e6]).palette == (1e6, 2e6)
    # replace() checks again; the problem's arrays survive it unchanged
    p = tiny_problem()
    q = p.replace(mu=1e-3)
    assert q.mu == 1e-3 and q.load_cases[0].targets is p.load_cases[0].targets
    with pytest.raises(TorchFEMError, match="regularization = 'l3'"):
        p.replace(regularization="l3")


def test_builtin_problems():
    from designs.material import BUILTINS, builtin

    assert BUILTINS == ("bar", "figure")
    assert builtin("bar", extra_sets=2).name == "bar (+2 extra sets)"
    assert builtin("figure", height=20).mesh.n_cells == figure_problem(20).mesh.n_cells
    with pytest.raises(TorchFEMError, match="height applies to the figure"):
        builtin("bar", height=20)
    with pytest.raises(TorchFEMError, match="extra_sets must be 0, 1 or 2, got 3"):
        builtin("figure", height=20, extra_sets=3)
    with pytest.raises(TorchFEMError, match="figure height must be 18..160 cells, got 100000"):
        builtin("figure", height=100_000)


def test_direct_stiffness_is_the_core_assembly():
    """The direct path's K(x) (upper triangle, from the core's scale map) equals the core's
    assembly Σ_e x_e K_e on every free dof, on a Grid and on a mesh with distinct cells."""
    pytest.importorskip("pypardiso")
    from designs.material.direct import StiffnessMap

    for mesh in (Grid((3, 2, 2)), Mesh(Grid((3, 2, 2)).nodes ** 1.2, Grid((3, 2, 2)).cells)):
        p = Problem(
            mesh=mesh,
            fixed=mesh.select_nodes(lambda x: x[:, 0] < 1e-9),
            load_cases=(LoadCase([5], [[0.0, 0.0, -1.0]], [5], [[0.0, 0.0, -1.0]]),),
            E_min=0.1,
            E_max=10.0,
        )
        fid = Fidelity(p)
        x = np.random.default_rng(0).uniform(0.5, 2.0, mesh.n_cells)
        A = StiffnessMap(fid.model).matrix(x).toarray()
        K = A + A.T - np.diag(np.diag(A))
        Ke = fid.model.element_stiffness(torch.as_tensor(x)).numpy()
        asm = fid.model.assembler
        ref = asm.pattern.scipy(asm.values(torch.as_tensor(Ke))).toarray()
        np.testing.assert_allclose(K, ref, rtol=1e-13, atol=1e-13 * np.abs(ref).max())
        assert np.allclose(np.triu(A), A)  # upper triangle only


def _interrupt_at(iteration, problem):
    """A callback that raises in ``iteration``, before its checkpoint: as if the process died
    during it."""

    class Stop(Exception):
        pass

    def callback(it, E, info):
        assert E.shape == (problem.mesh.n_cells,) and float(E.min()) >= problem.E_min  # Pa
        if it == iteration:
            raise Stop

    return callback, Stop


def test_l0_resume_continues_bit_for_bit(tmp_path):
    """An ADMM run stopped in iteration 4 resumes from the checkpoint of iteration 3 and ends
    with the moduli, history and evaluation count of an uninterrupted run (one factorization
    more: the first point after the restart is not in the cache)."""
    p = bar_problem(1)
    settings = Settings(max_iterations=6, inner_iterations=5, progress=False, vtu=False)
    straight = run(p, settings, out=tmp_path / "straight")
    callback, Stop = _interrupt_at(4, p)
    with pytest.raises(Stop):
        run(p, settings, out=tmp_path / "killed", callback=callback)
    resumed = run(p, settings, out=tmp_path / "killed", resume=True)
    assert resumed.resumed_from == 3 and resumed.iterations == straight.iterations == 6
    np.testing.assert_array_equal(resumed.E.numpy(), straight.E.numpy())
    assert resumed.history == straight.history
    assert resumed.evaluations == straight.evaluations
    assert resumed.factorizations == straight.factorizations + 1
    saved = json.loads((tmp_path / "killed" / "result.json").read_text())
    assert saved["settings"]["resumed_from"] == 3
    # a larger iteration cap may continue a finished run; other settings may not
    more = run(p, settings.replace(max_iterations=7), out=tmp_path / "killed", resume=True)
    assert more.resumed_from == 6 and more.iterations == 7
    with pytest.raises(TorchFEMError, match="different problem or settings"):
        run(p, settings.replace(inner_iterations=6), out=tmp_path / "killed", resume=True)
    with pytest.raises(TorchFEMError, match="no checkpoint to resume"):
        run(p, settings, out=tmp_path / "empty", resume=True)


def test_l2_resume_reaches_the_same_minimizer(tmp_path):
    """L2 is one L-BFGS-B run; a resumed run restarts it from the saved iterate (its curvature
    memory is not saved), so it takes its own path, and converges to the same minimizer."""
    p = tiny_problem(regularization="l2", mu=1e-4)
    settings = Settings(l2_iterations=200, progress=False, vtu=False, checkpoint_every=1)
    straight = run(p, settings)
    assert straight.converged
    callback, Stop = _interrupt_at(3, p)
    with pytest.raises(Stop):
        run(p, settings, out=tmp_path / "k", callback=callback)
    resumed = run(p, settings, out=tmp_path / "k", resume=True)
    assert resumed.resumed_from == 2 and resumed.converged
    np.testing.assert_allclose(resumed.E.numpy(), straight.E.numpy(), rtol=1e-5)
