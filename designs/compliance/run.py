"""The optimization loop of the compliance design: ``run(problem) -> Result``."""

from __future__ import annotations

import dataclasses
import io
import sys
import time
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from torchfem.errors import TorchFEMError
from torchfem.optim import GCMMA, MMA, OC

from ..result import Result, write_atomic, write_result
from .model import ComplianceModel
from .problem import Problem

CHECKPOINT = "checkpoint.pt"


def make_optimizer(problem: Problem, params):
    """The optimizer named by ``problem.optimizer`` on ``params`` with bounds [0, 1]."""
    if problem.optimizer == "oc":
        return OC(params, lower=0.0, upper=1.0, move=problem.move)
    cls = MMA if problem.optimizer == "mma" else GCMMA
    return cls(params, lower=0.0, upper=1.0, move=problem.move)


def _closure(model: ComplianceModel, x, problem: Problem, state: dict, evals: list):
    """Objective and constraints as the optimizer wants them.

    OC gets top88's form (compliance; ``Σ x_phys − v_max N``), so its bisection runs on the same
    numbers as the 88-line code. MMA/GCMMA get the scaled form Svanberg recommends: objective
    ``10 c / c_0`` and constraints ``V / (v_max N) − 1`` and ``1 − V / (v_min N)``.
    """
    n = model.grid.n_cells

    def closure():
        ev = model.evaluate(x)
        evals.append({k: v.detach() for k, v in ev.items()})
        c, vol = ev["compliance"], ev["volume"]
        if problem.optimizer == "oc":
            return c, vol - problem.volfrac * n
        if state.get("scale") is None:
            state["scale"] = 10.0 / float(c.detach())
        g = [vol / (problem.volfrac * n) - 1]
        if problem.vmin > 0:
            g.append(1 - vol / (problem.vmin * n))
        return c * state["scale"], torch.stack(g)

    return closure


def _resumable(problem: dict) -> dict:
    """The problem keys a checkpoint must agree on (the iteration cap may grow)."""
    return {k: v for k, v in problem.items() if k != "max_iter"}


def _save_checkpoint(path: Path, payload: dict) -> None:
    buf = io.BytesIO()
    torch.save(payload, buf)
    write_atomic(path, buf.getvalue())


