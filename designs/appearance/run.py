"""Structure and appearance optimization (Martínez et al. 2015 §4): ``run(problem, settings)``.

Minimize the appearance energy under ``C(x) <= α C_opt`` and ``v_min <= V <= v_max`` by
block-coordinate descent that alternates PatchMatch nearest neighbourhoods and one GCMMA density
step (:mod:`~designs.appearance.loop`), over the resolution levels of a 2D problem, or on the
one level of the interleaved planes. C_opt is computed first, per level, by the compliance
design (SIMP, p = 3, MMA, Sigmund's sensitivity filter; §3.1), each level started from the
bilinear upsampling of the previous one (§4, "Multi-resolution").
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass

import numpy as np
import torch

from torchfem.devices import resolve_device
from torchfem.errors import TorchFEMError

from ..checkpoint import Checkpoints
from ..resources import check_memory
from ..result import finish, output_dir
from .energy import binary_appearance_energy, match_counts
from .levels import GridLevel, level_exemplars, level_shapes
from .loop import Clock, LevelLoop
from .matching import (
    ExemplarIndex,
    exact_matches,
    patchmatch,
    random_matches,
    upsample_matches,
)
from .planes import PlanesLevel, PlanesProblem
from .problem import Problem, Settings
from .results import AppearanceResult, PlanesResult

__all__ = ["Reference", "compliance_reference", "run"]

#: settings that change what a run writes, not what it computes (a resume may change them)
_OUTPUT_ONLY = ("checkpoint_every", "progress", "plot", "cut", "cell_size_mm", "max_memory")
_HISTORY = ("level", "appearance", "compliance", "compliance_ratio", "volume", "grad_ratio")


@dataclass(frozen=True)
class Reference:
    """The plain SIMP optimum per level: ``c_opt_per_level`` (coarsest first), the finest
    level's ``density`` ((nx, ny), or one value per mesh cell for the planes) and the MMA
    ``iterations_per_level``."""

    c_opt_per_level: list
    density: np.ndarray
    iterations_per_level: list


def _default_settings(problem) -> Settings:
    return Settings(levels=1) if isinstance(problem, PlanesProblem) else Settings()


def _levels(problem, settings: Settings, device) -> list:
    if isinstance(problem, PlanesProblem):
        if settings.levels != 1:
            raise TorchFEMError(
                f"interleaved planes run on one resolution level, got levels={settings.levels}"
            )
        if settings.weighted_sum is not None:
            raise TorchFEMError(
                "interleaved planes support the constrained form only (weighted_sum=None)"
            )
        return [PlanesLevel(problem, settings, device=device)]
    if not isinstance(problem, Problem):
        raise TorchFEMError(f"expected a Problem or a PlanesProblem, got {type(problem).__name__}")
    if problem.sigma_allow is not None and settings.filter != "none":
        raise TorchFEMError(
            "sigma_allow needs true gradients of the stress constraint, which the sensitivity "
            "filter does not give: use the setting filter = 'none' with it"
        )
    shapes = level_shapes(problem.shape, settings.levels, problem.symmetry)
    return [GridLevel(problem, s, settings, device=device) for s in shapes]


def _c_opt(levels, settings: Settings) -> Reference:
    """C_opt on every level by the compliance design's iterations (MMA, objective c / c_0,
    functions divided by the number of copies) on the level's C_opt domain."""
    from torchfem.optim import MMA

    from ..compliance.run import minimize, new_history

    c_opts, its, x_opt = [], [], None
    for k, level in enumerate(levels):
        domain = level.copt
        if x_opt is None:
            value = min(domain.volfrac, 1.0)
            x0 = torch.full((domain.mesh.n_cells,), value, dtype=domain.mesh.dtype,
                            device=domain.mesh.device)  # fmt: skip
        else:
            x0 = level.upsample(x_opt, levels[k - 1])
        x = domain.design(x0).clamp(0, 1).requires_grad_(True)
        opt = MMA([x], lower=0.0, upper=1.0, move=settings.move_copt)
        n, _ = minimize(
            domain, x, opt, optimizer="mma", max_iter=settings.copt_caps[k],
            tol=settings.copt_tol, history=new_history(domain), state={"scale": None}, scale=1.0,
        )  # fmt: skip
        with torch.no_grad():
            x_opt = domain.full(x)
            c_opts.append(float(domain.compliance(x)))
        its.append(n)
    density = levels[-1].field(x_opt).detach().cpu().numpy()
    return Reference(c_opts, density, its)


