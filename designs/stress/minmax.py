"""The least maximum stress at a given volume (``formulation = "stress"``).

Minimizing an aggregate of the relaxed stresses at a fixed volume hides stress in grey cells
(the relaxed stress of a grey cell is discounted, and the optimizer makes cells grey where the
stress is high: measured on the L-bracket, a thresholded design at 981 MPa against 208 MPa for
the stiffest one). The problem is solved instead as the inverse of the volume formulation,
whose local constraints do not have that flaw: the least volume V(σ) under a limit σ falls as σ
grows, so the least σ with V(σ) ≤ volfrac is found by bisection on σ (geometric, after
bracketing from ``sigma_allow`` by factors of two), one volume run per trial.
"""

from __future__ import annotations

import dataclasses
import math

from ..checkpoint import Checkpoints
from ..result import finish, output_dir
from .problem import Problem, Settings


def minimize_max_stress(problem: Problem, settings: Settings, *, out, resume, callback, device):
    """The design of ``problem`` (``formulation = "stress"``) and its trials; see the module.

    Each trial is a volume run at one limit σ (no result directory); the checkpoint in ``out``
    keeps the trials done, so a resumed run goes on with the next one. The result is the
    volume run at the least σ whose volume is within ``volfrac`` (or, if none is, at the one
    closest to it), with the trials in its ``history["bisection"]``.
    """
    from .run import run

    p = problem
    out = output_dir(out)
    ckpt = Checkpoints(out, every=1, resume=resume, identity=p.to_dict())
    saved = ckpt.load()
    trials: list[dict] = [] if saved is None else saved["trials"]
    inner = Settings(**{**settings.to_dict(), "plot": False, "checkpoint_every": 0})
    target = p.volfrac
    results = {}

    def volume_run(sigma: float):
        return run(p.replace(formulation="volume", sigma_allow=sigma), inner, callback=callback,
                   device=device)  # fmt: skip

    def next_sigma() -> float | None:
        if not trials:
            return p.sigma_allow
        over = [t["sigma_allow"] for t in trials if t["volume_fraction"] > target]
        under = [t["sigma_allow"] for t in trials if t["volume_fraction"] <= target]
        if any(abs(t["volume_fraction"] - target) <= p.tol_volume for t in trials):
            return None
        if not under:
            return 2 * max(over)
        if not over:
            return min(under) / 2
        return math.sqrt(max(over) * min(under))

    with ckpt.guard():
        while len(trials) < p.bisection_runs:
            sigma = next_sigma()
            if sigma is None:
                break
            result = volume_run(sigma)
            results[sigma] = result
            trials.append({
                "sigma_allow": sigma, "volume_fraction": result.volume_fraction,
                "max_von_mises_thresholded": result.max_von_mises_thresholded,
                "max_von_mises_contour": result.max_von_mises_contour,
                "iterations": result.iterations,
            })  # fmt: skip
            ckpt.step(len(trials), {"trials": trials}, last=True)
    fits = [t for t in trials if t["volume_fraction"] <= target + p.tol_volume]
    pick = (
        min(fits, key=lambda t: t["sigma_allow"])
        if fits
        else min(trials, key=lambda t: abs(t["volume_fraction"] - target))
    )
    best = results.get(pick["sigma_allow"]) or volume_run(pick["sigma_allow"])
    final = dataclasses.replace(
        best,
        problem=p.replace(sigma_allow=pick["sigma_allow"]),
        settings=settings,
        history={**best.history, "bisection": trials},
        timings={**best.timings, "total_s": ckpt.elapsed},
        resumed_from=ckpt.resumed_from,
    )
    return finish(final, out)
