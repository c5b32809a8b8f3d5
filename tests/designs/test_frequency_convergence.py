"""The bar converges from random starts (Musialski et al. 2016, Table 1: LM 5/5), and the
classification shortfalls that keep it off bending–longitudinal veerings are differentiated
exactly."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from designs.frequency import Problem, build_model, frequency_properties

ROOT = Path(__file__).resolve().parents[2]

#: Table 1's bar and targets (its first four vertical bending modes to 1 : 4 : 10 : 18.2) and
#: random starts, on a coarse mesh (2.5k dofs) with 16 harmonics. The tuned bars have their
#: first longitudinal mode near 8 kHz, where it veers with the fourth bending mode.
SMALL_BAR = dict(shape="bar", targets=[440.0, 1760.0, 4400.0, 8000.0], n_harmonics=16,
                 mesh_size=0.012)  # fmt: skip
STARTS = dict(max_evals=80, start="random", start_amplitude=0.001, progress=False)


#: Runs the starts in a child process with single-threaded BLAS, as the benchmark does: on a
#: loaded 2-core machine OpenBLAS's threads made ARPACK 3x slower.
_STARTS = """
import json, sys
import numpy as np, torch
torch.set_default_dtype(torch.float64)
torch.set_num_threads(1)
from designs.frequency import Problem, Settings, run
config, starts = json.loads(sys.argv[1]), json.loads(sys.argv[2])
method, seeds = sys.argv[3], json.loads(sys.argv[4])
out = []
for seed in seeds:
    p = Problem(**config)
    s = Settings(**starts, method=method, subspace=True, seed=seed)
    r = run(p, s)
    share = r.model.modes(r.alpha, 20, grad=False).vertical_share[r.counted]
    out.append(dict(
        seed=seed, converged=bool(r.optimizer.converged), reason=r.optimizer.reason,
        rel_errors=r.rel_errors.tolist(), achieved=r.achieved.tolist(),
        counted=r.counted.tolist(),
        vertical=[i for i, k in enumerate(r.kinds) if k == "vertical"][:len(p.targets)],
        share=share.tolist(), tol=s.tol, purity=p.purity,
    ))
print(json.dumps(out))
"""


@pytest.mark.slow
@pytest.mark.parametrize("method", ["lm", "qn"])
def test_every_random_start_converges(method):
    """Seven random starts per method, each to every target within the tolerance (0.1 %) with
    the first four vertical modes counted, each clearly vertical. Before the classification
    shortfalls, starts in this range stalled on a veering (the split flipping between two
    hybrids): LM seeds 17, 18 and QN 14 with the former harmonic signs, LM 13 and QN 12, 18
    with the current ones."""
    env = {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "OPENBLAS_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
    }
    args = [json.dumps(SMALL_BAR), json.dumps(STARTS), method, json.dumps(list(range(12, 19)))]
    proc = subprocess.run(
        [sys.executable, "-c", _STARTS, *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    failed = [
        (r["seed"], r["reason"], np.round(r["achieved"], 1).tolist())
        for r in json.loads(proc.stdout)
        if not (
            r["converged"]
            and np.abs(r["rel_errors"]).max() <= r["tol"] * (1 + 1e-9)
            and r["counted"] == r["vertical"]
            and min(r["share"]) >= r["purity"] - r["tol"]
        )
    ]
    assert not failed, f"{method}: starts that did not converge: {failed}"


def test_vertical_share_gradient_matches_finite_differences():
    """∂z/∂α of the z share of kinetic energy (bordered adjoint + bilinear modal energies)
    against central differences, for a clean bending mode, a torsion mode and a longitudinal
    mode of a random bar."""
    p = Problem(**{**SMALL_BAR, "n_harmonics": 6})
    bar = build_model(p)
    g = torch.Generator().manual_seed(3)
    a = ((2 * torch.rand(bar.n_params, generator=g, dtype=torch.float64) - 1) * 1e-3).detach()
    m = bar.modes(a, 14, grad=False)
    share = m.vertical_share
    longitudinal = int(np.flatnonzero(m.even & (share < 0.3))[0])
    torsion = int(np.flatnonzero(~m.even & (share > 0.5))[0])
    eps = 1e-6
    fd = np.zeros((len(share), bar.n_params))
    for q in range(bar.n_params):
        e = torch.zeros_like(a)
        e[q] = eps
        plus = bar.modes(a + e, 14, grad=False).vertical_share
        minus = bar.modes(a - e, 14, grad=False).vertical_share
        fd[:, q] = (plus - minus) / (2 * eps)
    for j in (0, torsion, longitudinal):
        x = a.clone().requires_grad_(True)
        z = bar.vertical_share_with_grad(x, m, j)
        assert float(z.detach()) == pytest.approx(share[j], rel=1e-12)
        (grad,) = torch.autograd.grad(z, x)
        ref = torch.as_tensor(fd[j])
        torch.testing.assert_close(grad, ref, rtol=1e-4, atol=1e-6 * float(ref.abs().max()))


def test_shortfalls_are_zero_on_a_clean_spectrum_and_positive_on_a_hybrid():
    """φ holds the k frequencies and k shortfalls (targets 0, scale 1). A uniform bar's
    spectrum is clean (all 0); a counted mode below the purity contributes purity − z with the
    gradient of −z, an even mode between counted ones above 1 − purity contributes z − (1 −
    purity)."""
    p = Problem(**{**SMALL_BAR, "n_harmonics": 6})
    props = frequency_properties(p)
    t, s = props.targets_and_scales(p.targets)
    torch.testing.assert_close(t[4:], torch.zeros(4, dtype=torch.float64))
    torch.testing.assert_close(s[4:], torch.ones(4, dtype=torch.float64))
    zero = torch.zeros(props.bar.n_params, dtype=torch.float64)
    phi = props(zero)
    assert phi.shape == (8,) and (phi[4:] == 0).all()
    # the same bar held to a purity it cannot meet: the first counted mode (z ≈ 0.99) falls
    # short of 0.999, and even modes between counted ones lie above 0.001
    strict = frequency_properties(Problem(**{**SMALL_BAR, "n_harmonics": 6, "purity": 0.999}))
    x = zero.clone().requires_grad_(True)
    phi = strict(x)
    m = strict.last
    c = strict.counted(m).tolist()
    assert float(phi[4].detach()) == pytest.approx(0.999 - m.vertical_share[c[0]], rel=1e-9)
    between = [j for j in range(c[0] + 1, c[1]) if m.even[j] and m.vertical_share[j] > 0.001]
    expected = 0.999 - m.vertical_share[c[1]] + sum(m.vertical_share[j] - 0.001 for j in between)
    assert float(phi[5].detach()) == pytest.approx(expected, rel=1e-9)
    (grad,) = torch.autograd.grad(phi[4], x)
    y = zero.clone().requires_grad_(True)
    (gz,) = torch.autograd.grad(strict.bar.vertical_share_with_grad(y, m, c[0]), y)
    assert float(gz.abs().max()) > 0
    torch.testing.assert_close(grad, -gz)


def test_purity_is_validated():
    from torchfem.errors import TorchFEMError

    for bad in (0.5, 1.0, -0.1, 0.3):
        with pytest.raises(TorchFEMError, match="purity"):
            Problem(purity=bad)
    assert Problem(purity=0).purity == 0
