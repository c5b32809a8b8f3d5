"""The optimization loop of the compliance design: ``run(problem, settings)``."""

from __future__ import annotations

import dataclasses
import io
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from torchfem.devices import resolve_device
from torchfem.errors import TorchFEMError
from torchfem.optim import GCMMA, MMA, OC

from ..checkpoint import Checkpoints
from ..domain import DesignDomain
from ..resources import check_memory
from ..result import Result, finish, output_dir, write_atomic
from .model import ComplianceModel
from .problem import Problem, Settings


def make_optimizer(problem: Problem, params):
    """The optimizer named by ``problem.optimizer`` on ``params`` with bounds [0, 1]."""
    if problem.optimizer == "oc":
        return OC(params, lower=0.0, upper=1.0, move=problem.move)
    cls = MMA if problem.optimizer == "mma" else GCMMA
    return cls(params, lower=0.0, upper=1.0, move=problem.move)


def _closure(
    domain: DesignDomain, x, optimizer: str, scale: float, state: dict, evals: list, stress=None
):
    """Objective and constraints as the optimizer wants them, each divided by the number of
    mirror copies (the averaged derivatives of Kosaka & Swan 1999, see
    :mod:`designs.domain`).

    OC gets top88's form (compliance; ``Σ x_phys − v_max N``), so its bisection runs on the same
    numbers as the 88-line code. MMA/GCMMA get the scaled form Svanberg recommends: objective
    ``scale · c / c_0`` (scale 10) and the domain's volume bounds ``V / v_max − 1`` and
    ``1 − V / v_min``, then the stress limit ``stress`` (a
    :class:`designs.stress.StressConstraint`, or None) when there is one.
    """
    n, copies = domain.mesh.n_cells, domain.copies

    def closure():
        ev = domain.evaluate(x)
        evals.append({k: v.detach() for k, v in ev.items()})
        c = ev["compliance"]
        if optimizer == "oc":
            return c / copies, (ev["x_phys"].sum() - domain.volfrac * n) / copies
        if state.get("scale") is None:
            state["scale"] = scale / float(c.detach())
        g = domain.volume_bounds(ev["volume_fraction"])
        if stress is not None:
            g.append(stress(x))
            evals[-1]["max_stress"] = stress.last["max_stress"]
        return c * state["scale"] / copies, [gi / copies for gi in g]

    return closure


def new_history(domain: DesignDomain, *, stress: bool = False) -> dict:
    """The per-iteration lists :func:`minimize` fills (``max_stress`` with a stress limit)."""
    history = {"compliance": [], "volume_fraction": [], "change": []}
    if len(domain.external) > 1:
        history["case_compliance"] = []
    if stress:
        history["max_stress"] = []
    return history


def minimize(
    domain: DesignDomain,
    x: torch.Tensor,
    opt,
    *,
    optimizer: str,
    max_iter: int,
    tol: float,
    history: dict,
    state: dict,
    it: int = 0,
    scale: float = 10.0,
    after=None,
    stress=None,
) -> tuple[int, bool]:
    """The iterations of the compliance design on any density domain: minimize its compliance
    under its volume bounds from design ``x`` (n_vars,), updated in place, with ``opt`` (an
    optimizer of ``x`` named ``optimizer``: ``"oc"``, ``"mma"``, ``"gcmma"``).

    Stops after ``max_iter`` iterations in all (counting from ``it``) or when the largest
    density change is <= ``tol`` (and a Heaviside projection has reached its final β).
    ``history`` (see :func:`new_history`) and ``state`` (the objective scale) carry over a
    resume; ``scale`` sets the MMA/GCMMA objective ``scale · c / c_0``; ``after(it, ev, change,
    converged)`` is called after every iteration with the evaluation at the design the step
    started from. ``stress`` (a :class:`designs.stress.StressConstraint`, MMA/GCMMA only)
    adds its constraint; its normalization moves after every step and lives in
    ``state["stress"]`` (so a checkpoint of ``state`` resumes it), and ``history["max_stress"]``
    (:func:`new_history` with ``stress=True``) gets the largest relaxed stress of the design the
    step started from. Returns the iteration count and whether it converged.
    """
    if stress is not None and optimizer == "oc":
        raise TorchFEMError("OC takes one constraint: a stress limit needs 'mma' or 'gcmma'")
    if stress is not None and state.get("stress") is not None:
        stress.load_state_dict(state["stress"])
    projection = domain.projection
    converged = bool(history["change"]) and history["change"][-1] <= tol
    while it < max_iter and not converged:
        evals: list = []
        opt.step(_closure(domain, x, optimizer, scale, state, evals, stress))
        it += 1
        ev = evals[0]  # the evaluation at the design the step started from
        change = opt.last["change"]
        history["compliance"].append(float(ev["compliance"]))
        history["volume_fraction"].append(float(ev["volume_fraction"]))
        history["change"].append(change)
        if "case_compliance" in history:
            history["case_compliance"].append(ev["cases"].tolist())
        if stress is not None:
            history["max_stress"].append(ev["max_stress"])
            stress.update()
            state["stress"] = stress.state_dict()
        beta_moved = projection.update(change) if projection is not None else False
        converged = change <= tol and not beta_moved
        if projection is not None:
            converged = converged and projection.converged
        if after is not None:
            after(it, ev, change, converged)
    return it, converged


