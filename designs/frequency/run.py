"""``run(problem, settings)``: tune a plate's or a bell's frequencies with the subspace projection
optimizer, checkpointed at its outer iterations."""

from __future__ import annotations

import numpy as np
import torch

from torchfem.devices import resolve_device
from torchfem.errors import TorchFEMError
from torchfem.optim.subspace import PropertyMinimizer

from ..checkpoint import Checkpoints
from ..property_loop import restore, run_minimizer
from ..result import finish, output_dir
from .model import build_model
from .problem import Problem, Settings
from .properties import FrequencyProperties, check_pairs_locked, frequency_properties
from .result import FrequencyResult


def run(
    problem: Problem,
    settings: Settings | None = None,
    *,
    out=None,
    resume: bool = False,
    callback=None,
    device=None,
) -> FrequencyResult:
    """Tune ``problem``: build its model, optimize its parameters until the counted frequencies
    meet their targets, and return a :class:`FrequencyResult`.

    Parameters
    ----------
    problem : the :class:`~designs.frequency.Problem` (a plate or the bell).
    settings : optimizer, checkpoint and output :class:`~designs.frequency.Settings` (defaults
        when None).
    out : result directory: checkpoints go there during the run (after every outer iteration
        by default), and ``result.npz``, ``result.json``, ``bar.stl`` (``bell.stl``),
        ``spectrum.json``, ``spectrum.png`` and ``sound.wav`` at the end.
    resume : continue from ``out/checkpoint.pt`` (same problem and settings; the evaluation
        budget may differ); the run ends bit for bit where the uninterrupted one ends.
    callback : called as ``callback(iteration, alpha, info)`` after every outer iteration, with
        ``alpha`` (m,) the parameters (in the current re-centring) and ``info`` holding
        ``objective``, ``properties`` (the counted frequencies, Hz, then the shortfalls) and
        ``evaluations``.
    device : the CPU (None or ``"cpu"``): the eigen-solves are scipy's.

    Examples
    --------
    >>> from designs.frequency import Problem, Settings, run
    >>> result = run(Problem(targets=[900.0], mesh_size=0.02, n_harmonics=4),
    ...              Settings(progress=False))
    >>> result.optimizer.converged, bool(abs(result.rel_errors[0]) < 1e-3)
    (True, True)
    """
    settings = Settings() if settings is None else settings
    if not isinstance(problem, Problem) or not isinstance(settings, Settings):
        raise TorchFEMError("run needs a designs.frequency.Problem and Settings")
    if resolve_device(device).type != "cpu":
        raise TorchFEMError(f"frequency designs run on the CPU (scipy's ARPACK), not {device!r}")
    problem = problem.resolved()
    out = output_dir(out)
    identity = {"problem": problem.to_dict(), "settings": settings.identity()}
    ckpt = Checkpoints(out, every=settings.checkpoint_every, resume=resume, identity=identity)
    saved = ckpt.load()
    model = build_model(problem)
    props = frequency_properties(problem, settings, model)
    if problem.is_bell:
        check_pairs_locked(model, problem, props.extra_modes)
    opt = _minimizer(problem, settings, props)
    restore(saved, opt, model)
    run_minimizer(opt, model, ckpt, progress=settings.progress, label=problem.shape,
                  callback=callback)  # fmt: skip
    result = _result(problem, settings, props, opt, ckpt)
    return finish(result, out)


def _minimizer(problem: Problem, settings: Settings, props: FrequencyProperties):
    """The optimizer of the run from its start: α = 0 or uniform in ±start_amplitude."""
    model = props.bar
    if settings.start == "random":
        g = torch.Generator().manual_seed(0 if settings.seed is None else settings.seed)
        a0 = 2 * torch.rand(model.n_params, generator=g, dtype=torch.float64) - 1
        a0 = a0 * settings.start_amplitude
    else:
        a0 = torch.zeros(model.n_params, dtype=torch.float64)
    targets, scales = props.targets_and_scales(problem.targets)
    return PropertyMinimizer(
        props, a0, targets=targets, scales=scales, method=settings.method,
        subspace=settings.subspace, tau=settings.tau, tol=settings.tol,
        max_evals=settings.max_evals, recentre=model.recentre,
    )  # fmt: skip


def _result(problem, settings, props, opt, ckpt) -> FrequencyResult:
    """The spectrum and strike amplitudes of the final design."""
    from .bell import rim_amplitudes
    from .sound import strike_amplitudes

    model, sub = props.bar, opt.result()
    alpha = sub.x
    k = props.n_targets
    n = k + props.extra_modes if problem.is_bell else 3 * k + props.extra_modes
    m = model.modes(alpha, n)
    if problem.is_bell:
        amplitudes = rim_amplitudes(model, m, 0.0)
        kinds = tuple("elastic" for _ in m.kind)
    else:
        lo, hi = model.points.min(0), model.points.max(0)
        point = (lo + hi) / 2 + np.array([0.15 * (hi - lo)[0], 0.0])
        amplitudes = strike_amplitudes(model, alpha, m, point)
        kinds = m.kind
    idx = props.counted(m).numpy()
    freqs = m.frequencies.detach().numpy()
    return FrequencyResult(
        problem=problem, settings=settings, model=model, alpha=alpha,
        thickness=model.thickness(alpha).detach().numpy(), frequencies=freqs, kinds=kinds,
        counted=idx, achieved=freqs[idx], targets=np.asarray(problem.targets, dtype=float),
        amplitudes=amplitudes, optimizer=sub, iterations=opt.iteration, time_s=ckpt.elapsed,
        resumed_from=ckpt.resumed_from,
    )  # fmt: skip
