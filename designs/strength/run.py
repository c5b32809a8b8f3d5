"""``run(problem, settings)``: the least mass of a hollowed closed surface under a stress bound,
with the subspace projection optimizer (BFGS on the penalty objective, Musialski et al. 2016,
§6.3), checkpointed at its outer iterations."""

from __future__ import annotations

import torch

from torchfem.devices import resolve_device
from torchfem.errors import TorchFEMError
from torchfem.optim.subspace import PropertyMinimizer

from ..checkpoint import Checkpoints
from ..mass.shell import OffsetShell
from ..property_loop import restore, run_minimizer
from ..result import finish, output_dir
from .model import StrengthModel, StrengthProperties
from .problem import Problem, Settings
from .result import StrengthResult


def build(problem: Problem) -> tuple[StrengthModel, torch.Tensor]:
    """The :class:`StrengthModel` of ``problem`` with its shell's clamp centred on the start,
    and the start's wall (n,) (model units): ``problem.wall`` everywhere, lowered where a vertex
    has less room (to 90 % of the way from min_wall to its largest wall)."""
    shell = OffsetShell(problem.surface(), problem.n_harmonics, problem.min_wall_or_default,
                        problem.max_fraction)  # fmt: skip
    lo, hi = shell.clamp.lower, shell.clamp.upper
    w0 = torch.minimum(torch.full_like(lo, problem.wall), lo + 0.9 * (hi - lo))
    shell.shift = shell.clamp.inverse(w0)
    return StrengthModel(shell, problem), w0


def uniform_valid_wall(model: StrengthModel, iterations: int = 10) -> float | None:
    """The thinnest uniform wall t (model units) whose max J₂/κ² is at most 1 − ε, by bisection
    between min_wall and the largest room: the wall is min(t, room_i) at each vertex, as for the
    start (a vertex near a thin spot or a sharp rim has less room than t). None when even the
    thickest walls are overstressed."""
    upper = model.shell.clamp.upper * (1 - 1e-6)
    lo = float(model.shell.clamp.lower.max())
    hi = float(upper.max())

    def valid(t):
        with torch.no_grad():
            wall = torch.minimum(torch.full_like(upper, t), upper)
            return float(model.stress_ratio(wall).max()) <= model.ratio_max

    if not valid(hi):
        return None
    if valid(lo):
        return lo
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if valid(mid) else (mid, hi)
    return hi


def thicken_to_valid(model: StrengthModel, wall: torch.Tensor, iterations: int = 10):
    """The least uniform thickening w (1 + s) (clipped to each vertex's largest wall) that makes
    ``wall`` (n,) valid, by bisection on s; ``wall`` itself when it is valid, None when even the
    largest walls are not. The penalty's minimum lies a little above J_max, so the optimizer's
    last iterate usually needs a percent or two."""
    upper = model.shell.clamp.upper * (1 - 1e-6)

    def thick(s):
        return torch.minimum(wall * (1 + s), upper)

    def valid(s):
        with torch.no_grad():
            return float(model.stress_ratio(thick(s)).max()) <= model.ratio_max

    if valid(0.0):
        return wall
    hi = float((upper / wall).max()) - 1
    if not valid(hi):
        return None
    lo = 0.0
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if valid(mid) else (mid, hi)
    return thick(hi)


