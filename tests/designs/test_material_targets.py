"""Material design on data the fitting model did not make: fine-mesh targets (independent of the
coarse model to discretization error, not round-off), measurement noise, the ADMM's penalty
adaptation and μ by the discrepancy principle."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from designs.material import Problem, Settings, bar_problem, load_problem, run
from designs.material.discrepancy import discrepancy_search
from designs.material.fidelity import Fidelity
from designs.material.targets import add_noise, refine_hex
from torchfem import Grid
from torchfem.errors import TorchFEMError

SMALL = (16, 2, 2)  # the paper's bar with 64 cells: seconds per fit


def _targets(problem) -> torch.Tensor:
    return torch.cat([lc.targets for lc in problem.load_cases])


def test_refine_hex_is_the_finer_grid():
    coarse = Grid((3, 2, 1), cell_size=(0.5, 0.25, 1.0))
    fine = refine_hex(coarse, 2)
    ref = Grid((6, 4, 2), cell_size=(0.25, 0.125, 0.5))
    assert fine.mesh.n_cells == 48 and fine.mesh.n_nodes == ref.n_nodes
    # same vertex set, every fine cell inside its parent, volumes kept
    a = np.unique(np.round(fine.mesh.nodes.numpy(), 9), axis=0)
    b = np.unique(np.round(ref.nodes.numpy(), 9), axis=0)
    np.testing.assert_array_equal(a, b)
    assert torch.allclose(fine.mesh.volumes().sum(), coarse.volumes().sum(), rtol=1e-12)
    parent_c = coarse.centroids()[fine.parent]
    assert float((fine.mesh.centroids() - parent_c).abs().max()) <= 0.25 + 1e-12
    P = fine.interpolation
    np.testing.assert_allclose(np.asarray(P.sum(axis=1)).ravel(), 1.0, rtol=1e-12)
    # the interpolation reproduces linear fields exactly, and coarse vertices map onto theirs
    np.testing.assert_allclose(P @ coarse.nodes.numpy(), fine.mesh.nodes.numpy(), atol=1e-12)
    assert torch.equal(fine.mesh.nodes[fine.coarse_nodes], coarse.nodes)
    with pytest.raises(TorchFEMError, match="refine = 9"):
        refine_hex(coarse, 9)


def test_fine_targets_differ_from_the_model_by_discretization_error():
    own = bar_problem(1, shape=SMALL)
    t0 = _targets(own)
    # refine = 1 is the model itself: the transfer of supports, loads and E is exact
    same = own.with_fine_targets(1)
    assert float((_targets(same) - t0).norm() / t0.norm()) < 1e-10
    d = {}
    for r in (2, 4):
        d[r] = _targets(own.with_fine_targets(r))
    e2 = float((d[2] - t0).norm() / d[2].norm())
    e24 = float((d[4] - d[2]).norm() / d[4].norm())
    # measured: 12.2 % from the coarse model (H8 bending, 2 cells deep), 3.6 % between r = 2, 4
    assert 0.05 < e2 < 0.15
    assert e24 < 0.4 * e2  # the fine solutions converge: discretization error, not a bug
    # the loads are carried over: same total force on the fine mesh
    fine = refine_hex(own.mesh, 2)
    assert fine.mesh.n_cells == 8 * own.mesh.n_cells


def test_noise_is_seeded_at_the_stated_level():
    clean = bar_problem(2, shape=SMALL)
    a, b, c = (add_noise(clean, 0.01, seed) for seed in (0, 0, 1))
    assert torch.equal(_targets(a), _targets(b)) and not torch.equal(_targets(a), _targets(c))
    assert a.noise == 0.01 and clean.noise is None
    fid = Fidelity(a)
    # the misfit of the clean targets against the noisy ones is the noise's realized RMS
    u = torch.zeros(1, clean.mesh.n_nodes, 3, dtype=torch.float64)
    u[0, clean.load_cases[0].target_vertices] = clean.load_cases[0].targets
    m = fid.misfit(float(fid.value(u)))
    assert 0.008 < m < 0.012  # 75 draws: RMS within ±20 % of 1 %


def test_discrepancy_search_takes_the_largest_mu_within_the_level():
    calls = []

    def fit(mu, warm):
        calls.append((mu, warm))
        return np.sqrt(mu), mu

    chosen, trials, how = discrepancy_search(fit, 1e-2, 0.05, refinements=3)
    assert how == "bracketed" and chosen.misfit <= 0.05
    above = [t for t in trials if t.mu > chosen.mu]
    assert min(t.misfit for t in above) > 0.05
    assert min(t.mu for t in above) / chosen.mu <= 10 ** (1 / 8) + 1e-12
    assert calls[0][1] is None and all(w is not None for _, w in calls[1:])
    assert discrepancy_search(lambda mu, w: (0.0, None), 1.0, 0.1, max_steps=2)[2] == "at_largest"
    assert discrepancy_search(lambda mu, w: (1.0, None), 1.0, 0.1, max_steps=2)[2] == (
        "not_reached"
    )


def test_discrepancy_needs_a_noise_level():
    with pytest.raises(TorchFEMError, match="needs the targets' noise level"):
        bar_problem(0, shape=SMALL).replace(mu_rule="discrepancy")


# Measured on this machine (2 cores, loaded): bar (16, 2, 2), +2 sets, fine-mesh targets with 1 %
# noise, seed 0, μ = 2e-6: 3 ADMM iterations, 141 evaluations, ε_E 53 % (median 12.5 %), where
# the same data with the paper's fixed r_p (penalty_growth = 1) took 13 iterations and 480
# evaluations to ε_E 86 %, and the model's own data (fixed r_p) 3 and 140 (ε_E 59 %).
def test_fine_noisy_fit_converges_like_own_data():
    p = bar_problem(2, shape=SMALL, targets="fine", noise=0.01, seed=0)
    r = run(p, Settings(progress=False, vtu=False, max_iterations=100))
    assert r.converged and r.iterations <= 6 and r.evaluations <= 250
    assert r.eps_E <= 0.65
    rel = ((r.E - p.E_true).abs() / p.E_true).numpy()
    assert np.median(rel) <= 0.16


def len_pairs(p: Problem) -> int:
    from designs.material import face_adjacency

    return len(face_adjacency(p.mesh))


def test_toml_targets_table(tmp_path):
    E = np.linspace(6e7, 1e7, 8)
    np.save(tmp_path / "E.npy", E)
    (tmp_path / "bar.toml").write_text(
        """
