"""Offset-surface frequency design of bells (Musialski et al. 2016, §5.1, §6.1)."""

import numpy as np
import pytest
import torch
import trimesh

from designs.frequency import (
    Problem,
    Settings,
    bell_surface,
    build_model,
    frequency_properties,
    rim_amplitudes,
    run,
)
from torchfem.errors import TorchFEMError

SMALL = dict(shape="bell", n_around=12, n_profile=5, n_harmonics=8)
SPARE = Settings(extra_modes=2, progress=False)


def test_bell_defaults_are_bronze_and_two_locked_pairs():
    """shape="bell" switches the None fields to the bell's defaults (plates keep aluminium)."""
    p = Problem(shape="bell").resolved()
    assert (p.E, p.nu, p.density) == (105e9, 0.34, 8600.0)
    assert p.targets == [1174.66, 1174.66, 2959.96, 2959.96] and p.lock == [(0, 1), (2, 3)]
    assert (p.thickness, p.bounds, p.modes) == (0.003, [0.001, 0.008], "all")
    bar = Problem(E=70e9).replace(shape="fish").resolved()
    assert (bar.E, bar.density, bar.modes, bar.lock) == (70e9, 2700.0, "all", [])
    assert Settings().spare_modes(p) == 4 and Settings().spare_modes(bar) == 8


def test_bell_solid_is_the_shell_between_the_surfaces():
    """The wedge solid's volume equals the volume of the closed shell surface (outer, inner
    and the mouth's rim) by trimesh's divergence-theorem integral; the outer surface is
    consistently oriented outwards; the inner one is the outer offset by the wall along −ν."""
    V, F = bell_surface(n_around=12, n_profile=5)
    outer = trimesh.Trimesh(V, F, process=False)
    assert outer.is_winding_consistent and len(outer.faces) == 12 + 2 * 12 * 5
    bell = build_model(Problem(**SMALL))
    a = 2e-4 * torch.randn(bell.n_params)
    Vs, Fs = bell.surface(a)
    shell = trimesh.Trimesh(Vs, Fs, process=False)
    assert shell.is_watertight and shell.volume > 0
    assert float(bell.volume(a)) == pytest.approx(shell.volume, rel=1e-12)
    gap = (bell.points_t - bell.inner(a)).norm(dim=1)
    torch.testing.assert_close(gap, bell.thickness(a))


def test_axisymmetric_bell_has_exact_pairs_and_mean_gradient():
    """An n-fold symmetric triangulation gives degenerate pairs (wavenumber 2 and 3); the
    gradient of a pair's mean (the locked tone) matches central differences, and it vanishes
    for a non-axisymmetric harmonic (first-order perturbation: the trace of a cos kθ wall change
    over a pair is zero), so the optimizer's steps keep the pairs together."""
    p = Problem(**SMALL)
    bell = build_model(p)
    f = bell.modes(torch.zeros(bell.n_params), 4).frequencies
    assert abs(float(f[1] - f[0])) < 1e-8 * float(f[0])
    assert abs(float(f[3] - f[2])) < 1e-8 * float(f[2])
    props = frequency_properties(p, SPARE, bell)
    a = torch.zeros(bell.n_params, requires_grad=True)
    phi = props(a)
    (g,) = torch.autograd.grad(phi[0], a)
    eps = 1e-6
    for j in (0, 1, 3):  # harmonics 0 and 3 are axisymmetric, 1 is not
        e = torch.zeros(bell.n_params)
        e[j] = eps
        fd = (props(e)[0] - props(-e)[0]) / (2 * eps)
        assert float(g[j]) == pytest.approx(float(fd), rel=1e-5, abs=1e-6 * float(g.abs().max()))
    assert float(g[1].abs()) < 1e-8 * float(g[0].abs())


def test_bell_tuned_to_two_locked_pairs():
    """Two tones, each a locked pair: means and splits within the tolerance (0.1 %), the wall
    inside its bounds, in 5 evaluations (2 full + 3 subspace; 8 allowed). The bell stays round:
    a pair's strike energy a₁² + a₂² is the same at any angle of the lip and in any basis of
    the pair (the result's own amplitudes come from another eigen-solve)."""
    base = build_model(Problem(**SMALL)).modes(torch.zeros(8), 4).frequencies.numpy()
    f1, f2 = 0.96 * base[0], 1.04 * base[2]
    s = Settings(max_evals=40, extra_modes=2, progress=False)
    r = run(Problem(targets=[f1, f1, f2, f2], **SMALL), s)
    assert r.optimizer.converged, r.optimizer.reason
    f = r.achieved
    assert abs(f[:2].mean() - f1) / f1 <= s.tol and abs(f[2:].mean() - f2) / f2 <= s.tol
    assert abs(f[1] - f[0]) / f1 <= s.tol and abs(f[3] - f[2]) / f2 <= s.tol
    lo, hi = r.problem.bounds
    assert r.thickness.min() > lo and r.thickness.max() < hi
    assert r.optimizer.n_full + r.optimizer.n_sub <= 8
    with torch.no_grad():
        modes = r.model.modes(r.alpha, 4)
    energy = [r.amplitudes[:2] ** 2, r.amplitudes[2:4] ** 2]
    for angle in (0.0, 0.3, 1.1):
        amp = rim_amplitudes(r.model, modes, angle)
        np.testing.assert_allclose(amp[:2] @ amp[:2], energy[0].sum(), rtol=1e-8)
        np.testing.assert_allclose(amp[2:] @ amp[2:], energy[1].sum(), rtol=1e-8)


def test_bell_errors():
    with pytest.raises(TorchFEMError, match="equal targets"):
        Problem(shape="bell", targets=[1000.0, 1100.0, 3000.0, 3000.0], lock=[[0, 1], [2, 3]])
    with pytest.raises(TorchFEMError, match="n_around"):
        bell_surface(n_around=4)
    with pytest.raises(TorchFEMError, match="strictly inside the bounds"):
        Problem(thickness=0.02, **SMALL)
    with pytest.raises(TorchFEMError, match="wall thickness"):
        Problem(param="cage", **SMALL)
    # two counted members of a degenerate pair with different targets cannot be reached: only
    # the pair's mean is differentiable, and the round bell keeps its pairs
    with pytest.raises(TorchFEMError, match="degenerate pair .*--lock 0,1"):
        run(Problem(targets=[1000.0, 1100.0], **SMALL), SPARE)


def test_cut_pair_is_dropped_without_warning():
    """Asking for 3 modes of the bell cuts its second pair (modes 2, 3): the core eigen-solve
    warns (ClusterCutWarning); the bell's modes, which handle pairs themselves, silently drop the
    cut member and return whole pairs only."""
    import warnings

    from torchfem.linalg import ClusterCutWarning, eigsh

    bell = build_model(Problem(**SMALL))
    a = torch.zeros(bell.n_params)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = bell.modes(a, 3)
    assert len(m.frequencies) == 2
    assert abs(float(m.frequencies[1] - m.frequencies[0])) < 1e-8 * float(m.frequencies[0])
    K, M = (v.detach() for v in bell.matrices(a))
    pattern = bell.assembler.pattern
    sigma = -1e-5 * float((pattern.diagonal(K) / pattern.diagonal(M)).max())
    with pytest.warns(ClusterCutWarning, match="continues beyond"):
        eigsh(pattern, K, M, 9, sigma=sigma, backend="splu")
    pairs = eigsh(pattern, K, M, 9, sigma=sigma, backend="splu", cut_cluster="drop")
    assert pairs.cut == (8,) and len(pairs.eigenvalues) == 8  # the 6 rigid modes, one pair