def run(
    problem: Problem,
    *,
    out=None,
    progress: bool = True,
    checkpoint_every: int = 0,
    resume: bool = False,
    max_iter: int | None = None,
    device=None,
    backend: str = "auto",
    plot: bool = True,
    callback=None,
) -> Result:
    """Optimize ``problem`` and return its :class:`~designs.Result`.

    Parameters
    ----------
    problem : the problem (see :class:`Problem`).
    out : result directory; when given, ``result.npz``/``result.json``, ``convergence.png`` and
        (2D) ``design.png`` are written there, and checkpoints too.
    progress : show a tqdm progress bar on stderr.
    checkpoint_every : save ``checkpoint.pt`` (design, optimizer state, history) every this many
        iterations (0: never). Needs ``out``.
    resume : continue from ``out/checkpoint.pt`` if it exists (the problem must be the same).
    max_iter : overrides ``problem.max_iter``.
    device, backend : where to compute and which linear solver (see ``torchfem.linalg``).
    plot : write the PNGs (needs matplotlib).
    callback : called as ``callback(iteration, x_phys, info)`` after every iteration.

    Returns
    -------
    Result with ``density`` (grid shape), ``summary`` (``compliance`` — of the last analysed
    design, as top88 prints it —, ``volume_fraction``, ``iterations``, ``converged``) and per
    iteration ``history`` (``compliance``, ``volume_fraction``, ``change``, per-case
    ``case_compliance`` when there are several load cases).
    """
    t_start = time.perf_counter()
    max_iter = problem.max_iter if max_iter is None else int(max_iter)
    if checkpoint_every and out is None:
        raise TorchFEMError("checkpoint_every needs an output directory (out)")
    out = None if out is None else Path(out)
    if out is not None:
        if out.exists() and not out.is_dir():
            raise TorchFEMError(f"output path {str(out)!r} exists and is not a directory")
        out.mkdir(parents=True, exist_ok=True)
    model = ComplianceModel(problem, device=device, backend=backend)
    x = model.initial().requires_grad_(True)
    opt = make_optimizer(problem, [x])
    history = {"compliance": [], "volume_fraction": [], "change": []}
    if model.n_cases > 1:
        history["case_compliance"] = []
    state: dict = {"scale": None}
    start, elapsed = 0, 0.0
    ckpt = None if out is None else out / CHECKPOINT
    if resume and ckpt is not None and ckpt.is_file():
        saved = torch.load(ckpt, map_location=model.grid.device, weights_only=False)
        if _resumable(saved["problem"]) != _resumable(problem.to_dict()):
            raise TorchFEMError(
                f"{str(ckpt)!r} belongs to a different problem; remove it or drop --resume"
            )
        with torch.no_grad():
            x.copy_(saved["x"])
        opt.load_state_dict(saved["optimizer"])
        history, state, start = saved["history"], saved["state"], saved["iteration"]
        elapsed = saved.get("elapsed_s", 0.0)
        if model.projection is not None:
            model.projection.beta = saved["beta"]
    n = model.grid.n_cells
    converged = bool(history["change"]) and history["change"][-1] <= problem.tol
    bar = tqdm(
        total=max_iter,
        initial=start,
        disable=not progress,
        file=sys.stderr,
        desc=problem.name,
        leave=False,
    )
    it = start
    iter_times = []
    while it < max_iter and not converged:
        t0 = time.perf_counter()
        evals: list = []
        opt.step(_closure(model, x, problem, state, evals))
        it += 1
        ev = evals[0]  # the evaluation at the design the step started from
        change = opt.last["change"]
        history["compliance"].append(float(ev["compliance"]))
        history["volume_fraction"].append(float(ev["volume"]) / n)
        history["change"].append(change)
        if "case_compliance" in history:
            history["case_compliance"].append(ev["cases"].tolist())
        beta_moved = model.projection.update(change) if model.projection is not None else False
        converged = change <= problem.tol and not beta_moved
        if model.projection is not None:
            converged = converged and model.projection.converged
        iter_times.append(time.perf_counter() - t0)
        bar.update(1)
        bar.set_postfix(c=f"{history['compliance'][-1]:.5g}", ch=f"{change:.3f}", refresh=False)
        if callback is not None:
            callback(it, ev["x_phys"], {"change": change, "compliance": history["compliance"][-1]})
        if checkpoint_every and (it % checkpoint_every == 0 or converged or it == max_iter):
            _save_checkpoint(
                ckpt,
                {
                    "problem": problem.to_dict(),
                    "x": x.detach().clone(),
                    "optimizer": opt.state_dict(),
                    "history": history,
                    "state": state,
                    "iteration": it,
                    "elapsed_s": elapsed + time.perf_counter() - t_start,
                    "beta": None if model.projection is None else model.projection.beta,
                },
            )
    bar.close()
    with torch.no_grad():
        x_phys, _ = model.physical(x)
    shape = tuple(problem.shape)
    density = x_phys.detach().cpu().numpy().reshape(shape)
    total = elapsed + time.perf_counter() - t_start
    summary = {
        "compliance": history["compliance"][-1] if history["compliance"] else None,
        "volume_fraction": float(density.mean()),
        "iterations": it,
        "converged": converged,
        "n_cells": n,
        "n_design_variables": model.n_vars,
    }
    settings = {
        "optimizer": problem.optimizer,
        "move": problem.move,
        "filter": problem.filter,
        "rmin": problem.rmin,
        "backend": backend,
        "device": str(model.grid.device),
        "max_iter": max_iter,
        "tol": problem.tol,
        "checkpoint_every": checkpoint_every,
    }
    timings = {
        "total_s": total,
        "per_iteration_s": float(np.mean(iter_times)) if iter_times else None,
    }
    result = Result(
        design="compliance",
        density=density,
        cell_size=model.grid.cell_size,
        origin=model.grid.origin,
        problem=problem.to_dict(),
        settings=settings,
        summary=summary,
        history=history,
        timings=timings,
        seed=None,
        anchors=model.anchors().cpu().numpy().reshape(shape),
        passive_solid=model.passive_solid.cpu().numpy().reshape(shape),
        passive_void=model.passive_void.cpu().numpy().reshape(shape),
    )
    if out is not None:
        write_result(out, result)
        if plot:
            plot_convergence(result, out / "convergence.png")
            plot_design(result, out / "design.png")
        result = dataclasses.replace(result, path=out)
    return result


def _figure_bytes(fig) -> bytes:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def plot_convergence(result: Result, path) -> Path:
    """Compliance and volume fraction per iteration, as a PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = result.history
    it = np.arange(1, len(h["compliance"]) + 1)
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.plot(it, h["compliance"], color="C0")
    ax.set_xlabel("iteration")
    ax.set_ylabel("compliance", color="C0")
    ax.set_yscale("log")
    ax2 = ax.twinx()
    ax2.plot(it, h["volume_fraction"], color="C1")
    ax2.set_ylabel("volume fraction", color="C1")
    ax.set_title(f"{result.problem.get('name', '')}: c = {result.summary['compliance']:.5g}")
    return write_atomic(path, _figure_bytes(fig))


def plot_design(result: Result, path) -> Path:
    """The density as a grey image (2D), or its mean through z (3D), as a PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = result.density if result.density.ndim == 2 else result.density.mean(axis=2)
    nx, ny = d.shape
    fig, ax = plt.subplots(figsize=(min(12, 6 * nx / max(ny, 1)), 6 * min(1, ny / nx) + 0.5))
    ax.imshow(d.T, origin="lower", cmap="gray_r", vmin=0, vmax=1, interpolation="nearest")
    ax.set_axis_off()
    return write_atomic(path, _figure_bytes(fig))
