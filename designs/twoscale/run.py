"""The optimization loop of the two-scale design: ``run(problem, settings)``.

Zhu et al. (2017) solve eq. 10 (the objective, equilibrium by the adjoint, one ``Φ(p_i) ≤ 0`` per
cell) with Ipopt. Here the per-cell gamut constraints enter an augmented Lagrangian
(:class:`torchfem.stress.AugmentedLagrangian`, as PolyStress does with its local stress
constraints) minimized by MMA for ``mma_per_step`` iterations per multiplier update, and the
mass budget stays MMA's one constraint: MMA's subproblem is dense in the constraints (m × n),
the augmented Lagrangian costs O(n) for any number of cells (docs/twoscale.md has the
measurements, Ipopt included). At the end the properties are moved onto the gamut where the
optimizer left them outside (:meth:`~designs.twoscale.model.TwoScaleModel.feasible`), so every cell
maps to a realizable microstructure, and, with a database, mapped back (§7).
"""

from __future__ import annotations

import sys

import torch
from tqdm.auto import tqdm

from torchfem.devices import resolve_device
from torchfem.errors import TorchFEMError
from torchfem.optim import GCMMA, MMA
from torchfem.stress import AugmentedLagrangian

from ..checkpoint import Checkpoints
from ..resources import check_memory
from ..result import finish, output_dir
from .gamut import AnalyticGamut, Gamut
from .model import TwoScaleModel
from .problem import Problem, Settings
from .result import TwoScaleResult

__all__ = ["TwoScaleFunctions", "resolve_gamut", "run"]

HISTORY = ("objective", "compliance", "target_error", "mass", "max_phi", "change")


def resolve_gamut(problem: Problem):
    """``(gamut, database)`` of ``problem.gamut``: the analytic gamut (no database), or the
    shipped ``"2d-cubic"`` database or a database file with its gamut
    (:func:`~designs.twoscale.sdf.load_gamut`)."""
    name = problem.gamut
    if name == "analytic":
        return AnalyticGamut(problem.exponent, problem.nu), None
    from .database import load_database
    from .sdf import load_gamut

    return load_gamut(name), load_database(name)


class TwoScaleFunctions:
    """The objective and constraints of a two-scale problem as MMA wants them: ``closure()``
    returns ``(f0, [g])`` for the current design and keeps the evaluation in ``last``.

    ``f0`` is the problem's objective (:meth:`TwoScaleModel.objective`) plus, with
    ``constraint = "al"``, the augmented Lagrangian of the gamut constraints (``"projection"``
    needs nothing: the physics sees the design on the gamut); ``g`` is the mass budget
    ``M / volfrac − 1`` when the problem has one.
    """

    def __init__(self, model: TwoScaleModel, x: torch.Tensor):
        self.model, self.x, self.problem = model, x, model.problem
        p = self.problem
        self.al = AugmentedLagrangian(model.n_cells, mu0=p.mu0, mu_max=p.mu_max, alpha=p.al_alpha)
        self.start: dict | None = None  # the first evaluation's terms, the objective's scales
        self.last: dict = {}

    def closure(self):
        m, p = self.model, self.problem
        state = m.evaluate(self.x)
        if self.start is None:
            self.start = {k: float(state[k].detach()) for k in ("compliance", "target_error")
                          if k in state}  # fmt: skip
        f = m.objective(state, self.start)
        f0 = f + self.al(state["phi"]) if p.constraint == "al" else f
        g = [] if p.volfrac is None else [state["mass"] / p.volfrac - 1]
        error = state.get("target_error")
        self.last.update(
            objective=float(f.detach()),
            compliance=float(state["compliance"].detach()),
            target_error=None if error is None else float(error.detach()),
            mass=float(state["mass"].detach()),
            max_phi=float(state["phi"].detach().max()),
            phi=state["phi"].detach(),
        )
        return f0, g

    def after_step(self) -> None:
        if self.problem.constraint == "al":
            self.al.update(self.last["phi"])

    def state_dict(self) -> dict:
        return {"al": self.al.state_dict(), "start": self.start}

    def load_state_dict(self, state: dict) -> None:
        self.al.load_state_dict(state["al"])
        self.start = state["start"]


