"""The block-coordinate descent of one resolution level (Martínez et al. 2015 §4): PatchMatch on
every image of the level, then one GCMMA step on the densities under ``C <= C_max`` and the
volume bounds. The same loop runs a 2D level (one image: the grid) and the interleaved planes
(two images, one per plank, sharing the crossing cells).

With a stress limit (the problem's ``sigma_allow``) the level's
:class:`~designs.stress.StressConstraint` is one more GCMMA constraint, in both forms; its
normalization moves after every iteration and is part of the level's checkpoint.

The GCMMA functions are divided by the number of mirror copies (the averaged derivatives of
Kosaka & Swan 1999, see :mod:`designs.domain`); the objective is the mean energy per term.
"""

from __future__ import annotations

import time

import torch

from torchfem.optim import GCMMA

from .energy import binary_appearance_energy, match_counts
from .matching import occurrence_map, patchmatch

__all__ = ["Clock", "LevelLoop", "images_energy"]


class Clock:
    """Seconds spent per part of the appearance phase."""

    def __init__(self, t: dict | None = None):
        self.t = dict(t) if t else {}
        for key in ("fem_s", "matching_s", "appearance_s", "optimizer_s"):
            self.t.setdefault(key, 0.0)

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


def images_energy(level, x_full: torch.Tensor, counts, r: float, eps: float) -> torch.Tensor:
    """Σ over the level's images of the regularized energy (eq. 2) of the field ``x_full``
    (n_cells,), from per-image match counts ``[(n1, n_terms), ...]`` (:func:`match_counts`);
    a cell seen by two images (the planks' crossing) gets both gradients."""
    return sum(
        binary_appearance_energy(img, n1, nt, r=r, eps=eps)
        for img, (n1, nt) in zip(level.images(x_full), counts, strict=True)
    )


