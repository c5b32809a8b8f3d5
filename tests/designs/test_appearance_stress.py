"""A stress limit in the appearance design (``sigma_allow`` on its Problem): the bridge ends
under its limit, the default is unchanged, the sensitivity filter is refused."""

import pytest
import torch

from designs.appearance import Settings, builtin, compliance_reference, run
from designs.appearance.levels import GridLevel
from designs.stress import StressConstraint, thresholded_stress
from torchfem.errors import TorchFEMError

SETTINGS = Settings(delta=2, levels=2, iterations=[10, 6], copt_iterations=[30, 15],
                    progress=False, plot=False, cut=False)  # fmt: skip


def bridge(**overrides):
    return builtin("bridge", nelx=32, nely=16, exemplar="cells", exemplar_size=48,
                   exemplar_feature=8, **overrides)  # fmt: skip


def test_the_bridge_ends_under_its_stress_limit():
    """Measured (32x16, two levels): unconstrained max relaxed stress 0.427 (thresholded 0.379),
    C/C_opt 1.158, energy 332; under σ_allow = 0.8 x 0.427 = 0.342 the result's max relaxed
    stress is 0.86 σ_allow (thresholded 0.75 σ_allow), C/C_opt 1.160, energy 1306: the stress
    limit costs appearance, not stiffness."""
    problem = bridge()
    ref = compliance_reference(problem, SETTINGS)
    free = run(problem, SETTINGS, reference=ref)
    assert "max_stress" not in free.history and "max_stress" not in free.summary()
    assert "sigma_allow" not in free.to_result().problem
    level = GridLevel(problem, (32, 16), SETTINGS)
    x = torch.as_tensor(free.density.reshape(-1))
    relaxed0 = StressConstraint(level.domain, 1.0).max_stress(level.domain.design(x))
    thresholded0 = thresholded_stress(level.domain, x)["max_von_mises"]
    sigma = 0.8 * relaxed0
    res = run(bridge(sigma_allow=sigma), SETTINGS, reference=ref)
    s = res.summary()
    assert s["sigma_allow"] == sigma
    assert s["max_stress"] <= sigma * (1 + 1e-3), s["max_stress"] / sigma
    assert s["max_stress_thresholded"] <= 0.9 * sigma < thresholded0
    assert res.compliance <= res.c_max * (1 + 1e-3)
    assert len(res.history["max_stress"]) == len(res.history["appearance"])
    assert res.to_result().problem["sigma_allow"] == sigma


def test_the_sensitivity_filter_is_refused():
    with pytest.raises(TorchFEMError, match="sensitivity"):
        run(bridge(sigma_allow=1.0), Settings(levels=1, filter="sensitivity", progress=False))


def test_cli_offers_the_keys(capsys):
    from cli.main import main

    with pytest.raises(SystemExit):
        main(["run", "appearance", "--help"])
    out = capsys.readouterr().out
    assert "--sigma-allow" in out and "--stress-relaxation" in out