def compliance_reference(problem, settings: Settings | None = None, *, device=None) -> Reference:
    """C_opt on every resolution level, to share between runs of one problem (an α sweep, a
    few exemplars): pass it to :func:`run` as ``reference``."""
    settings = _default_settings(problem) if settings is None else settings
    return _c_opt(_levels(problem, settings, resolve_device(device)), settings)


def _measure(x, index, matches, settings, generator, passes=4, jumps=(8, 4, 2, 1)):
    """Eq. (2) of an image against its nearest neighbourhoods (occurrence term off: a pure
    similarity measure): exact nearest neighbours when the brute force is small (at most 2·10⁹
    multiply-adds), else ``passes`` PatchMatch rounds with propagation steps ``jumps`` from
    ``matches``. Returns the energy and the matches."""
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


class _Run:
    """The state of one run: levels, exemplars, C_opt, the level loops and their checkpoints."""

    def __init__(self, problem, settings, ckpt, device, callback):
        self.problem, self.s, self.ckpt, self.callback = problem, settings, ckpt, callback
        dev = torch.empty(0, device=device).device
        if not isinstance(problem, PlanesProblem):  # exemplars first: they fail fast
            self.exemplar, per_level = level_exemplars(problem, settings, dev)
            self.exemplars = [[e] for e in per_level]
        self.levels = _levels(problem, settings, device)
        if isinstance(problem, PlanesProblem):
            self.exemplar = None
            self.exemplars = [self.levels[0].exemplars(settings, dev)]
        self.gen = torch.Generator(device=dev).manual_seed(int(settings.seed))
        self.hist = {k: [] for k in _HISTORY}
        self.sigma_allow = getattr(problem, "sigma_allow", None)
        if self.sigma_allow is not None:
            self.hist["max_stress"] = []
        self.its: list = []
        self.clock = Clock()
        self.level_no, self.saved_loop, self.iteration = 0, None, 0

    def indices(self, k):
        return [ExemplarIndex(e, self.s.delta) for e in self.exemplars[k]]

    def restore(self, saved: dict) -> None:
        self.reference = Reference(**saved["reference"])
        self.c_opt_s = saved["c_opt_s"]
        self.gen.set_state(saved["generator"])
        self.hist, self.its = saved["history"], saved["iterations_per_level"]
        self.clock = Clock(saved["clock"])
        self.level_no, self.saved_loop = saved["level"], saved["loop"]
        self.iteration = self.ckpt.resumed_from

    def snapshot(self, loop: LevelLoop | None) -> dict:
        return {
            "reference": dataclasses.asdict(self.reference),
            "c_opt_s": self.c_opt_s,
            "generator": self.gen.get_state(),
            "history": self.hist,
            "iterations_per_level": self.its,
            "clock": dict(self.clock.t),
            "level": self.level_no,
            "loop": None if loop is None else loop.snapshot(),
        }

    def _loop(self, k, x_prev, matches) -> LevelLoop:
        """Level ``k``'s loop, started from the previous level (or uniform grey and random
        matches) or restored from the checkpoint."""
        s, level = self.s, self.levels[k]
        indices = self.indices(k)
        last = k == len(self.levels) - 1
        c_max = s.alpha * self.reference.c_opt_per_level[k]
        stress = None
        if self.sigma_allow is not None:
            from ..stress.constraint import stress_limit

            stress = stress_limit(level.domain, self.problem)
        loop = LevelLoop(
            level, indices, s, c_max, self.gen, self.clock, self.hist, k,
            cap=s.caps[k], extra=s.feasibility_iterations if last else 0, stress=stress,
        )  # fmt: skip
        if self.saved_loop is not None:
            loop.restore(self.saved_loop)
            self.saved_loop = None
        elif k == 0:
            domain = level.domain
            x0 = torch.full((domain.mesh.n_cells,), min(domain.volfrac, 1.0),
                            dtype=domain.mesh.dtype, device=domain.mesh.device)  # fmt: skip
            sizes = [a * b for a, b in level.image_shapes]
            starts = [random_matches(c, ix, self.gen) for c, ix in zip(sizes, indices, strict=True)]
            loop.start(x0, starts, (8, 4, 2, 1))
        else:
            coarse = self.levels[k - 1]
            x0 = level.upsample(x_prev, coarse)
            up = [
                upsample_matches(m, cs, fs, ix)
                for m, cs, fs, ix in zip(matches, coarse.image_shapes, level.image_shapes,
                                         indices, strict=True)
            ]  # fmt: skip
            loop.start(x0, up, (4, 2, 1))
        return loop

    def appearance(self, bar) -> LevelLoop:
        """Every level's loop, checkpointed after every iteration; returns the finest's."""
        x_prev = matches = None
        for k in range(self.level_no, len(self.levels)):
            self.level_no = k
            loop = self._loop(k, x_prev, matches)
            while not loop.done:
                loop.step()
                self.iteration += 1
                if loop.done:
                    self.its.append(loop.it)
                bar.update(1)
                info = loop.info
                bar.set_postfix(level=k, A=f"{info['appearance']:.5g}",
                                C=f"{info['compliance_ratio']:.4f}", refresh=False)  # fmt: skip
                if self.callback is not None:
                    self.callback(self.iteration, loop.x_full(), dict(loop.info))
                last = loop.done and k == len(self.levels) - 1
                self.ckpt.step(self.iteration, lambda loop=loop: self.snapshot(loop), last=last)
            x_prev, matches = loop.x_full(), loop.matches
        return loop

    def measure(self, loop: LevelLoop) -> dict:
        """The result's and the C_opt shape's energies and the final compliance."""
        fine, s = self.levels[-1], self.s
        indices = self.indices(len(self.levels) - 1)
        x_final = loop.x_full()
        x_opt = torch.as_tensor(self.reference.density).to(x_final).reshape(-1)
        with torch.no_grad():
            C = float(fine.domain.compliance(loop.xd.detach()))
            finals = [
                _measure(img, ix, m, s, self.gen)
                for img, ix, m in zip(fine.images(x_final), indices, loop.matches, strict=True)
            ]
            starts = [
                random_matches(a * b, ix, self.gen)
                for (a, b), ix in zip(fine.image_shapes, indices, strict=True)
            ]
            copt = [
                _measure(img, ix, m, s, self.gen)[0]
                for img, ix, m in zip(fine.images(x_opt), indices, starts, strict=True)
            ]
        measured = {
            "x_final": x_final, "x_opt": x_opt, "compliance": C,
            "energy": sum(a for a, _ in finals), "energy_c_opt": sum(copt),
            "matches": [m for _, m in finals],
        }  # fmt: skip
        if loop.stress is not None:
            from ..compliance.run import stress_report

            measured["stress"] = stress_report(fine.domain, loop.stress, loop.xd.detach())
        return measured