@dataclass(frozen=True)
class ComplianceResult:
    """What a compliance run produced.

    Attributes
    ----------
    problem, settings : what was solved, and how.
    density : grid-shaped float64 physical densities in [0, 1], indexed ``[ix, iy(, iz)]``.
    history : per iteration: ``compliance`` (of the design the step started from, as top88
        prints it), ``volume_fraction``, ``change``, and ``case_compliance`` with several load
        cases.
    iterations, converged : iterations done; whether the largest density change fell to
        ``problem.tol``.
        With a stress limit, ``max_stress``: the largest relaxed stress of that design.
    timings : ``total_s`` (resumed runs included) and ``per_iteration_s``.
    stress : with a stress limit (``problem.sigma_allow``): ``sigma_allow``, ``max_stress``
        (the largest relaxed stress η σ_vm of the final design), ``max_stress_thresholded``
        (the largest solid von Mises stress of the final design thresholded at 0.5, by a fresh
        solve) and ``volume_fraction_thresholded``; None without one.
    anchors, passive_solid, passive_void : grid-shaped bool: cells touching a support or a
        load, cells fixed solid, cells fixed void.
    cell_size, origin : (dim,) model units.
    n_design_variables : independent densities (after passive cells and symmetry).
    resumed_from : the checkpoint's iteration when the run resumed, else None.
    path, files : the result directory and the files written there, when ``out`` was given.
    """

    problem: Problem
    settings: Settings
    density: np.ndarray
    history: dict
    iterations: int
    converged: bool
    timings: dict
    anchors: np.ndarray
    passive_solid: np.ndarray
    passive_void: np.ndarray
    cell_size: tuple
    origin: tuple
    n_design_variables: int
    resumed_from: int | None = None
    path: Path | None = None
    files: dict = field(default_factory=dict)
    stress: dict | None = None

    def summary(self) -> dict:
        """Final scalars: ``compliance`` (of the last analysed design), ``volume_fraction``,
        ``iterations``, ``converged``, ``n_cells``, ``n_design_variables``, ``time_s``; with a
        stress limit also the entries of :attr:`stress`."""
        history = self.history["compliance"]
        out = {
            "compliance": history[-1] if history else None,
            "volume_fraction": float(self.density.mean()),
            "iterations": self.iterations,
            "converged": self.converged,
            "n_cells": int(self.density.size),
            "n_design_variables": self.n_design_variables,
            "time_s": self.timings["total_s"],
        }
        if self.stress is not None:
            out.update(self.stress)
        return out

    def to_result(self) -> Result:
        """The result directory's record (``docs/results.md``)."""
        summary = self.summary()
        settings = {
            **dataclasses.asdict(self.settings),
            "optimizer": self.problem.optimizer,
            "move": self.problem.move,
            "filter": self.problem.filter,
            "rmin": self.problem.rmin,
            "max_iter": self.problem.max_iter,
            "tol": self.problem.tol,
            "resumed_from": self.resumed_from,
        }
        return Result(
            design="compliance",
            density=self.density,
            cell_size=self.cell_size,
            origin=self.origin,
            problem=self.problem.to_dict(),
            settings=settings,
            summary={k: v for k, v in summary.items() if k != "time_s"},
            history=self.history,
            timings=self.timings,
            anchors=self.anchors,
            passive_solid=self.passive_solid,
            passive_void=self.passive_void,
        )

    def outputs(self) -> dict:
        """The pictures beside result.npz/json: convergence.png and design.png."""
        if not self.settings.plot:
            return {}
        return {
            "convergence.png": lambda path: write_atomic(path, convergence_png(self)),
            "design.png": lambda path: write_atomic(path, design_png(self)),
        }


