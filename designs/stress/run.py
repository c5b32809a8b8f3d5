"""The optimization loop of the stress design: ``run(problem, settings)``.

A *step* is ``mma_per_step`` MMA iterations. With ``method = "local-al"`` each step minimizes
the augmented Lagrangian for fixed multipliers, which are then updated (PolyStress,
Giraldo-Londoño & Paulino 2021, Algorithm 1); with an aggregate the normalization is updated
after every iteration. Every ``beta_every`` steps the projection's β grows by ``beta_step``.
"""

from __future__ import annotations

import sys

import numpy as np
import torch
from tqdm.auto import tqdm

from torchfem.devices import resolve_device
from torchfem.optim import MMA
from torchfem.stress import (
    AdaptiveNormalization,
    AugmentedLagrangian,
    aggregate,
    polynomial_vanishing,
)

from ..checkpoint import Checkpoints
from ..resources import check_memory
from ..result import finish, output_dir
from .model import StressModel
from .problem import Problem, Settings
from .result import StressResult

HISTORY = ("objective", "volume_fraction", "max_stress_ratio", "compliance", "change", "beta")


class StressFunctions:
    """The objective and constraints of a stress problem as MMA wants them: ``closure()``
    returns ``(f0, [g_i])`` for the current design and keeps the evaluation in ``last``.

    ``"volume"``: f0 = V + the augmented Lagrangian of the local constraints; ``"compliance"``:
    f0 = C/C_0 (+ the augmented Lagrangian), g = V/volfrac − 1 (and c·agg − 1 for an
    aggregate).
    """

    def __init__(self, model: StressModel, x: torch.Tensor):
        self.model, self.x, self.problem = model, x, model.problem
        p = self.problem
        n = int(model.stressed.sum())
        self.al = (
            AugmentedLagrangian(n, mu0=p.mu0, mu_max=p.mu_max, alpha=p.al_alpha)
            if p.method == "local-al"
            else None
        )
        self.normalization = AdaptiveNormalization(p.normalization_alpha)
        self.compliance0: float | None = None
        self.last: dict = {}

    def _aggregate(self, measure: torch.Tensor) -> torch.Tensor:
        p = self.problem
        kind = "pnorm" if p.method == "pnorm" else "ks"
        agg = aggregate(measure, kind, p=p.pnorm_p, rho=p.ks_rho)
        c = self.normalization.c if self.normalization.c is not None else 1.0
        return c * agg, agg

    def closure(self):
        m, p = self.model, self.problem
        state = m.analyse(self.x)
        ratio, eta = m.stress_ratios(state)
        measure = eta * ratio
        V = m._volume_fraction(state["x_phys"])
        C = state["compliance"]
        if self.compliance0 is None:
            self.compliance0 = float(C.detach())
        g: list[torch.Tensor] = []
        if p.formulation != "volume":
            g.append(V / p.volfrac - 1)
        local = None
        if p.method == "local-al":
            local = polynomial_vanishing(ratio, eta)
            penalty = self.al(local)
            f0 = (V if p.formulation == "volume" else C / self.compliance0) + penalty
        else:
            scaled, agg = self._aggregate(measure)
            f0 = C / self.compliance0
            g.append(scaled - 1)
            self.last["aggregate"] = float(agg.detach())
        self.last.update(
            objective=float(f0.detach()),
            volume_fraction=float(V.detach()),
            max_stress_ratio=float(measure.detach().max()),
            compliance=float(C.detach()),
            local=None if local is None else local.detach(),
            measure=measure.detach(),
        )
        return f0, g

    def after_iteration(self) -> None:
        if self.al is None:
            self.normalization.update(self.last["max_stress_ratio"], self.last["aggregate"])

    def after_step(self) -> None:
        if self.al is not None:
            self.al.update(self.last["local"])

    def state_dict(self) -> dict:
        return {
            "al": None if self.al is None else self.al.state_dict(),
            "normalization": self.normalization.state_dict(),
            "compliance0": self.compliance0,
        }

    def load_state_dict(self, state: dict) -> None:
        if self.al is not None:
            self.al.load_state_dict(state["al"])
        self.normalization.load_state_dict(state["normalization"])
        self.compliance0 = state["compliance0"]


