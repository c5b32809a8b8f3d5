"""The frequency design on the design-method contract: problems from TOML, checkpoints that
resume bit for bit, a result directory written by designs.result.save."""

import json

import numpy as np
import pytest

from designs.frequency import Problem, Settings, run
from torchfem.errors import TorchFEMError

#: Table 1's targets on a coarse bar from a random start: 5 outer iterations.
BAR = Problem(targets=[440.0, 1760.0, 4400.0, 8000.0], mesh_size=0.012)
RANDOM = dict(start="random", seed=1, start_amplitude=0.001, sound=False, progress=False)


class Stop(Exception):
    pass


def _stop_at(n):
    def callback(iteration, alpha, info):
        if iteration == n:
            raise Stop  # dies before the checkpoint of iteration n: n − 1 is on disk

    return callback


def _same_directory(a, b):
    with np.load(a / "result.npz") as x, np.load(b / "result.npz") as y:
        assert sorted(x.files) == sorted(y.files)
        for key in x.files:
            np.testing.assert_array_equal(x[key], y[key], err_msg=key)
    ja, jb = (json.loads((d / "result.json").read_text()) for d in (a, b))
    assert ja["history"] == jb["history"] and ja["problem"] == jb["problem"]
    skip = ("time_s",)
    assert {k: v for k, v in ja["summary"].items() if k not in skip} == {
        k: v for k, v in jb["summary"].items() if k not in skip
    }


@pytest.mark.parametrize("subspace", [True, False], ids=["subspace", "full"])
def test_interrupted_run_resumes_bit_for_bit(tmp_path, subspace):
    """A run that dies after iteration 2's checkpoint resumes from it and writes the result
    directory of the uninterrupted run, array for array (the re-centred model's shift and the
    optimizer's state are in the checkpoint)."""
    settings = Settings(subspace=subspace, **RANDOM)
    straight = run(BAR, settings, out=tmp_path / "straight")
    assert straight.optimizer.converged and straight.iterations >= 4
    with pytest.raises(Stop):
        run(BAR, settings, out=tmp_path / "killed", callback=_stop_at(3))
    resumed = run(BAR, settings, out=tmp_path / "killed", resume=True)
    assert resumed.resumed_from == 2 and resumed.iterations == straight.iterations
    assert (resumed.optimizer.n_full, resumed.optimizer.n_sub) == (
        straight.optimizer.n_full,
        straight.optimizer.n_sub,
    )
    _same_directory(tmp_path / "straight", tmp_path / "killed")
    meta = json.loads((tmp_path / "killed" / "result.json").read_text())
    assert meta["settings"]["resumed_from"] == 2


def test_resume_checks_the_checkpoint(tmp_path):
    settings = Settings(**RANDOM)
    with pytest.raises(Stop):
        run(BAR, settings, out=tmp_path, callback=_stop_at(2))
    with pytest.raises(TorchFEMError, match="different problem or settings"):
        run(BAR.replace(mesh_size=0.02), settings, out=tmp_path, resume=True)
    with pytest.raises(TorchFEMError, match="different problem or settings"):
        run(BAR, settings.replace(method="qn"), out=tmp_path, resume=True)
    # a larger budget, no progress bar or sound: still the same run
    more = run(BAR, settings.replace(max_evals=300), out=tmp_path, resume=True)
    assert more.resumed_from == 1 and more.optimizer.converged


def test_problem_and_settings_from_toml(tmp_path):
    """TOML keys are the fields; unknown keys and bad values are refused with the key named;
    a problem's dict round-trips."""
    path = tmp_path / "bell.toml"
    path.write_text('shape = "bell"\nn_around = 12\ntargets = [1200.0, 1200.0]\n')
    p = Problem.from_toml(path)
    assert p.resolved().lock == [(0, 1)] and p.resolved().E == 105e9
    assert Problem.from_dict(p.resolved().to_dict()) == p.resolved()
    path.write_text("shape = 'bell'\nwall = 0.003\n")
    with pytest.raises(TorchFEMError, match="unknown key 'wall'"):
        Problem.from_toml(path)
    path.write_text("n_harmonics = 'many'\n")
    with pytest.raises(TorchFEMError, match="n_harmonics = 'many'"):
        Problem.from_toml(path)
    with pytest.raises(TorchFEMError, match="method = 'sgd'"):
        Settings(method="sgd")
    assert Settings().identity() == {k: v for k, v in Settings().to_dict().items()
                                     if k not in ("max_evals", "checkpoint_every", "progress",
                                                  "sound")}  # fmt: skip
