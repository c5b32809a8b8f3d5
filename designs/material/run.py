"""``run(problem, settings)``: material design with checkpoints, and the result of the run."""

from __future__ import annotations

import dataclasses
import sys

import numpy as np
import torch
from scipy.optimize import Bounds
from tqdm.auto import tqdm

from torchfem.errors import TorchFEMError

from ..checkpoint import Checkpoints
from ..result import finish, output_dir
from .adjacency import face_adjacency
from .admm import Admm, Difference, refit_regions, run_l2
from .discrepancy import discrepancy_search
from .fidelity import Fidelity
from .metrics import displacement_errors, modulus_error, quantize
from .problem import Problem
from .result import MaterialResult
from .settings import Settings

_COUNTERS = ("evaluations", "factorizations", "cg_iterations", "cg_solves")


def run(
    problem: Problem,
    settings: Settings | None = None,
    *,
    out=None,
    resume: bool = False,
    callback=None,
    device=None,
) -> MaterialResult:
    """Solve the material-design problem with the problem's regularization.

    Parameters
    ----------
    problem : the :class:`~designs.material.Problem` (with targets).
    settings : optimizer, solver, checkpoint and output :class:`~designs.material.Settings`
        (defaults when None).
    out : result directory: checkpoints go there during the run, and ``result.npz``,
        ``result.json``, ``material.vtu`` (and ``region_<k>.stl``) at the end.
    resume : continue from ``out/checkpoint.pt`` (same problem and settings; the iteration caps
        may differ). An L0 run continues bit for bit where the saved one was; an L2 run restarts
        L-BFGS-B from the saved iterate (its curvature memory is not kept).
    callback : called as ``callback(iteration, E, info)`` after every ADMM (L2: L-BFGS-B)
        iteration, with ``E`` (n_cells,) the moduli in Pa and ``info`` that iteration's
        history entries.
    device : where to compute (a torch device or its name); off the CPU every evaluation runs
        through the core's differentiable solve.

    Returns
    -------
    MaterialResult

    Examples
    --------
    >>> from designs.material import Settings, bar_problem, run
    >>> result = run(bar_problem(), Settings(max_iterations=2, inner_iterations=3,
    ...              progress=False))
    >>> result.iterations, result.eps_u_max < 0.05
    (2, True)
    """
    settings = Settings() if settings is None else settings
    if not isinstance(problem, Problem):
        raise TorchFEMError(f"problem must be a designs.material.Problem, got {problem!r}")
    if device is not None:
        problem = problem.to(_device(device))
    out = output_dir(out)
    ckpt = Checkpoints(
        out,
        every=settings.checkpoint_every,
        resume=resume,
        identity={"problem": problem.digest(), "settings": settings.identity()},
    )
    saved = ckpt.load()
    fid = Fidelity(problem, backend=settings.backend)
    pairs = face_adjacency(problem.mesh)
    loop = _Loop(problem, settings, fid, Difference(pairs, problem.mesh.n_cells), ckpt, saved)
    x0 = loop.start() if saved is None else None
    bar, report = _progress(problem, settings, ckpt.resumed_from or 0, callback)
    try:
        with ckpt.guard():
            if problem.mu_rule == "discrepancy":
                optimize = loop.discrepancy
            else:
                optimize = loop.l2 if problem.regularization == "l2" else loop.l0
            x, iterations, converged, history = optimize(x0, report)
    finally:
        bar.close()
    history["mu_sum"], history["r_p_sum"] = [loop.mu], [loop.r_p]
    result = _result(problem, settings, fid, pairs, x, iterations, converged, history)
    result = dataclasses.replace(
        result, time_s=ckpt.elapsed, resumed_from=ckpt.resumed_from, **loop.counters()
    )
    return finish(result, out)


