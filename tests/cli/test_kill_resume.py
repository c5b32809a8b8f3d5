"""A run killed with SIGKILL at a random iteration resumes from its last checkpoint and ends with
the result an uninterrupted run gives, recomputing at most the iteration that was in progress.

Each case is a ``torchfem run`` command line that checkpoints every iteration. The runs are
subprocesses with one torch thread each, so the killed, the resumed and the straight run sum in
the same order and their results agree bit for bit.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

#: name -> (command line after ``torchfem run``, iterations to reach before the kill)
CASES = {
    "compliance": (
        ["compliance", "--problem", "mbb", "--nelx", "30", "--nely", "10", "--max-iter", "12"],
        3,
    ),
    # the paper's bar with one extra vertex set, L0 by ADMM (converges in 5-6 iterations)
    "material": (["material", "--problem", "bar", "--extra-sets", "1", "--no-vtu"], 2),
    # two levels of the bridge (32x16, 64x32), N = 7: C_opt, then 10 appearance iterations
    "appearance": (
        "appearance --problem bridge --nelx 64 --nely 32 --levels 2 --delta 3 --exemplar-size 64 "
        "--exemplar-feature 10 --iterations 6,4 --copt-iterations 20,10 --no-cut".split(),
        2,
    ),
    # Table 1's bar and targets on a coarse mesh from a random start: 5 outer iterations of
    # LM in subspaces, each re-centring the thickness field (its shift is in the checkpoint)
    "frequency": (
        "frequency --targets 440,1760,4400,8000 --mesh-size 0.012 --start random --seed 1 "
        "--start-amplitude 0.001 --no-sound".split(),
        2,
    ),
    # Table 4's squat top hollowed to spin: 15 outer iterations of BFGS in subspaces, the
    # curvature carried from one basis to the next
    "mass": (["mass", "--objective", "spin", "--shape", "top"], 3),
    # PolyStress's L-bracket, 12 steps of 5 MMA iterations and one multiplier update each
    "stress": (["stress", "--nelx", "30", "--max-steps", "12", "--corrections", "0"], 3),
}

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _torchfem(args, out, **kw):
    cmd = [sys.executable, "-m", "cli.main", "run", *args, "--out", str(out)]
    cmd += ["--checkpoint-every", "1", "--no-progress", "--json"]
    return subprocess.Popen(cmd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)


def _checkpoint_iteration(out: Path) -> int | None:
    path = out / "checkpoint.pt"
    if not path.is_file():
        return None
    return int(torch.load(path, map_location="cpu", weights_only=False)["iteration"])


def _finish(proc) -> dict:
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr.decode()
    return json.loads(stdout)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CASES))
def test_sigkill_then_resume_equals_straight_run(tmp_path, name):
    args, _ = CASES[name]
    straight = _finish(_torchfem(args, tmp_path / "straight"))
    total = straight["iterations"]
    kill_after = random.Random(name).randint(1, max(1, total - 2))

    out = tmp_path / "killed"
    proc = _torchfem(args, out)
    deadline = time.monotonic() + 600
    while (_checkpoint_iteration(out) or 0) < kill_after:
        assert proc.poll() is None, proc.communicate()[1].decode()
        assert time.monotonic() < deadline
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    saved = _checkpoint_iteration(out)
    assert kill_after <= saved < total

    resumed = _finish(_torchfem([*args, "--resume"], out))
    meta = json.loads((out / "result.json").read_text())
    # the resumed run started from the last checkpoint: only the iteration in progress is redone
    assert meta["settings"]["resumed_from"] == saved
    assert resumed["iterations"] == total
    with (
        np.load(out / "result.npz") as a,
        np.load(tmp_path / "straight" / "result.npz") as b,
    ):
        assert sorted(a.files) == sorted(b.files)
        for key in a.files:  # the design's own fields too (material: the moduli, not density)
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    straight_meta = json.loads((tmp_path / "straight" / "result.json").read_text())
    assert meta["history"] == straight_meta["history"]