class LevelLoop:
    """The iterations of one level: :meth:`start` (or :meth:`restore`), then :meth:`step`
    until :attr:`done`.

    Parameters
    ----------
    level : a :class:`~designs.appearance.levels.GridLevel` or a planes level: its ``domain``,
        ``images`` and ``image_shapes``.
    indices : one :class:`~designs.appearance.matching.ExemplarIndex` per image.
    settings : the method's settings; ``cap`` and ``extra``: this level's iteration cap and the
        feasibility iterations allowed after it.
    c_max : the compliance bound of this level.
    generator : PatchMatch's random generator.
    clock, history : timings and the per-iteration lists, shared by all levels.
    number : the level's index (recorded in the history).
    stress : the level's :class:`~designs.stress.StressConstraint` on ``level.domain``, or
        None (no stress limit); with one, ``history`` has a ``max_stress`` list.
    """

    def __init__(self, level, indices, settings, c_max, generator, clock, history, number, *,
                 cap, extra, stress=None):  # fmt: skip
        self.level, self.domain, self.indices, self.s = level, level.domain, indices, settings
        self.c_max, self.gen, self.clock, self.hist = c_max, generator, clock, history
        self.number, self.cap, self.extra = number, cap, extra
        self.stress = stress
        self.state: dict = {}
        self.info: dict = {}

    # ------------------------------------------------------------------ state
    def _optimizer(self) -> GCMMA:
        s = self.s
        return GCMMA(
            [self.xd], lower=0.0, upper=1.0, move=s.move, max_inner=s.max_inner,
            raa_memory=s.raa_memory,
        )  # fmt: skip

    def start(self, x0_full: torch.Tensor, matches: list, jumps) -> None:
        """Begin from the field ``x0_full`` (n_cells,) and per-image ``matches``; ``jumps``
        are the first iteration's propagation steps."""
        self.xd = self.domain.design(x0_full).clamp(0, 1).requires_grad_(True)
        self.opt = self._optimizer()
        self.matches, self.occurrence = list(matches), [None] * len(matches)
        self.jumps, self.it, self.done = tuple(jumps), 0, False

    def snapshot(self) -> dict:
        """What :meth:`restore` needs to continue exactly (CPU tensors)."""
        cpu = lambda t: None if t is None else t.detach().cpu().clone()  # noqa: E731
        saved = {
            "x": cpu(self.xd),
            "optimizer": self.opt.state_dict(),
            "matches": [cpu(m) for m in self.matches],
            "occurrence": [cpu(o) for o in self.occurrence],
            "jumps": self.jumps,
            "it": self.it,
            "done": self.done,
        }
        if self.stress is not None:
            saved["stress"] = self.stress.state_dict()
        return saved

    def restore(self, saved: dict) -> None:
        dev = self.domain.mesh.device
        to = lambda t: None if t is None else t.to(dev)  # noqa: E731
        self.xd = saved["x"].to(device=dev, dtype=self.domain.mesh.dtype).requires_grad_(True)
        self.opt = self._optimizer()
        self.opt.load_state_dict(saved["optimizer"])
        self.matches = [to(m) for m in saved["matches"]]
        self.occurrence = [to(o) for o in saved["occurrence"]]
        self.jumps, self.it, self.done = tuple(saved["jumps"]), saved["it"], saved["done"]
        if self.stress is not None:
            self.stress.load_state_dict(saved["stress"])

    def x_full(self) -> torch.Tensor:
        """The current densities of every cell (n_cells,)."""
        return self.domain.full(self.xd.detach())

    # ------------------------------------------------------------------ one iteration
    def _match(self) -> None:
        s, first = self.s, self.it == 0
        t0 = time.perf_counter()
        for k, img in enumerate(self.level.images(self.x_full())):
            self.matches[k], _ = patchmatch(
                img, self.indices[k], self.matches[k], self.occurrence[k], r=s.r,
                lambda_occ=s.lambda_occ,
                passes=s.first_match_passes if first else s.match_passes,
                jumps=self.jumps if first else (1,), generator=self.gen,
            )  # fmt: skip
            self.occurrence[k] = occurrence_map(self.indices[k], self.matches[k])
        self.clock.add("matching_s", t0)
        t0 = time.perf_counter()
        counts = []
        for k, shape in enumerate(self.level.image_shapes):
            index = self.indices[k]
            n1, nt = match_counts(index.gather_patches, index.rows(self.matches[k]), shape, s.delta)
            counts.append((n1.to(torch.float64), nt.to(torch.float64)))
        self.counts = counts
        self.total = float(sum(nt.sum() for _, nt in counts))
        self.clock.add("appearance_s", t0)

    def energy(self, xd: torch.Tensor) -> torch.Tensor:
        """The GCMMA objective: the energy per term, divided by the number of copies."""
        A = images_energy(self.level, self.domain.full(xd), self.counts, self.s.r, self.s.eps)
        return A * (1.0 / (self.total * self.domain.copies))

    def _objective(self) -> torch.Tensor:
        """The objective alone, without gradients (GCMMA's first check of a candidate)."""
        t0 = time.perf_counter()
        with torch.no_grad():
            A = self.energy(self.xd)
        self.clock.add("appearance_s", t0)
        return A

    def _closure(self):
        xd, s, domain, clock = self.xd, self.s, self.domain, self.clock
        copies = domain.copies
        t0 = time.perf_counter()
        A, gA = _value_and_grad(self.energy, xd)
        clock.add("appearance_s", t0)
        t0 = time.perf_counter()
        C, gC = _value_and_grad(domain.compliance, xd)
        clock.add("fem_s", t0)
        if gA is not None:  # the linearization point of this step
            self.state.update(A=A, gA=gA, C=C)
        volume = [g / copies for g in domain.volume_constraints(xd)]
        if self.stress is not None:
            t0 = time.perf_counter()
            S, gS = _value_and_grad(self.stress, xd)
            clock.add("fem_s", t0)
            if gS is not None:
                self.state["max_stress"] = self.stress.last["max_stress"]
            volume.append(_surrogate(S / copies, None if gS is None else gS / copies, xd))
        if s.weighted_sum is not None:  # eq. (1): A + λ C / C_opt, volume bounds only
            w = s.weighted_sum * s.alpha / (self.c_max * copies)
            objective = _surrogate(A + w * C, None if gA is None else gA + w * gC, xd)
            return objective, volume
        scale = self.c_max * (1 - s.margin) * copies
        g_c = _surrogate(C / scale - 1 / copies, None if gC is None else gC / scale, xd)
        return _surrogate(A, gA, xd), [g_c, *volume]

    def _record(self, t0) -> float:
        """Append this iteration to the history; returns ‖∇A‖ / ‖A‖."""
        hist, st = self.hist, self.state
        norm = self.total * self.domain.copies
        A_val = float(st["A"]) * norm
        ratio = float(torch.linalg.vector_norm(st["gA"])) * norm / max(A_val, 1e-300)
        C = float(st["C"])
        hist["level"].append(self.number)
        hist["appearance"].append(A_val)
        hist["compliance"].append(C)
        hist["compliance_ratio"].append(C / self.c_max)
        hist["volume"].append(float(self.domain.volume_fraction(self.xd.detach())))
        hist["grad_ratio"].append(ratio)
        if self.stress is not None:
            hist["max_stress"].append(st["max_stress"])
        self.info = {
            "level": self.number, "iteration": self.it, "appearance": A_val,
            "compliance_ratio": C / self.c_max, "volume": hist["volume"][-1],
            "inner": self.opt.last.get("inner"), "evaluations": self.opt.last.get("evaluations"),
            "step_s": time.perf_counter() - t0,
        }  # fmt: skip
        if self.stress is not None:
            self.info["max_stress"] = st["max_stress"]
        return ratio

    def _feasible(self) -> bool:
        """C within C_max (1 + 1e-3), the volume bounds within 0.1 % and, with a stress limit,
        the normalized stress constraint within 0.1 %."""
        with torch.no_grad():
            C = float(self.domain.compliance(self.xd))
            g = [float(v) / self.domain.copies for v in self.domain.volume_constraints(self.xd)]
            if self.stress is not None:
                g.append(float(self.stress(self.xd)))
        return C <= self.c_max * (1 + 1e-3) and max(g, default=0.0) <= 1e-3

    def step(self) -> None:
        """One iteration: match, one GCMMA step, record; sets :attr:`done` when the level
        stops (‖∇A‖/‖A‖ < tol, or the cap, extended while the bounds are violated)."""
        s, clock = self.s, self.clock
        t0 = time.perf_counter()
        self._match()
        # the objective is checked alone first (no FE solve) unless it contains the compliance
        # or the loads depend on the design: under self-weight the objective-first order led
        # GCMMA into steps that 10 constraint updates did not make conservative (32x16 arch,
        # cells exemplar: C/C_opt 1.28 against 1.17 with GCMMA's order)
        plain = s.weighted_sum is not None or self.domain.self_weight > 0
        inside = clock.t["fem_s"] + clock.t["appearance_s"]
        t1 = time.perf_counter()
        self.opt.step(self._closure, objective=None if plain else self._objective)
        if self.stress is not None:
            self.stress.update()
        # optimizer time: the step minus the closure's own work (FEM, energy)
        spent = clock.t["fem_s"] + clock.t["appearance_s"] - inside
        clock.t["optimizer_s"] += max(0.0, time.perf_counter() - t1 - spent)
        self.it += 1
        ratio = self._record(t0)
        if ratio < s.tol or (self.it >= self.cap and s.weighted_sum is not None):
            self.done = True
        elif self.it >= self.cap:
            self.done = self.it >= self.cap + self.extra or self._feasible()
