"""Structure and appearance optimization (paper 001 §4): minimize the appearance energy under
``C(x) <= α C_opt`` and ``v_min <= V <= v_max``, by block-coordinate descent that alternates
PatchMatch nearest neighbourhoods and one GCMMA density step, over three resolution levels.

C_opt is computed first, per level, by plain SIMP (p = 3) with MMA on the same grids (§3.1,
§4 "Multi-resolution"). Sigmund's sensitivity filter smooths the compliance derivative (§4).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import torch

from torchfem.errors import TorchFEMError
from torchfem.optim import GCMMA, MMA

from .energy import binary_appearance_energy, match_counts
from .exemplars import downsample_exemplar, make_exemplar
from .matching import (
    ExemplarIndex,
    exact_matches,
    occurrence_map,
    patchmatch,
    random_matches,
    upsample_matches,
)
from .model import LevelModel, level_shapes
from .problem import AppearanceProblem

# the objective GCMMA sees: the mean energy per term (in [0, 1]) times this factor
OBJECTIVE_SCALE = 1.0

__all__ = [
    "AppearanceResult",
    "AppearanceSettings",
    "Reference",
    "compliance_optimum",
    "compliance_reference",
    "run",
]


@dataclass(frozen=True)
class AppearanceSettings:
    """Parameters of the method (defaults: the paper's).

    alpha : compliance relaxation, ``C_max = α C_opt`` (α >= 1).
    delta : neighbourhood half-size δ (N = 2δ + 1 = 15).
    r, eps : exponent of the energy and its regularization ε.
    lambda_occ : weight of the occurrence term of the matching.
    levels : resolution levels (grid and exemplar halve per level).
    iterations : iteration caps per level, coarsest first (40, 20, 10).
    tol : stop a level when ‖∇A‖ / ‖A‖ < tol.
    copt_iterations, copt_tol : MMA caps per level and stop on the max density change, for C_opt.
    match_passes, first_match_passes : PatchMatch rounds per iteration / on a level's first
        iteration (which also propagates with jumps 8, 4, 2, 1).
    move, max_inner : GCMMA move limit and inner-iteration cap.
    raa_memory : GCMMA starts each step's curvatures at no less than this fraction of the
        previous step's final ones (Svanberg 2002; 0: from the gradients alone, as ``gcmmasub``),
        see :class:`torchfem.optim.GCMMA`. Off by default: 0.1 saved 20 % of
        the inner iterations on a 96x48 bridge but, at 62k cells, no time and a 10 % higher
        appearance energy (smaller steps).
    move_copt : MMA move limit of the C_opt runs.
    filter : ``"none"`` (default) or ``"sensitivity"``: Sigmund's filter on the compliance
        gradient in the appearance phase, as the paper does. Filtered gradients are not the
        gradients of the values GCMMA checks for conservativeness, which makes its inner loop
        fail and the compliance bound drift (measured: C/C_max up to 2.2 on a 32x16 bridge,
        against <= 1 without); C_opt always uses the filter (SIMP + MMA as in top88).
    feasibility_iterations : extra iterations allowed at the finest level while
        ``C > C_max (1 + 1e-3)`` or a volume bound is violated by more than 0.1 % (0 disables).
    weighted_sum : None (the paper's constrained form), or λ to minimize the linear blend of
        eq. (1) ``A/|A| + λ C/C_opt`` instead, under the volume bounds only (the baseline of
        paper Fig. 5; ``alpha`` is then unused).
    margin : GCMMA's constraint is ``C <= (1 − margin) C_max``; GCMMA approaches the bound from
        the infeasible side, so a small margin makes the final design satisfy ``C <= C_max``.
    seed : seed of the random initial matches and of the random search.
    backend : linear solver backend.
    """

    alpha: float = 1.2
    delta: int = 7
    r: float = 1.2
    eps: float = 1e-4
    lambda_occ: float = 20.0
    levels: int = 3
    iterations: tuple = (40, 20, 10)
    tol: float = 1e-3
    copt_iterations: tuple = (100, 50, 25)
    copt_tol: float = 0.01
    match_passes: int = 1
    first_match_passes: int = 3
    move: float = 0.3
    move_copt: float = 0.2
    max_inner: int = 10
    raa_memory: float = 0.0
    filter: str = "none"
    feasibility_iterations: int = 20
    margin: float = 1e-3
    weighted_sum: float | None = None
    seed: int = 0
    backend: str = "auto"

    def __post_init__(self):
        if not (self.alpha >= 1 and math.isfinite(self.alpha)):
            raise TorchFEMError(f"alpha must be >= 1 (C_max = alpha * C_opt), got {self.alpha}")
        if self.delta < 1:
            raise TorchFEMError(f"delta must be >= 1, got {self.delta}")
        if not (self.r > 1):
            raise TorchFEMError(f"r must be > 1 for a differentiable energy, got {self.r}")
        if self.weighted_sum is not None and not self.weighted_sum >= 0:
            raise TorchFEMError(f"weighted_sum must be >= 0, got {self.weighted_sum}")
        if self.filter not in ("none", "sensitivity"):
            raise TorchFEMError(f"filter must be 'none' or 'sensitivity', got {self.filter!r}")
        if self.eps <= 0 or self.lambda_occ < 0 or not 0 <= self.margin < 0.5:
            raise TorchFEMError("need eps > 0, lambda_occ >= 0 and 0 <= margin < 0.5")
        its = tuple(int(i) for i in self.iterations)
        cits = tuple(int(i) for i in self.copt_iterations)
        if len(its) != self.levels or len(cits) != self.levels or min(its + cits) < 0:
            raise TorchFEMError(
                f"iterations and copt_iterations need {self.levels} non-negative counts, got "
                f"{self.iterations} and {self.copt_iterations}"
            )
        object.__setattr__(self, "iterations", its)
        object.__setattr__(self, "copt_iterations", cits)


@dataclass(frozen=True)
class AppearanceResult:
    """What :func:`run` returns. Fields are on the CPU; densities are (nelx, nely) ``[ix, iy]``.

    ``history`` holds per-iteration lists (all levels, in order): ``level``, ``appearance``
    (eq. 2), ``compliance``, ``compliance_ratio`` (C / C_max of the level), ``volume``,
    ``grad_ratio`` (‖∇A‖ / ‖A‖). ``timings`` holds seconds: ``c_opt_s``, ``fem_s``,
    ``matching_s``, ``appearance_s``, ``optimizer_s``, ``measure_s`` (the final energies of the
    result and of the C_opt shape), ``total_s``, and ``fe_solves``, the number of FE solves
    (C_opt included unless ``reference`` was given).
    """

    problem: AppearanceProblem
    settings: AppearanceSettings
    density: torch.Tensor
    density_c_opt: torch.Tensor
    exemplar: torch.Tensor
    matches: torch.Tensor
    passive_solid: torch.Tensor
    passive_void: torch.Tensor
    anchors: torch.Tensor
    compliance: float
    c_opt: float
    c_max: float
    appearance_energy: float
    appearance_energy_c_opt: float
    volume_fraction: float
    iterations_per_level: list
    c_opt_per_level: list
    history: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)

    @property
    def compliance_ratio(self) -> float:
        """C / C_opt at the finest level."""
        return self.compliance / self.c_opt

    def summary(self) -> dict:
        """The scalar results (the CLI's ``--json`` keys)."""
        return {
            "compliance": self.compliance,
            "c_opt": self.c_opt,
            "c_max": self.c_max,
            "alpha": self.settings.alpha,
            "appearance_energy": self.appearance_energy,
            "appearance_energy_c_opt": self.appearance_energy_c_opt,
            "volume_fraction": self.volume_fraction,
            "iterations_per_level": list(self.iterations_per_level),
            "time_s": self.timings.get("total_s"),
        }


class _Clock:
    def __init__(self):
        self.t = {"fem_s": 0.0, "matching_s": 0.0, "appearance_s": 0.0, "optimizer_s": 0.0}

    def add(self, key, t0):
        self.t[key] += time.perf_counter() - t0


def _value_and_grad(fn, xd):
    """``fn(xd)`` and its gradient in ``xd`` (or the value only when gradients are off)."""
    if not torch.is_grad_enabled():
        return fn(xd), None
    x = xd.detach().requires_grad_(True)
    v = fn(x)
    (g,) = torch.autograd.grad(v, x)
    return v.detach(), g


def _surrogate(value, grad, xd):
    """A tensor equal to ``value`` whose gradient in ``xd`` is ``grad`` (precomputed, timed)."""
    if grad is None:
        return value
    return value + (grad * (xd - xd.detach())).sum()


def compliance_optimum(
    model: LevelModel,
    x0_full: torch.Tensor,
    iterations: int,
    tol: float = 0.01,
    move: float = 0.2,
):
    """Plain SIMP on one level: ``min C(x)`` s.t. the volume bounds, by MMA from ``x0_full``,
    with Sigmund's sensitivity filter (not under self-weight, where it diverges).

    Returns
    -------
    x_full : (n_cells,) optimized densities.
    c : float, its compliance (unfiltered, exact).
    iterations : int, MMA steps taken.
    """
    xd = model.design(x0_full).clamp(0, 1).requires_grad_(True)
    with torch.no_grad():
        c0 = float(model.compliance(model.full(xd)))
    opt = MMA([xd], lower=0.0, upper=1.0, move=move)
    S = model.copies
    # Sigmund's filter assumes ∂C/∂x <= 0; under self-weight the sign is mixed and the filtered
    # step diverges (32x16 arch: fine-level C 1.3e8 with it, 3.5e4 without)
    filtered = model.problem.self_weight == 0

    def closure():
        xf = model.full(xd)
        return model.compliance(xf, filtered=filtered) / (c0 * S), model.volume_constraints(xf)

    done = 0
    for _ in range(iterations):
        opt.step(closure)
        done += 1
        if opt.last["change"] < tol:
            break
    with torch.no_grad():
        xf = model.full(xd)
        c = float(model.compliance(xf, filtered=False))
    return xf.detach(), c, done


@dataclass(frozen=True)
class Reference:
    """Plain SIMP optimum per level: ``c_opt_per_level`` (coarsest first) and the finest
    level's ``density`` (nelx, nely)."""

    c_opt_per_level: list
    density: torch.Tensor
    iterations_per_level: list


def compliance_reference(problem, settings=None, *, device=None, models=None) -> Reference:
    """C_opt on every resolution level by SIMP (p = 3) + MMA, each level started from the
    bilinear upsampling of the previous one (paper §4, "Multi-resolution")."""
    settings = settings or AppearanceSettings()
    if models is None:
        shapes = level_shapes(problem.nelx, problem.nely, settings.levels, problem.symmetry == "x")
        models = [LevelModel(problem, s, device=device, backend=settings.backend) for s in shapes]
    c_opts, its, x_opt = [], [], None
    for k, model in enumerate(models):
        if x_opt is None:
            x0 = torch.full(
                (model.grid.n_cells,), min(problem.vmax, 1.0), dtype=torch.float64,
                device=model.device,
            )  # fmt: skip
        else:
            x0 = model.upsample(x_opt, models[k - 1].shape)
        x_opt, c, n = compliance_optimum(
            model, x0, settings.copt_iterations[k], settings.copt_tol, settings.move_copt
        )
        c_opts.append(c)
        its.append(n)
    return Reference(c_opts, x_opt.reshape(models[-1].shape), its)


def _prepare_exemplar(exemplar, problem, settings, device):
    ex = make_exemplar(exemplar, size=(200, 200), seed=settings.seed)
    ex = ex.to(device=device, dtype=torch.float64)
    N = 2 * settings.delta + 1
    out = []
    for k in range(settings.levels):
        f = 2 ** (settings.levels - 1 - k)
        e = downsample_exemplar(ex, f)
        if min(e.shape) < N:
            raise TorchFEMError(
                f"exemplar {ex.shape[0]}x{ex.shape[1]} downsampled to {e.shape[0]}x{e.shape[1]} "
                f"at resolution level {k} is smaller than the {N}x{N} neighbourhood; use an "
                f"exemplar of at least {N * f}x{N * f} pixels, a smaller delta or fewer levels"
            )
        out.append(e)
    return ex, out


def _measure_appearance(x, index, matches, settings, generator, passes, jumps=(8, 4, 2, 1)):
    """Eq. (2) of a field against its nearest neighbourhoods (occurrence term off: a pure
    similarity measure): exact nearest neighbours when the brute force is small (at most 2·10⁹
    multiply-adds), else ``passes`` PatchMatch rounds with propagation steps ``jumps`` from
    ``matches``."""
    n_centers = index.centers_shape[0] * index.centers_shape[1]
    if x.numel() * n_centers * index.N**2 <= 2e9:
        m, _ = exact_matches(x, index, r=settings.r)
    else:
        m, _ = patchmatch(
            x, index, matches, None, r=settings.r, lambda_occ=0.0, passes=passes,
            jumps=jumps, generator=generator,
        )  # fmt: skip
    n1, nt = match_counts(index.gather_patches, index.rows(m), x.shape, settings.delta)
    return float(binary_appearance_energy(x, n1, nt, r=settings.r, eps=0.0)), m


class _LevelRun:
    """Block-coordinate descent on one resolution level: PatchMatch, then one GCMMA step."""

    def __init__(self, model, index, settings, c_max, gen, clock, hist, progress, level):
        self.model, self.index, self.s = model, index, settings
        self.c_max, self.gen, self.clock = c_max, gen, clock
        self.hist, self.progress, self.level = hist, progress, level
        self.state = {}

    def match(self, xd, matches, occurrence, first, jumps):
        t0 = time.perf_counter()
        s, model = self.s, self.model
        xf = model.full(xd.detach()).reshape(model.shape)
        matches, _ = patchmatch(
            xf, self.index, matches, occurrence, r=s.r, lambda_occ=s.lambda_occ,
            passes=s.first_match_passes if first else s.match_passes,
            jumps=jumps if first else (1,), generator=self.gen,
        )  # fmt: skip
        occurrence = occurrence_map(self.index, matches)
        self.clock.add("matching_s", t0)
        t0 = time.perf_counter()
        n1, nt = match_counts(
            self.index.gather_patches, self.index.rows(matches), model.shape, s.delta
        )
        self.n1, self.nt = n1.to(torch.float64), nt.to(torch.float64)
        self.total = float(self.nt.sum())
        self.clock.add("appearance_s", t0)
        return matches, occurrence

    def energy(self, xd):
        """The GCMMA objective: Ã / (number of terms · S) · OBJECTIVE_SCALE."""
        xs = self.model.full(xd).reshape(self.model.shape)
        A = binary_appearance_energy(xs, self.n1, self.nt, r=self.s.r, eps=self.s.eps)
        return A * (OBJECTIVE_SCALE / (self.total * self.model.copies))

    def objective(self, xd):
        """The objective alone, without gradients (GCMMA's first check of a candidate)."""
        t0 = time.perf_counter()
        with torch.no_grad():
            A = self.energy(xd)
        self.clock.add("appearance_s", t0)
        return A

    def closure(self, xd):
        model, clock, s = self.model, self.clock, self.s
        t0 = time.perf_counter()
        A, gA = _value_and_grad(self.energy, xd)
        clock.add("appearance_s", t0)
        t0 = time.perf_counter()
        filtered = s.filter == "sensitivity"
        C, gC = _value_and_grad(lambda x: model.compliance(model.full(x), filtered=filtered), xd)
        clock.add("fem_s", t0)
        if gA is not None:  # the linearization point of this step
            self.state.update(A=A, gA=gA, C=C)
        volume = model.volume_constraints(model.full(xd))
        if s.weighted_sum is not None:  # eq. (1): A + λ C / C_opt, volume bounds only
            w = s.weighted_sum * s.alpha / (self.c_max * model.copies)
            objective = _surrogate(A + w * C, None if gA is None else gA + w * gC, xd)
            return objective, volume
        scale = self.c_max * (1 - s.margin) * model.copies
        g_c = _surrogate(C / scale - 1 / model.copies, None if gC is None else gC / scale, xd)
        return _surrogate(A, gA, xd), [g_c, *volume]

    def record(self, xd, it, opt, t0):
        model, hist, st = self.model, self.hist, self.state
        norm = self.total * model.copies / OBJECTIVE_SCALE
        A_val = float(st["A"]) * norm
        ratio = float(torch.linalg.vector_norm(st["gA"])) * norm / max(A_val, 1e-300)
        C = float(st["C"])
        hist["level"].append(self.level)
        hist["appearance"].append(A_val)
        hist["compliance"].append(C)
        hist["compliance_ratio"].append(C / self.c_max)
        hist["volume"].append(float(model.volume(model.full(xd.detach()))))
        hist["grad_ratio"].append(ratio)
        if self.progress is not None:
            self.progress({"level": self.level, "iteration": it, "appearance": A_val,
                           "compliance_ratio": C / self.c_max, "volume": hist["volume"][-1],
                           "inner": opt.last.get("inner"),
                           "evaluations": opt.last.get("evaluations"),
                           "step_s": time.perf_counter() - t0})  # fmt: skip
        return ratio

    def optimize(self, x0, matches, jumps, cap, extra):
        """Run until ‖∇A‖/‖A‖ < tol or ``cap`` iterations (plus up to ``extra`` while a bound
        is violated). Returns the full field, the matches and the iteration count."""
        model, s, clock = self.model, self.s, self.clock
        xd = model.design(x0).clamp(0, 1).requires_grad_(True)
        opt = GCMMA(
            [xd], lower=0.0, upper=1.0, move=s.move, max_inner=s.max_inner,
            raa_memory=s.raa_memory,
        )  # fmt: skip
        # the objective is checked alone first (no FE solve) unless it contains the compliance
        # or the loads depend on the design: under self-weight the objective-first order led
        # GCMMA into steps that 10 constraint updates did not make conservative (32x16 arch,
        # cells exemplar: C/C_opt 1.28 against 1.17 with GCMMA's order)
        plain = s.weighted_sum is not None or model.problem.self_weight > 0
        cheap = None if plain else (lambda: self.objective(xd))
        occurrence = None
        it = 0
        while True:
            t0 = time.perf_counter()
            matches, occurrence = self.match(xd, matches, occurrence, it == 0, jumps)
            inside = clock.t["fem_s"] + clock.t["appearance_s"]
            t1 = time.perf_counter()
            opt.step(lambda: self.closure(xd), objective=cheap)
            # optimizer time: the step minus the closure's own work (FEM, energy)
            spent = clock.t["fem_s"] + clock.t["appearance_s"] - inside
            clock.t["optimizer_s"] += max(0.0, time.perf_counter() - t1 - spent)
            it += 1
            ratio = self.record(xd, it, opt, t0)
            if ratio < s.tol:
                break
            if it >= cap and s.weighted_sum is not None:
                break
            if it >= cap:
                with torch.no_grad():
                    xf = model.full(xd)
                    C = float(model.compliance(xf, filtered=False))
                    V = max([float(g) for g in model.volume_constraints(xf)], default=0.0)
                if (C <= self.c_max * (1 + 1e-3) and V <= 1e-3) or it >= cap + extra:
                    break
        return model.full(xd.detach()), matches, it


def run(
    problem: AppearanceProblem,
    exemplar="cells",
    settings: AppearanceSettings | None = None,
    *,
    device=None,
    progress=None,
    reference: Reference | None = None,
) -> AppearanceResult:
    """Optimize a shape that resembles ``exemplar`` with compliance at most ``α C_opt``.

    Parameters
    ----------
    problem : the loading scenario and volume bounds.
    exemplar : a procedural name (``"cells"``, ``"grid"``, ``"sponge"``, ``"web"``), an image
        path or a 2D array ``[ix, iy]`` (see :func:`~designs.appearance.make_exemplar`), at the
        finest resolution.
    settings : method parameters (the paper's by default).
    device : torch device for everything (CPU or CUDA).
    progress : optional callable ``progress(dict)`` called after every iteration.
    reference : the C_opt solution from :func:`compliance_reference` for the same problem and
        levels, to share it between runs (e.g. an α sweep); computed when omitted.

    Returns
    -------
    :class:`AppearanceResult`.
    """
    settings = settings or AppearanceSettings()
    t_start = time.perf_counter()
    clock = _Clock()
    shapes = level_shapes(problem.nelx, problem.nely, settings.levels, problem.symmetry == "x")
    ex_full, exemplars = _prepare_exemplar(exemplar, problem, settings, device)
    dev = ex_full.device
    gen = torch.Generator(device=dev).manual_seed(int(settings.seed))
    models = [LevelModel(problem, s, device=dev, backend=settings.backend) for s in shapes]

    # ---- C_opt per level (multi-resolution SIMP + MMA)
    t0 = time.perf_counter()
    if reference is None:
        reference = compliance_reference(problem, settings, device=dev, models=models)
    c_opts, x_opt = reference.c_opt_per_level, reference.density.reshape(-1).to(dev)
    c_opt_time = time.perf_counter() - t0

    # ---- appearance optimization
    hist = {k: [] for k in ("level", "appearance", "compliance", "compliance_ratio", "volume")}
    hist["grad_ratio"] = []
    its_per_level = []
    x_prev = matches = None
    for k, model in enumerate(models):
        index = ExemplarIndex(exemplars[k], settings.delta)
        shape = model.shape
        c_max = settings.alpha * c_opts[k]
        if x_prev is None:
            x0 = torch.full(
                (model.grid.n_cells,), min(problem.vmax, 1.0), dtype=torch.float64, device=dev
            )
            matches = random_matches(model.grid.n_cells, index, gen)
            jumps = (8, 4, 2, 1)
        else:
            x0 = model.upsample(x_prev, models[k - 1].shape)
            matches = upsample_matches(matches, models[k - 1].shape, shape, index)
            jumps = (4, 2, 1)
        cap = settings.iterations[k]
        extra = settings.feasibility_iterations if k == len(models) - 1 else 0
        ctx = _LevelRun(model, index, settings, c_max, gen, clock, hist, progress, k)
        x_level, matches, it = ctx.optimize(x0, matches, jumps, cap, extra)
        its_per_level.append(it)
        x_prev = x_level

    # ---- final measurements on the finest level
    fine = models[-1]
    index = ExemplarIndex(exemplars[-1], settings.delta)
    t_measure = time.perf_counter()
    with torch.no_grad():
        x_final = x_prev
        C_final = float(fine.compliance(x_final, filtered=False))
        A_final, matches = _measure_appearance(
            x_final.reshape(fine.shape), index, matches, settings, gen, passes=4
        )
        A_copt, _ = _measure_appearance(
            x_opt.reshape(fine.shape), index,
            random_matches(fine.grid.n_cells, index, gen), settings, gen, passes=4,
        )  # fmt: skip
    measure_s = time.perf_counter() - t_measure
    timings = dict(
        clock.t, c_opt_s=c_opt_time, measure_s=measure_s, total_s=time.perf_counter() - t_start,
        fe_solves=sum(getattr(m, "solves", 0) for m in models),
    )  # fmt: skip
    anchors = _anchor_cells(fine)
    return AppearanceResult(
        problem=problem,
        settings=settings,
        density=x_final.reshape(fine.shape).cpu(),
        density_c_opt=x_opt.reshape(fine.shape).cpu(),
        exemplar=ex_full.cpu(),
        matches=matches.reshape(*fine.shape, 2).cpu(),
        passive_solid=fine.passive_solid.reshape(fine.shape).cpu(),
        passive_void=fine.passive_void.reshape(fine.shape).cpu(),
        anchors=anchors.reshape(fine.shape).cpu(),
        compliance=C_final,
        c_opt=c_opts[-1],
        c_max=settings.alpha * c_opts[-1],
        appearance_energy=A_final,
        appearance_energy_c_opt=A_copt,
        volume_fraction=float(x_final.mean()),
        iterations_per_level=its_per_level,
        c_opt_per_level=c_opts,
        history=hist,
        timings=timings,
    )


def _anchor_cells(model: LevelModel) -> torch.Tensor:
    """Cells touching a fixed or loaded node: what a fabricated piece must keep."""
    fe = model.fe
    node_fixed = fe.fixed.view(-1, 2).any(1)
    node_loaded = model.external.view(-1, 2).abs().sum(1) > 0
    keep = node_fixed | node_loaded
    return keep[model.grid.cells].any(1) | model.passive_solid