def _progress(problem, settings, start: int, callback):
    """The progress bar and the function that moves it (and calls ``callback``) after each
    iteration with the scaled moduli ``x``."""
    cap = settings.l2_iterations if problem.regularization == "l2" else settings.max_iterations
    bar = tqdm(
        total=cap,
        initial=start,
        disable=not settings.progress,
        file=sys.stderr,
        desc=problem.name,
        leave=False,
    )

    def report(it, x, info):
        bar.update(1)
        bar.set_postfix(f=f"{info['objective']:.4g}", refresh=False)
        if callback is not None:
            E = torch.as_tensor(x * problem.e_ref, dtype=problem.mesh.dtype)
            callback(it, E.to(problem.mesh.device), info)

    return bar, report


class _Loop:
    """The optimization of one run: the fidelity, the pair differences, the box and the weights
    of the summed objective, and the checkpoints (with what they saved, when resuming)."""

    def __init__(self, problem, settings, fid, D, ckpt, saved):
        self.problem, self.settings, self.fid, self.D = problem, settings, fid, D
        self.ckpt, self.saved = ckpt, saved
        n = problem.mesh.n_cells
        self.lo, self.hi = problem.E_min / problem.e_ref, problem.E_max / problem.e_ref
        self.bounds = Bounds(np.full(n, self.lo), np.full(n, self.hi))
        # the weights of the summed objective (eq. 8) from the problem's (by default mean) ones
        scale = problem.weight_scale(len(D.i))
        self.mu, self.r_p = problem.mu * scale, problem.r_p * scale
        self._before = saved["counters"] if saved is not None else dict.fromkeys(_COUNTERS, 0)

    def counters(self) -> dict:
        """The solver counters of the run, the saved runs' included."""
        return {k: self._before[k] + getattr(self.fid, k) for k in _COUNTERS}

    def start(self) -> np.ndarray:
        """The uniform start: ``E_init``, or the best uniform fit (one solve)."""
        p = self.problem
        x0 = p.E_init / p.e_ref if p.E_init is not None else self.fid.best_uniform()
        return np.full(p.mesh.n_cells, float(np.clip(x0, self.lo, self.hi)))

    def discrepancy_fidelity(self) -> float | None:
        """The scaled fidelity at the discrepancy level τ η (None without a noise level)."""
        p = self.problem
        if not p.noise:
            return None
        return (p.tau * p.noise) ** 2 * self.fid.unit_noise_fidelity

    def l0(self, x0, report, *, checkpoint: bool = True):
        """ADMM, checkpointed after each iteration (``checkpoint``), then the region refit."""
        s, fid, D = self.settings, self.fid, self.D
        saved = None if (self.saved is None or not checkpoint) else self.saved["admm"]
        admm = Admm(
            fid,
            D,
            x0,
            self.bounds,
            self.mu,
            self.r_p,
            s,
            saved,
            discrepancy=self.discrepancy_fidelity(),
        )

        def snapshot():
            return {"admm": admm.state_dict(), "counters": self.counters()}

        while not admm.finished:
            info = admm.step()
            report(admm.it, admm.x, info)
            if checkpoint:
                self.ckpt.step(admm.it, snapshot, last=admm.finished)
        x = admm.x
        self.x_admm = x
        history = {k: list(v) for k, v in admm.history.items()}
        history["fidelity_admm"] = history["fidelity"][-1:]
        if s.refit_iterations > 0:
            x, f_refit, n_merged = refit_regions(fid, D, admm.P, x, self.bounds, s)
            history["fidelity_refit"] = [f_refit]
            history["regions_merged"] = [n_merged]
        return x, admm.it, admm.converged, history

    def l2(self, x0, report, *, checkpoint: bool = True):
        """One L-BFGS-B run, checkpointed after each of its iterations (``checkpoint``)."""

        def on_iteration(state):
            report(state["it"], state["x"], {"objective": state["history"]["objective"][-1]})
            if checkpoint:
                self.ckpt.step(state["it"], lambda: {"l2": state, "counters": self.counters()})

        saved = None if (self.saved is None or not checkpoint) else self.saved["l2"]
        args = (self.fid, self.D, x0, self.bounds, self.mu, self.settings, saved)
        state = run_l2(*args, on_iteration)
        if checkpoint:
            self.ckpt.step(state["it"], {"l2": state, "counters": self.counters()}, last=True)
        x = state["x"]
        self.x_admm = x
        history = {**state["history"], "fidelity": [self.fid.value_and_grad(x)[0]]}
        return x, state["it"], state["converged"], history

    def discrepancy(self, x0, report):
        """μ by the discrepancy principle (:func:`.discrepancy.discrepancy_search`): fits at
        trial μ, each warm-started from the nearest trial's solution and checkpointed when it
        ends (a resumed run replays the finished trials and continues the search); returns the
        chosen trial's fit with the trials in its history (``mu_trials``, ``misfit_trials``,
        ``iterations_trials``)."""
        p, fid = self.problem, self.fid
        scale = p.weight_scale(len(self.D.i))
        done = [] if self.saved is None else list(self.saved["search"])
        finished = []
        fit_one = self.l2 if p.regularization == "l2" else self.l0

        def fit(mu, warm):
            if len(finished) < len(done):  # replay a trial of the checkpoint
                out = done[len(finished)]
                if not np.isclose(out["mu"], mu, rtol=1e-12):
                    raise TorchFEMError("the checkpoint's μ search does not match this run's")
            else:
                self.mu = mu * scale
                start = x0 if warm is None else warm["x_admm"]
                if start is None:  # resumed with the first trial replayed: its solution
                    start = done[0]["x_admm"]
                x, it, conv, history = fit_one(start, report, checkpoint=False)
                f = history.get("fidelity_refit", history["fidelity"])[-1]
                out = dict(
                    mu=mu,
                    misfit=fid.misfit(f),
                    x=x,
                    x_admm=self.x_admm,
                    it=it,
                    converged=conv,
                    history=history,
                )
            finished.append(out)
            state = {"search": finished, "counters": self.counters()}
            self.ckpt.step(len(finished), state)
            return out["misfit"], out

        chosen, trials, outcome = discrepancy_search(fit, p.mu, p.tau * p.noise)
        out = chosen.state
        self.mu = chosen.mu * scale
        history = dict(out["history"])
        history["mu_chosen"] = [chosen.mu]
        history["mu_trials"] = [t.mu for t in trials]
        history["misfit_trials"] = [t.misfit for t in trials]
        history["iterations_trials"] = [t.state["it"] for t in trials]
        history["misfit"] = [out["misfit"]]
        history["discrepancy_level"] = [p.tau * p.noise]
        history["discrepancy_outcome"] = [outcome]
        self.ckpt.step(len(finished), {"search": finished, "counters": self.counters()}, last=True)
        return out["x"], out["it"], out["converged"], history


def _result(problem, settings, fid, pairs, x, iterations, converged, history) -> MaterialResult:
    """The displacements, errors and quantization of the final x."""
    mesh = problem.mesh
    xt = torch.as_tensor(x, dtype=mesh.dtype, device=mesh.device)
    with torch.no_grad():
        u = fid.displacements(xt)
    E = xt * problem.e_ref
    eps_u = tuple(displacement_errors(fid.observed(u), fid.targets))
    eps_E = None if problem.E_true is None else modulus_error(E, problem.E_true.to(E))
    q = quantize(E, pairs, settings.region_tol * problem.e_ref, settings.palette, fid)
    return MaterialResult(
        problem=problem,
        settings=settings,
        E=E,
        u=u,
        eps_u=eps_u,
        eps_E=eps_E,
        quantization=q,
        iterations=int(iterations),
        evaluations=0,
        factorizations=0,
        converged=bool(converged),
        history=history,
    )


def _device(device) -> torch.device:
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        raise TorchFEMError(f"device {device!r} is not a torch device (cpu, cuda, …)") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise TorchFEMError(f"device {device!r} is not available here; use cpu")
    return dev