def run(
    problem: Problem,
    settings: Settings | None = None,
    *,
    out=None,
    resume: bool = False,
    callback=None,
    device=None,
) -> StrengthResult:
    """Thin and thicken the walls of ``problem.shape`` for the least mass whose J₂ stays below
    (1 − ε) κ² at every node of every element, and return a :class:`StrengthResult`.

    Parameters
    ----------
    problem : the :class:`~designs.strength.Problem`.
    settings : optimizer, checkpoint and output :class:`~designs.strength.Settings`.
    out : result directory: checkpoints during the run, and ``result.npz``, ``result.json``,
        ``shape.stl`` (outer and inner surface, mm) and ``stress.png`` at the end.
    resume : continue from ``out/checkpoint.pt`` (same problem and settings; budgets may
        differ); the run ends bit for bit where the uninterrupted one ends.
    callback : ``callback(iteration, alpha, info)`` after every outer iteration (``info``:
        ``objective``, ``properties``, ``evaluations``).
    device : the CPU (None or ``"cpu"``).

    Notes
    -----
    The penalty objective's minimum lies slightly above J_max, so the optimizer's last iterate is
    thickened uniformly by the least factor that makes it valid (:func:`thicken_to_valid`, a
    percent or two); the result is the lighter of that and the lightest valid design among all
    evaluated. When neither exists the result is the last iterate, and the summary's ``valid``
    is False with a ``message`` saying so.

    Examples
    --------
    >>> from designs.strength import Problem, Settings, run, tube
    >>> p = Problem(shape=tube(100, 10, 10, 6), n_harmonics=6, wall=0.5, force=[0, 0, -100.0],
    ...             support_box=[-1, -11, -11, 10, 11, 11], load_box=[90, -11, -11, 101, 11, 11])
    >>> s = run(p, Settings(progress=False, max_evals=15)).summary()
    >>> s["max_ratio_initial"] > s["ratio_max"], s["valid"], s["mass_kg"] < s["mass_uniform_kg"]
    (True, True, True)
    """
    settings = Settings() if settings is None else settings
    if not isinstance(problem, Problem) or not isinstance(settings, Settings):
        raise TorchFEMError("run needs a designs.strength.Problem and Settings")
    if resolve_device(device).type != "cpu":
        raise TorchFEMError(f"strength designs run on the CPU, not {device!r}")
    out = output_dir(out)
    identity = {"problem": problem.record(), "settings": settings.identity()}
    ckpt = Checkpoints(out, every=settings.checkpoint_every, resume=resume, identity=identity)
    saved = ckpt.load()
    model, w0 = build(problem)
    shell = model.shell
    with torch.no_grad():
        ratio0 = model.stress_ratio(w0)
        m0 = float(model.mass(w0))
        penalty0 = float(model.penalty(ratio0))
    uniform = uniform_valid_wall(model)
    props = StrengthProperties(model, m0)
    a0 = torch.zeros(shell.n_params, dtype=torch.float64)
    opt = PropertyMinimizer(
        props, a0, objective=props.objective(problem.weights),
        scales=[1.0, max(penalty0, 1e-6)], method="qn", subspace=settings.subspace,
        tau=settings.tau, tol=settings.tol, gtol=settings.gtol, max_evals=settings.max_evals,
        max_outer=settings.max_outer, recentre=shell.recentre,
    )  # fmt: skip
    props.counter = lambda: (opt.ev.n_full, opt.ev.n_sub, ckpt.elapsed)
    restore(saved, opt, shell, props)
    run_minimizer(opt, shell, ckpt, progress=settings.progress, label="strength",
                  callback=callback, extra=props)  # fmt: skip
    sub = opt.result()
    last = shell.wall(sub.x.detach()).detach()
    polished = thicken_to_valid(model, last)
    best = props.best
    candidates = [w for w in (polished, None if best is None else best["wall"]) if w is not None]
    with torch.no_grad():
        masses = [float(model.mass(w)) for w in candidates]
    wall = candidates[masses.index(min(masses))] if candidates else last
    with torch.no_grad():
        ratio = model.stress_ratio(wall)
        mass = float(model.mass(wall))
        m_uniform = None
        if uniform is not None:
            upper = shell.clamp.upper * (1 - 1e-6)
            m_uniform = float(model.mass(torch.minimum(torch.full_like(wall, uniform), upper)))
    result = StrengthResult(
        problem=problem, settings=settings, model=model, wall=wall.numpy(),
        initial_wall=w0.numpy(), initial_ratio=ratio0.numpy(), ratio=ratio.numpy(),
        mass=mass, initial_mass=m0, uniform_wall=uniform, uniform_mass=m_uniform,
        first_valid=props.first_valid, optimizer=sub, iterations=opt.iteration,
        time_s=ckpt.elapsed, resumed_from=ckpt.resumed_from,
    )  # fmt: skip
    return finish(result, out)
