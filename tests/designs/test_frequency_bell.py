"""Offset-surface frequency design of bells (Musialski et al. 2016, §5.1, §6.1)."""

import pytest
import torch
import trimesh

from designs.frequency.bell import BellProblem, bell_surface, build_bell, rim_amplitudes, run_bell
from torchfem.errors import TorchFEMError

SMALL = dict(n_around=12, n_profile=5, n_harmonics=8, extra_modes=2)


pytestmark = pytest.mark.usefixtures("one_thread")


def test_bell_solid_is_the_shell_between_the_surfaces():
    """The wedge solid's volume equals the volume of the closed shell surface (outer, inner
    and the mouth's rim) by trimesh's divergence-theorem integral; the outer surface is
    consistently oriented outwards; the inner one is the outer offset by the wall along −ν."""
    V, F = bell_surface(n_around=12, n_profile=5)
    outer = trimesh.Trimesh(V, F, process=False)
    assert outer.is_winding_consistent and len(outer.faces) == 12 + 2 * 12 * 5
    bell = build_bell(BellProblem(**SMALL))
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
    p = BellProblem(**SMALL)
    bell = build_bell(p)
    f = bell.modes(torch.zeros(bell.n_params), 4).frequencies
    assert abs(float(f[1] - f[0])) < 1e-8 * float(f[0])
    assert abs(float(f[3] - f[2])) < 1e-8 * float(f[2])
    from designs.frequency.problem import FrequencyProperties

    props = FrequencyProperties(bell, 4, "all", p.lock, 2)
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
    """Two tones, each a locked pair: means within 0.5 % of the targets, splits below 0.1 %."""
    base = build_bell(BellProblem(**SMALL)).modes(torch.zeros(8), 4).frequencies.numpy()
    f1, f2 = 0.96 * base[0], 1.04 * base[2]
    p = BellProblem(targets=(f1, f1, f2, f2), max_evals=40, **SMALL)
    r = run_bell(p)
    assert r.optimizer.converged, r.optimizer.reason
    f = r.achieved
    assert abs(f[:2].mean() - f1) / f1 < 5e-3 and abs(f[2:].mean() - f2) / f2 < 5e-3
    assert abs(f[1] - f[0]) / f1 < 1e-3 and abs(f[3] - f[2]) / f2 < 1e-3
    assert r.thickness.min() > p.bounds[0] and r.thickness.max() < p.bounds[1]
    with torch.no_grad():
        amp = rim_amplitudes(r.bar, r.bar.modes(r.alpha, 4))
    assert amp.shape == (4,) and amp.max() > 0


def test_bell_errors():
    with pytest.raises(TorchFEMError, match="equal targets"):
        BellProblem(targets=(1000.0, 1100.0, 3000.0, 3000.0))
    with pytest.raises(TorchFEMError, match="n_around"):
        bell_surface(n_around=4)
    with pytest.raises(TorchFEMError, match="inside the bounds"):
        build_bell(BellProblem(wall=0.02, **SMALL))
    # two counted members of a degenerate pair with different targets cannot be reached: only
    # the pair's mean is differentiable, and the round bell keeps its pairs
    with pytest.raises(TorchFEMError, match="degenerate pair .*--lock 0,1"):
        run_bell(BellProblem(targets=(1000.0, 1100.0), lock=(), **SMALL))


def test_cut_pair_is_dropped_without_warning():
    """Asking for 3 modes of the bell cuts its second pair (modes 2, 3): the core eigen-solve
    warns (ClusterCutWarning); the bell's modes, which handle pairs themselves, silently drop the
    cut member and return whole pairs only."""
    import warnings

    from torchfem.linalg.eigen import ClusterCutWarning, eigsh

    bell = build_bell(BellProblem(**SMALL))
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