def run(
    problem: Problem | PlanesProblem,
    settings: Settings | None = None,
    *,
    out=None,
    resume: bool = False,
    callback=None,
    device=None,
    reference: Reference | None = None,
) -> AppearanceResult | PlanesResult:
    """Optimize a shape that resembles the problem's exemplar with compliance at most
    ``α C_opt``.

    Parameters
    ----------
    problem : a 2D :class:`Problem` or the interleaved planes' :class:`PlanesProblem`.
    settings : the method's :class:`Settings` (the paper's by default; one level for planes).
    out : result directory: checkpoints go there during the run, and ``result.npz``,
        ``result.json``, the panel PNG and the cut files at the end.
    resume : continue from ``out/checkpoint.pt`` (same problem and settings).
    callback : called as ``callback(iteration, x_full, info)`` after every iteration (all
        levels counted; ``info``: level, iteration of the level, appearance, compliance_ratio,
        volume, GCMMA's inner iterations and evaluations, step_s).
    device : where to compute (a torch device or its name).
    reference : the C_opt solution of :func:`compliance_reference` for the same problem and
        levels, to share it between runs; computed when omitted.

    Returns
    -------
    :class:`AppearanceResult` (2D) or :class:`PlanesResult`.
    """
    from tqdm.auto import tqdm

    settings = _default_settings(problem) if settings is None else settings
    out = output_dir(out)
    identity = {
        "problem": {"type": type(problem).__name__, **problem.to_dict()},
        "settings": {k: v for k, v in settings.to_dict().items() if k not in _OUTPUT_ONLY},
    }
    ckpt = Checkpoints(out, every=settings.checkpoint_every, resume=resume, identity=identity)
    device = resolve_device(device)
    if isinstance(problem, Problem):  # the finest level is the largest
        shape = (problem.nelx, problem.nely)
        check_memory(shape, backend=settings.backend, device=device.type, limit=settings.max_memory)
    state = _Run(problem, settings, ckpt, device, callback)
    saved = ckpt.load()
    if saved is not None:
        state.restore(saved)
    else:
        t0 = time.perf_counter()
        state.reference = reference or _c_opt(state.levels, settings)
        state.c_opt_s = time.perf_counter() - t0
    bar = tqdm(total=sum(settings.caps), initial=state.iteration, disable=not settings.progress,
               file=sys.stderr, desc=problem.name, leave=False)  # fmt: skip
    with ckpt.guard(), bar:
        if saved is None:
            ckpt.step(0, lambda: state.snapshot(None))
        loop = state.appearance(bar)
    t0 = time.perf_counter()
    measured = state.measure(loop)
    timings = dict(
        state.clock.t, c_opt_s=state.c_opt_s, measure_s=time.perf_counter() - t0,
        total_s=ckpt.elapsed,
        fe_solves=sum(lv.domain.solves + lv.copt.solves for lv in state.levels),
    )  # fmt: skip
    result = _result(state, measured, timings, ckpt.resumed_from)
    return finish(result, out)


