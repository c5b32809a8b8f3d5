"""The outer loop of the shape methods (frequency, mass, strength): a
:class:`torchfem.optim.subspace.PropertyMinimizer` stepped to its end with a progress bar, a
callback and checkpoints.

The model's re-centring shift (the soft clamp's origin, moved at every subspace restart) is part
of the state: a checkpoint holds it beside the optimizer's state, so a resumed run continues
from exactly the same parameterization. A method whose property function keeps its own state
(the strength design's lightest valid design so far) passes it as ``extra``, an object with
``state_dict()``/``load_state_dict()``, saved and restored beside them.
"""

from __future__ import annotations

import sys

from tqdm.auto import tqdm


def optimizer_summary(opt, iterations: int) -> dict:
    """What a :class:`~torchfem.optim.SubspaceResult` reports in a design's summary: its
    objective, whether and why it stopped, its iterations (``iterations`` counts resumed runs
    too) and its full and subspace evaluations."""
    return {
        "objective_value": opt.objective,
        "converged": bool(opt.converged),
        "reason": opt.reason,
        "iterations": iterations,
        "steps": opt.iterations,
        "outer_iterations": opt.outer_iterations,
        "n_full_evaluations": opt.n_full,
        "n_subspace_evaluations": opt.n_sub,
    }


def restore(saved: dict | None, opt, model, extra=None) -> None:
    """Put a checkpoint's optimizer state, the model's shift and ``extra``'s state back (nothing
    without one)."""
    if saved is not None:
        model.shift = saved["shift"]
        opt.load_state_dict(saved["optimizer"])
        if extra is not None:
            extra.load_state_dict(saved["extra"])


def run_minimizer(
    opt, model, ckpt, *, progress: bool, label: str, callback=None, extra=None
) -> None:
    """Step ``opt`` until it finishes: after each outer iteration the bar moves, ``callback
    (iteration, x, info)`` runs (``info``: ``objective``, ``properties``, ``evaluations``) and
    ``ckpt`` saves when due (and on SIGINT/SIGTERM)."""

    def snapshot():
        state = {"optimizer": opt.state_dict(), "shift": model.shift.clone()}
        if extra is not None:
            state["extra"] = extra.state_dict()
        return state

    bar = tqdm(initial=opt.iteration, disable=not progress, file=sys.stderr, desc=label,
               unit="it", leave=False)  # fmt: skip
    with ckpt.guard(), bar:  # the bar is cleared however the loop ends
        while not opt.finished:
            opt.step()
            state = opt.state
            bar.update(1)
            bar.set_postfix(f=f"{state.f:.4g}", refresh=False)
            if callback is not None:
                info = {"objective": state.f, "properties": state.phi.tolist(),
                        "evaluations": opt.ev.n_full + opt.ev.n_sub}  # fmt: skip
                callback(opt.iteration, state.x, info)
            ckpt.step(opt.iteration, snapshot, last=opt.finished)