def run(
    problem: Problem,
    settings: Settings | None = None,
    *,
    out=None,
    resume: bool = False,
    callback=None,
    device=None,
) -> ComplianceResult:
    """Optimize ``problem`` and return a :class:`ComplianceResult`.

    Parameters
    ----------
    problem : the problem (see :class:`Problem`); ``problem.max_iter`` caps the iterations.
    settings : solver, checkpoint and output :class:`Settings` (defaults when None).
    out : result directory: checkpoints go there during the run, and ``result.npz``,
        ``result.json``, ``convergence.png``, ``design.png`` at the end.
    resume : continue from ``out/checkpoint.pt`` (same problem; the iteration cap may grow).
    callback : called as ``callback(iteration, x_phys, info)`` after every iteration.
    device : where to compute (a torch device or its name).

    Examples
    --------
    >>> from designs.compliance import Settings, mbb, run
    >>> result = run(mbb(30, 10, max_iter=5), Settings(progress=False))
    >>> result.iterations
    5
    """
    settings = Settings() if settings is None else settings
    out = output_dir(out)
    identity = {k: v for k, v in problem.to_dict().items() if k != "max_iter"}
    ckpt = Checkpoints(out, every=settings.checkpoint_every, resume=resume, identity=identity)
    device = resolve_device(device)
    _check_memory(problem, settings, device)
    model = ComplianceModel(problem, device=device, backend=settings.backend)
    stress = None
    if problem.sigma_allow is not None:
        from ..stress.constraint import stress_limit

        stress = stress_limit(model, problem)
    x = model.initial().requires_grad_(True)
    opt = make_optimizer(problem, [x])
    history = new_history(model, stress=stress is not None)
    state: dict = {"scale": None}
    saved = ckpt.load()
    if saved is not None:
        history, state = _restore(saved, model, x, opt)
    start = ckpt.resumed_from or 0

    def snapshot():
        return {
            "x": x.detach().cpu().clone(),
            "optimizer": opt.state_dict(),
            "history": history,
            "state": state,
            "beta": None if model.projection is None else model.projection.beta,
        }

    bar = tqdm(total=problem.max_iter, initial=start, disable=not settings.progress,
               file=sys.stderr, desc=problem.name, leave=False)  # fmt: skip
    iter_times, clock = [], [time.perf_counter()]

    def after(it, ev, change, converged):
        iter_times.append(time.perf_counter() - clock[0])
        bar.update(1)
        bar.set_postfix(c=f"{history['compliance'][-1]:.5g}", ch=f"{change:.3f}", refresh=False)
        if callback is not None:
            info = {"change": change, "compliance": history["compliance"][-1]}
            if stress is not None:
                info["max_stress"] = history["max_stress"][-1]
            callback(it, ev["x_phys"], info)
        ckpt.step(it, snapshot, last=converged or it == problem.max_iter)
        clock[0] = time.perf_counter()

    with ckpt.guard(), bar:  # the bar is cleared however the loop ends
        it, converged = minimize(
            model, x, opt, optimizer=problem.optimizer, max_iter=problem.max_iter,
            tol=problem.tol, history=history, state=state, it=start, after=after, stress=stress,
        )  # fmt: skip
    per_iteration = float(np.mean(iter_times)) if iter_times else None
    timings = {"total_s": ckpt.elapsed, "per_iteration_s": per_iteration}
    result = _result(model, x, settings, history, it, converged, timings, ckpt.resumed_from)
    if stress is not None:
        result = dataclasses.replace(result, stress=stress_report(model, stress, x))
    return finish(result, out)