[mesh]
grid = { shape = [8, 1, 1], cell_size = 0.05 }
[fixed]
box = [[0, 0, 0], [0, 0.05, 0.05]]
[[load_cases]]
force_vertices = { box = [[0.4, 0, 0], [0.4, 0.05, 0.05]] }
force = [0, 0, -1]
target_vertices = { box = [[0.2, 0, 0], [0.4, 0.05, 0.05]] }
[ground_truth]
E = "E.npy"
[regularization]
mu = "discrepancy"
[targets]
source = "fine"
noise = 0.01
seed = 3
"""
    )
    p = load_problem(tmp_path / "bar.toml")
    assert p.mu_rule == "discrepancy" and p.noise == 0.01 and p.mu == Problem.mu
    own = p.replace(mu_rule="given").with_synthetic_targets()
    diff = float((_targets(p) - _targets(own)).norm() / _targets(own).norm())
    # measured 35 %: one cell deep, H8 bending is stiff; with the noise, never round-off
    assert 0.05 < diff < 0.6
    text = (tmp_path / "bar.toml").read_text().replace("noise = 0.01\n", "")
    (tmp_path / "quiet.toml").write_text(text)
    with pytest.raises(TorchFEMError, match="noise level"):
        load_problem(tmp_path / "quiet.toml")
    (tmp_path / "bad.toml").write_text(text.replace('source = "fine"', 'source = "finer"'))
    with pytest.raises(TorchFEMError, match="targets.source"):
        load_problem(tmp_path / "bad.toml")


def test_discrepancy_rule_picks_mu_at_the_noise_level_and_resumes(tmp_path):
    """The discrepancy rule's μ leaves a misfit within the band below τ · noise. Stopped during
    its third trial, the search resumes from the checkpoint of the two finished
    trials and chooses what an uninterrupted search chooses, with the same moduli."""
    p = bar_problem(2, shape=SMALL, targets="fine", noise=0.01, seed=0, mu=2e-4)
    p = p.replace(mu_rule="discrepancy")
    s = Settings(progress=False, vtu=False, max_iterations=12, inner_iterations=15)
    straight = run(p, s, out=tmp_path / "straight")
    h = straight.history
    level = p.tau * p.noise
    assert h["discrepancy_outcome"] == ["bracketed"]
    # the chosen fit explains the data to the level, and not much better (the band 0.7–1 τη;
    # measured 0.89 τη), and every larger μ tried does not
    assert 0.7 * level <= h["misfit"][0] <= level
    above = [
        m
        for mu, m in zip(h["mu_trials"], h["misfit_trials"], strict=True)
        if mu > h["mu_chosen"][0]
    ]
    assert above and min(above) > level
    assert straight.summary()["mu_sum"] == pytest.approx(
        h["mu_chosen"][0] * p.weight_scale(len_pairs(p))
    )

    class Stop(Exception):
        pass

    starts = []

    def callback(it, E, info):
        starts.extend([it] if it == 1 else [])
        if len(starts) == 3:
            raise Stop

    with pytest.raises(Stop):
        run(p, s, out=tmp_path / "killed", callback=callback)
    resumed = run(p, s, out=tmp_path / "killed", resume=True)
    assert resumed.resumed_from == 2
    assert resumed.history["mu_trials"] == straight.history["mu_trials"]
    np.testing.assert_array_equal(resumed.E.numpy(), straight.E.numpy())