def run(
    problem: Problem,
    settings: Settings | None = None,
    *,
    gamut: Gamut | None = None,
    database=None,
    out=None,
    resume: bool = False,
    callback=None,
    device=None,
) -> TwoScaleResult:
    """Optimize ``problem`` in property space and map it back to microstructures.

    Parameters
    ----------
    problem : the problem (see :class:`Problem`); ``problem.max_steps`` caps the steps.
    settings : solver, mapping and output :class:`Settings` (defaults when None).
    gamut, database : a :class:`~designs.twoscale.gamut.Gamut` and a database (``nearest``,
        ``voxels``) to use instead of ``problem.gamut``'s (a user's own gamut).
    out : result directory: checkpoints during the run; ``result.npz``, ``result.json``, the
        pictures and the STL files at the end.
    resume : continue from ``out/checkpoint.pt``.
    callback : called as ``callback(iteration, p, info)`` after every MMA iteration (``p`` the
        (n_cells, k) properties).
    device : where to compute (a torch device or its name).

    Examples
    --------
    >>> from designs.twoscale import Settings, cantilever, run
    >>> result = run(cantilever(16, 8, gamut="analytic", max_steps=2), Settings(progress=False))
    >>> result.iterations, result.max_phi <= 0
    (10, True)
    """
    settings = Settings() if settings is None else settings
    p = problem
    if gamut is None:
        gamut, database = resolve_gamut(p)
    if gamut.symmetry not in ("isotropic", "cubic", "orthotropic"):
        raise TorchFEMError(f"unknown gamut symmetry {gamut.symmetry!r}")
    out = output_dir(out)
    identity = {k: v for k, v in p.to_dict().items() if k != "max_steps"}
    ckpt = Checkpoints(out, every=settings.checkpoint_every, resume=resume, identity=identity)
    device = resolve_device(device)
    check_memory(p.shape, backend=settings.backend, device=device.type, limit=settings.max_memory)
    model = TwoScaleModel(p, gamut, device=device, backend=settings.backend)
    x = model.initial().requires_grad_(True)
    opt = (GCMMA if p.optimizer == "gcmma" else MMA)([x], lower=0.0, upper=1.0, move=p.move)
    functions = TwoScaleFunctions(model, x)
    run_state = {"history": {k: [] for k in HISTORY}, "steps": 0, "iterations": 0,
                 "converged": False}  # fmt: skip
    saved = ckpt.load()
    if saved is not None:
        with torch.no_grad():
            x.copy_(saved["x"].to(x))
        opt.load_state_dict(saved["optimizer"])
        functions.load_state_dict(saved["functions"])
        run_state = saved["run"]
    history = run_state["history"]

    def snapshot():
        return {"x": x.detach().cpu().clone(), "optimizer": opt.state_dict(),
                "functions": functions.state_dict(), "run": run_state}  # fmt: skip

    bar = tqdm(total=p.max_steps * p.mma_per_step, initial=run_state["iterations"],
               disable=not settings.progress, file=sys.stderr, desc=p.name,
               leave=False)  # fmt: skip

    def seen():
        """The normalized free properties the physics sees at the current ``x``."""
        with torch.no_grad():
            q = model.properties(x)
            q = model.retract(q)[0] if p.constraint == "projection" else q
        return model.gamut.normalize(q)[:, model.free]

    with ckpt.guard(), bar:
        while run_state["steps"] < p.max_steps and not run_state["converged"]:
            moved = 0.0
            for _ in range(p.mma_per_step):
                before = seen()
                opt.step(functions.closure)
                run_state["iterations"] += 1
                last = functions.last
                change = float((seen() - before).abs().mean())
                for key in HISTORY[:-1]:
                    history[key].append(last[key])
                history["change"].append(change)
                bar.update(1)
                bar.set_postfix(f=f"{last['objective']:.4g}", phi=f"{last['max_phi']:.3g}",
                                refresh=False)  # fmt: skip
                if callback is not None:
                    with torch.no_grad():
                        callback(run_state["iterations"], model.properties(x.detach()),
                                 dict(last, change=change))  # fmt: skip
                moved = max(moved, change)
            # converged: a whole step moved every iteration's design by at most tol
            run_state["converged"] = moved <= p.tol and last["max_phi"] <= p.tol_phi
            run_state["steps"] += 1
            functions.after_step()
            last_step = run_state["converged"] or run_state["steps"] == p.max_steps
            ckpt.step(run_state["iterations"], snapshot, last=last_step)
    result = _result(model, x, settings, run_state, ckpt, functions.start, database)
    return finish(result, out)