def stress_report(domain: DesignDomain, stress, x: torch.Tensor, level: float = 0.5) -> dict:
    """The stress scalars of design ``x`` under the limit ``stress``: ``sigma_allow``,
    ``max_stress`` (relaxed), ``max_stress_thresholded`` and ``volume_fraction_thresholded``
    (the design thresholded at ``level``, by a fresh solve)."""
    from ..stress.model import thresholded_stress

    with torch.no_grad():
        x_phys, _ = domain.physical(x)
    check = thresholded_stress(domain, x_phys, level)
    return {
        "sigma_allow": stress.sigma_allow,
        "max_stress": stress.max_stress(x.detach()),
        "max_stress_thresholded": check["max_von_mises"],
        "volume_fraction_thresholded": check["volume_fraction"],
    }


def _check_memory(problem: Problem, settings: Settings, device) -> None:
    """Refuse a problem whose estimated peak memory exceeds the limit, before allocating."""
    n_cases = max((ld.case for ld in problem.loads), default=0) + 1
    check_memory(
        problem.shape,
        backend=settings.backend,
        n_cases=n_cases,
        device=device.type,
        limit=settings.max_memory,
    )


def _restore(saved: dict, model, x, opt) -> tuple[dict, dict]:
    """Put a checkpoint's design, optimizer state and β back; returns its history and state."""
    with torch.no_grad():
        x.copy_(saved["x"].to(x))
    opt.load_state_dict(saved["optimizer"])
    if model.projection is not None:
        model.projection.beta = saved["beta"]
    return saved["history"], saved["state"]


def _result(model, x, settings, history, it, converged, timings, resumed_from):
    with torch.no_grad():
        x_phys, _ = model.physical(x)
    shape = tuple(model.problem.shape)
    to_grid = lambda t: t.detach().cpu().numpy().reshape(shape)  # noqa: E731
    return ComplianceResult(
        problem=model.problem,
        settings=settings,
        density=to_grid(x_phys),
        history=history,
        iterations=it,
        converged=converged,
        timings=timings,
        anchors=to_grid(model.anchors()),
        passive_solid=to_grid(model.passive_solid),
        passive_void=to_grid(model.passive_void),
        cell_size=model.grid.cell_size,
        origin=model.grid.origin,
        n_design_variables=model.n_vars,
        resumed_from=resumed_from,
    )


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return buf.getvalue()


def convergence_png(result: ComplianceResult) -> bytes:
    """Compliance and volume fraction per iteration, as PNG bytes."""
    from matplotlib.figure import Figure

    h = result.history
    it = np.arange(1, len(h["compliance"]) + 1)
    fig = Figure(figsize=(6, 3.2))
    ax = fig.subplots()
    ax.plot(it, h["compliance"], color="C0")
    ax.set_xlabel("iteration")
    ax.set_ylabel("compliance", color="C0")
    ax.set_yscale("log")
    ax2 = ax.twinx()
    ax2.plot(it, h["volume_fraction"], color="C1")
    ax2.set_ylabel("volume fraction", color="C1")
    c = result.summary()["compliance"]
    ax.set_title(f"{result.problem.name}: c = {c:.5g}" if c is not None else result.problem.name)
    return _png(fig)


def design_png(result: ComplianceResult) -> bytes:
    """The density as a grey image (2D), or its mean through z (3D), as PNG bytes."""
    from matplotlib.figure import Figure

    d = result.density if result.density.ndim == 2 else result.density.mean(axis=2)
    nx, ny = d.shape
    fig = Figure(figsize=(min(12, 6 * nx / max(ny, 1)), 6 * min(1, ny / nx) + 0.5))
    ax = fig.subplots()
    ax.imshow(d.T, origin="lower", cmap="gray_r", vmin=0, vmax=1, interpolation="nearest")
    ax.set_axis_off()
    return _png(fig)