def run(
    problem: Problem,
    settings: Settings | None = None,
    *,
    out=None,
    resume: bool = False,
    callback=None,
    device=None,
) -> StressResult:
    """Optimize ``problem`` and return a :class:`StressResult`.

    Parameters
    ----------
    problem : the problem (see :class:`Problem`); ``problem.max_steps`` caps the steps.
    settings : solver, checkpoint and output :class:`Settings` (defaults when None).
    out : result directory: checkpoints during the run; ``result.npz``, ``result.json``,
        ``design.png`` and ``stress.png`` at the end.
    resume : continue from ``out/checkpoint.pt``.
    callback : called as ``callback(iteration, x_phys, info)`` after every MMA iteration.
    device : where to compute (a torch device or its name).

    Examples
    --------
    >>> from designs.stress import Settings, lbracket, run
    >>> result = run(lbracket(20, max_steps=2), Settings(progress=False))
    >>> result.iterations
    10
    """
    settings = Settings() if settings is None else settings
    p = problem
    if p.formulation == "stress":
        from .minmax import minimize_max_stress

        return minimize_max_stress(
            p, settings, out=out, resume=resume, callback=callback, device=device
        )
    out = output_dir(out)
    identity = {k: v for k, v in p.to_dict().items() if k != "max_steps"}
    ckpt = Checkpoints(out, every=settings.checkpoint_every, resume=resume, identity=identity)
    device = resolve_device(device)
    check_memory(p.shape, backend=settings.backend, device=device.type, limit=settings.max_memory)
    model = StressModel(p, device=device, backend=settings.backend)
    start = p.start if p.formulation == "volume" else None
    x = model.initial() if start is None else torch.full_like(model.initial(), start)
    x.requires_grad_(True)
    opt = MMA([x], lower=0.0, upper=1.0, move=p.move, asyinit=0.2, asyincr=1.2, asydecr=0.7)
    functions = StressFunctions(model, x)
    run_state = {"history": {k: [] for k in HISTORY}, "steps": 0, "iterations": 0,
                 "corrections": [], "settled": False}  # fmt: skip
    saved = ckpt.load()
    if saved is not None:
        with torch.no_grad():
            x.copy_(saved["x"].to(x))
        opt.load_state_dict(saved["optimizer"])
        functions.load_state_dict(saved["functions"])
        model.projection.beta = saved["beta"]
        model.sigma_limit = saved["sigma_limit"].to(model.sigma_limit)
        run_state = saved["run"]
    history = run_state["history"]

    def snapshot():
        return {
            "x": x.detach().cpu().clone(),
            "optimizer": opt.state_dict(),
            "functions": functions.state_dict(),
            "beta": model.projection.beta,
            "sigma_limit": model.sigma_limit.cpu().clone(),
            "run": run_state,
        }

    def converged() -> bool:
        ok = history["change"][-1] <= p.tol and model.projection.beta >= p.beta_max
        return ok and history["max_stress_ratio"][-1] <= 1 + p.tol_stress

    def iterate(max_steps: int) -> bool:
        """Steps until ``max_steps`` steps in all or convergence; returns convergence."""
        done = False
        while run_state["steps"] < max_steps and not done:
            for _ in range(p.mma_per_step):
                before = x.detach().clone()
                opt.step(functions.closure)
                run_state["iterations"] += 1
                change = float((x.detach() - before).abs().mean())
                last = functions.last
                for key in HISTORY[:4]:
                    history[key].append(last[key])
                history["change"].append(change)
                history["beta"].append(model.projection.beta)
                functions.after_iteration()
                bar.update(1)
                bar.set_postfix(V=f"{last['volume_fraction']:.3f}",
                                s=f"{last['max_stress_ratio']:.3f}", refresh=False)  # fmt: skip
                if callback is not None:
                    info = dict(last, change=change)
                    callback(run_state["iterations"], model.physical(x.detach())[0], info)
                done = converged()
                if done:
                    break
            run_state["steps"] += 1
            functions.after_step()
            if run_state["steps"] % p.beta_every == 0:
                model.projection.beta = min(model.projection.beta + p.beta_step, p.beta_max)
            last = done or run_state["steps"] == max_steps
            ckpt.step(run_state["iterations"], snapshot, last=last)
        return done

    total = (p.max_steps + p.corrections * p.correction_steps) * p.mma_per_step
    bar = tqdm(total=total, initial=run_state["iterations"], disable=not settings.progress,
               file=sys.stderr, desc=p.name, leave=False)  # fmt: skip
    with ckpt.guard(), bar:
        if not run_state["corrections"]:
            run_state["settled"] = iterate(p.max_steps)
        while model.projection.beta >= p.beta_max and len(run_state["corrections"]) < p.corrections:
            with torch.no_grad():
                check = model.contour(model.physical(x)[0], p.threshold)
            if check["max_von_mises"] <= p.sigma_allow * (1 + p.tol_threshold):
                break
            cells = model.correct(check)
            run_state["corrections"].append({
                "max_von_mises_contour": check["max_von_mises"],
                "volume_fraction": history["volume_fraction"][-1],
                "max_stress_ratio": history["max_stress_ratio"][-1],
                "cells": cells, "lowest_limit": float(model.sigma_limit.min()),
            })  # fmt: skip
            steps = run_state["steps"] + p.correction_steps
            run_state["settled"] = iterate(steps) or run_state["settled"]
    result = _result(model, x, settings, run_state, ckpt)
    return finish(result, out)


