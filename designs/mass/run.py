"""``run(problem, settings)``: hollow a closed surface for a mass objective with the subspace
projection optimizer (BFGS), checkpointed at its outer iterations."""

from __future__ import annotations

import torch

from torchfem.devices import resolve_device
from torchfem.errors import TorchFEMError
from torchfem.optim.subspace import PropertyMinimizer

from ..checkpoint import Checkpoints
from ..property_loop import restore, run_minimizer
from ..result import finish, output_dir
from .problem import Problem, Settings
from .properties import MassProperties
from .result import MassResult
from .shell import OffsetShell


def run(
    problem: Problem,
    settings: Settings | None = None,
    *,
    out=None,
    resume: bool = False,
    callback=None,
    device=None,
) -> MassResult:
    """Hollow ``problem.shape`` for ``problem.objective`` and return a :class:`MassResult`.

    Parameters
    ----------
    problem : the :class:`~designs.mass.Problem`.
    settings : optimizer, checkpoint and output :class:`~designs.mass.Settings` (defaults when
        None).
    out : result directory: checkpoints go there during the run (after every outer iteration
        by default), and ``result.npz``, ``result.json`` and ``shape.stl`` at the end.
    resume : continue from ``out/checkpoint.pt`` (same problem and settings; the budgets may
        differ); the run ends bit for bit where the uninterrupted one ends.
    callback : called as ``callback(iteration, alpha, info)`` after every outer iteration, with
        ``alpha`` (m,) the parameters (in the current re-centring) and ``info`` holding
        ``objective``, ``properties`` and ``evaluations``.
    device : the CPU (None or ``"cpu"``).

    Examples
    --------
    >>> import numpy as np
    >>> from designs.mass import Problem, Settings, run
    >>> r = run(Problem("spin", "top", n_harmonics=8), Settings(progress=False))
    >>> offset = r.summary()["axis_offset"]  # of the centre of mass from the spin axis, mm
    >>> r.optimizer.converged, bool(offset < np.hypot(*r.initial_properties[:2]))
    (True, True)
    """
    settings = Settings() if settings is None else settings
    if not isinstance(problem, Problem) or not isinstance(settings, Settings):
        raise TorchFEMError("run needs a designs.mass.Problem and Settings")
    if resolve_device(device).type != "cpu":
        raise TorchFEMError(f"mass designs run on the CPU, not {device!r}")
    out = output_dir(out)
    identity = {"problem": problem.record(), "settings": settings.identity()}
    ckpt = Checkpoints(out, every=settings.checkpoint_every, resume=resume, identity=identity)
    saved = ckpt.load()
    shell = OffsetShell(problem.surface(), problem.n_harmonics, problem.min_wall,
                        problem.max_fraction)  # fmt: skip
    props = MassProperties(shell, problem)
    a0 = torch.zeros(shell.n_params, dtype=torch.float64)
    phi0 = props(a0).detach()
    opt = PropertyMinimizer(
        props, a0, objective=props.objective(), scales=props.scales, method="qn",
        subspace=settings.subspace, tau=settings.tau, tol=settings.tol, gtol=settings.gtol,
        max_evals=settings.max_evals, max_outer=settings.max_outer, recentre=shell.recentre,
    )  # fmt: skip
    restore(saved, opt, shell)
    run_minimizer(opt, shell, ckpt, progress=settings.progress, label=problem.objective,
                  callback=callback)  # fmt: skip
    sub = opt.result()
    mp = shell.mass_properties(sub.x.detach())
    result = MassResult(
        problem=problem, settings=settings, shell=shell, alpha=sub.x,
        wall=shell.wall(sub.x).detach().numpy(), properties=sub.properties.numpy(),
        initial_properties=phi0.numpy(), center=mp["center"].detach().numpy(),
        volume=float(mp["volume"]), support=props.polygon, optimizer=sub,
        iterations=opt.iteration, time_s=ckpt.elapsed, resumed_from=ckpt.resumed_from,
    )  # fmt: skip
    return finish(result, out)