def _result(state: _Run, m: dict, timings: dict, resumed_from):
    fine, s, ref = state.levels[-1], state.s, state.reference
    cpu = lambda t: t.detach().cpu().numpy()  # noqa: E731
    common = dict(
        problem=state.problem, settings=s, compliance=m["compliance"],
        c_opt=ref.c_opt_per_level[-1], c_max=s.alpha * ref.c_opt_per_level[-1],
        appearance_energy=m["energy"], appearance_energy_c_opt=m["energy_c_opt"],
        volume_fraction=float(m["x_final"].mean()), c_opt_per_level=list(ref.c_opt_per_level),
        c_opt_iterations=list(ref.iterations_per_level), history=state.hist, timings=timings,
        resumed_from=resumed_from, stress=m.get("stress"),
    )  # fmt: skip
    if isinstance(fine, PlanesLevel):
        return PlanesResult(
            density=cpu(m["x_final"]), density_c_opt=cpu(m["x_opt"]),
            images=[cpu(i) for i in fine.images(m["x_final"])],
            images_c_opt=[cpu(i) for i in fine.images(m["x_opt"])],
            anchors=[cpu(a) for a in fine.images(fine.anchors())],
            field3d=cpu(fine.volume_field(m["x_final"])),
            anchors3d=cpu(fine.volume_field(fine.anchors().to(m["x_final"])) > 0),
            iterations=sum(state.its), **common,
        )  # fmt: skip
    grid = lambda t: cpu(fine.field(t))  # noqa: E731
    return AppearanceResult(
        density=grid(m["x_final"]), density_c_opt=grid(m["x_opt"]),
        exemplar=cpu(state.exemplar), matches=cpu(m["matches"][0]).reshape(*fine.shape, 2),
        passive_solid=grid(fine.domain.passive_solid), passive_void=grid(fine.domain.passive_void),
        anchors=grid(fine.anchors()), iterations_per_level=list(state.its), **common,
    )  # fmt: skip