def _result(model, x, settings, run_state, ckpt) -> StressResult:
    p = model.problem
    it = run_state["iterations"]
    with torch.no_grad():
        state = model.analyse(x.detach())
        x_phys = state["x_phys"]
        relaxed = torch.full_like(x_phys, float("nan"))
        ratio, eta = model.stress_ratios(state)
        relaxed[model.stressed] = eta * ratio * p.sigma_allow
    check = model.thresholded(x_phys, p.threshold)
    outline = model.contour(x_phys, p.threshold)
    within = lambda c: c["max_von_mises"] <= p.sigma_allow * (1 + p.tol_threshold)  # noqa: E731
    shape = tuple(p.shape)
    grid = lambda t: t.detach().cpu().numpy().reshape(shape)  # noqa: E731
    timings = {"total_s": ckpt.elapsed, "per_iteration_s": ckpt.elapsed / max(it, 1)}
    return StressResult(
        problem=p,
        settings=settings,
        density=grid(x_phys),
        von_mises=grid(relaxed),
        thresholded_density=grid(check["density"]),
        thresholded_von_mises=grid(check["von_mises"]),
        max_von_mises=float(np.nanmax(grid(relaxed))),
        max_von_mises_thresholded=check["max_von_mises"],
        volume_fraction=float(model._volume_fraction(x_phys)),
        volume_fraction_thresholded=check["volume_fraction"],
        contour_density=grid(outline["density"]),
        contour_von_mises=grid(outline["von_mises"]),
        max_von_mises_contour=outline["max_von_mises"],
        volume_fraction_contour=outline["volume_fraction"],
        compliance=float(state["compliance"]),
        history=run_state["history"],
        steps=run_state["steps"],
        iterations=it,
        converged=run_state["settled"],
        thresholded_within_limit=within(check),
        contour_within_limit=within(outline),
        corrections=run_state["corrections"],
        lowest_limit=float(model.sigma_limit[model.stressed].min()),
        timings=timings,
        anchors=grid(model.anchors()),
        outside=grid(~model.inside),
        cell_size=model.grid.cell_size,
        origin=model.grid.origin,
        resumed_from=ckpt.resumed_from,
    )