def _result(model, x, settings, run_state, ckpt, start, database) -> TwoScaleResult:
    from .mapping import map_back

    p = model.problem
    it = run_state["iterations"]
    with torch.no_grad():
        optimized = model.properties(x.detach())
        if p.constraint == "projection":
            optimized = model.retract(optimized)[0]
        phi_optimized = float(model.phi(optimized).max())
        final = model.feasible(optimized)
        uniform = model.displacements(model.properties(model.initial()))
        u = model.displacements(final)
        phi = model.phi(final)
        compliance = float(model.compliance(u))
        error = float(model.target_error(u)) if p.objective == "target" else None
        mass = float(model.mass(final))
        state = {"compliance": model.compliance(u), "mass": model.mass(final)}
        if error is not None:
            state["target_error"] = model.target_error(u)
        objective = float(model.objective(state, start or {k: float(v) for k, v in state.items()}))
    elapsed = ckpt.elapsed
    mapping = None
    if database is not None and settings.map_back:
        mapping = map_back(final.cpu(), tuple(p.shape), model.gamut, database, settings)
    shape = tuple(p.shape)
    fields = final.cpu().numpy().reshape(*shape, -1)
    return TwoScaleResult(
        problem=p,
        settings=settings,
        property_names=model.gamut.names,
        properties=fields,
        normalized=model.gamut.normalize(final).cpu().numpy().reshape(*shape, -1),
        displacement=u.cpu().numpy().reshape(*model.grid.node_shape, 2),
        displacement_uniform=uniform.cpu().numpy().reshape(*model.grid.node_shape, 2),
        target=model.target.cpu().numpy().reshape(*model.grid.node_shape, 2),
        target_weight=model.weight.cpu().numpy().reshape(*model.grid.node_shape, 2),
        phi=phi.cpu().numpy().reshape(shape),
        objective=objective,
        compliance=compliance,
        target_error=error,
        mass=mass,
        max_phi=float(phi.max()),
        max_phi_optimized=phi_optimized,
        history=run_state["history"],
        steps=run_state["steps"],
        iterations=it,
        converged=run_state["converged"],
        mapping=mapping,
        timings={
            "optimization_s": elapsed,
            "per_iteration_s": elapsed / max(it, 1),
            "mapping_s": None if mapping is None else mapping.time_s,
            "total_s": elapsed + (0.0 if mapping is None else mapping.time_s),
        },
        anchors=_anchors(model).cpu().numpy().reshape(shape),
        cell_size=model.grid.cell_size,
        origin=model.grid.origin,
        resumed_from=ckpt.resumed_from,
    )


def _anchors(model) -> torch.Tensor:
    """Cells with a supported or loaded node."""
    grid = model.grid
    fixed = model.elasticity.fixed.reshape(-1, 2).any(1)
    loaded = model.force.reshape(-1, 2).abs().sum(1) > 0
    return (fixed | loaded)[grid.cells].any(1)
