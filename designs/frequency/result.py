"""What a frequency design produced: :class:`FrequencyResult`, its summary, its record in the
result directory (``docs/results.md``, format version 1) and its files.

A plate's ``density`` is a height map: the thickness over t_max on a grid over the outline's
bounding box (0 outside the outline), so a result reader sees the plate it is cut from; the exact
geometry is in ``nodes``/``faces`` (the closed surface, metres) and ``thickness`` per outline
vertex with ``outline_points``/``outline_triangles``. A bell is a surface, not a plate:
``density`` is one cell over the bounding box holding the solid fraction (as for mass designs).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from torchfem.optim.subspace import SubspaceResult

from ..result import Result
from .bar import ExtrudedBar
from .problem import Problem, Settings
from .sound import spectrum_dict


@dataclass(frozen=True)
class FrequencyResult:
    """Outcome of :func:`~designs.frequency.run`.

    Attributes
    ----------
    problem : the problem solved, its None fields resolved; settings : how it ran.
    model : the tuned model (:class:`~designs.frequency.ExtrudedBar`,
        :class:`~designs.frequency.CageBar` or :class:`~designs.frequency.OffsetSolid`), in the
        parameterization of the last re-centring.
    alpha : (m,) final design parameters.
    thickness : (n,) thickness per outline vertex, the bell's wall per outer vertex (m).
    frequencies : (n_modes,) computed elastic modes (Hz): 3k + extra for plates (the struck
        sound's partials), k + extra for the bell.
    kinds : per mode ``"vertical"`` or ``"other"`` (plates), ``"elastic"`` (bell).
    counted : indices of the counted modes; achieved : their frequencies; targets : in Hz.
    amplitudes : (n_modes,) strike amplitudes: a vertical strike on a plate's top face 15 % of
        its length off centre, a radial strike at the bell's lip.
    optimizer : the optimizer's :class:`~torchfem.optim.SubspaceResult`.
    iterations : outer iterations (steps with ``subspace=False``), resumed runs included.
    time_s : wall-clock seconds (resumed runs included).
    resumed_from : the checkpoint's iteration when the run resumed, else None.
    path, files : the result directory and the files written there, when ``out`` was given.
    """

    problem: Problem
    settings: Settings
    model: ExtrudedBar
    alpha: torch.Tensor
    thickness: np.ndarray
    frequencies: np.ndarray
    kinds: tuple
    counted: np.ndarray
    achieved: np.ndarray
    targets: np.ndarray
    amplitudes: np.ndarray
    optimizer: SubspaceResult
    iterations: int
    time_s: float = 0.0
    resumed_from: int | None = None
    path: Path | None = None
    files: dict = field(default_factory=dict)

    @property
    def rel_errors(self) -> np.ndarray:
        return (self.achieved - self.targets) / self.targets

    def summary(self) -> dict:
        """Final scalars: targets, achieved frequencies and their errors, how the optimizer
        stopped and what it spent, the thickness range, mass and the locked pairs' splits."""
        p, opt = self.problem, self.optimizer
        out = {
            "targets_hz": self.targets.tolist(),
            "achieved_hz": self.achieved.tolist(),
            "rel_errors": self.rel_errors.tolist(),
            "max_rel_error": float(np.abs(self.rel_errors).max()),
            "converged": bool(opt.converged),
            "reason": opt.reason,
            "iterations": self.iterations,
            "steps": opt.iterations,
            "outer_iterations": opt.outer_iterations,
            "n_full_evaluations": opt.n_full,
            "n_subspace_evaluations": opt.n_sub,
            "time_s": self.time_s,
            "thickness_min_m": float(self.thickness.min()),
            "thickness_max_m": float(self.thickness.max()),
            "mass_kg": float(self.model.volume(self.alpha)) * p.density,
            "shape": p.shape,
            "modes": p.modes,
            "param": "wall" if p.is_bell else p.param,
            "lock": [list(pair) for pair in p.lock],
            "n_params": int(self.model.n_params),
        }
        if p.lock:  # the split of each locked pair, Hz (0 when it sounds one tone)
            a = self.achieved
            out["locked_splits_hz"] = [float(a[j] - a[i]) for i, j in p.lock]
        return out

    def to_result(self) -> Result:
        """The result directory's record (see the module docstring)."""
        summary = {k: v for k, v in self.summary().items() if k != "time_s"}
        common = dict(
            design="frequency",
            problem=self.problem.to_dict(),
            settings={**dataclasses.asdict(self.settings), "resumed_from": self.resumed_from},
            summary={**summary, "spectrum": spectrum_dict(self)},
            history={k: list(self.optimizer.history[k]) for k in ("objective", "space")},
            timings={"total_s": self.time_s},
            seed=self.settings.seed,
            length_unit="m",
        )
        if self.problem.is_bell:
            return Result(**common, **_bell_fields(self))
        return Result(**common, **_plate_fields(self))

    def outputs(self) -> dict:
        """The files beside result.npz/json: ``bar.stl`` (``bell.stl``) in mm and
        ``spectrum.json``; with ``settings.sound`` also ``spectrum.png`` and ``sound.wav``
        (2 s for plates, 3 s for the bell)."""
        from torchfem.io import write_atomic

        from .sound import spectrum_png, synthesize, wav_bytes

        bell = self.problem.is_bell
        files = {
            "bell.stl" if bell else "bar.stl": self._write_surface,
            "spectrum.json": lambda path: write_atomic(
                path, json.dumps(spectrum_dict(self), indent=2)
            ),
        }
        if self.settings.sound:
            duration, t60 = (3.0, 3.0) if bell else (2.0, 1.5)
            signal = lambda: synthesize(  # noqa: E731
                self.frequencies, self.amplitudes, duration=duration, t60=t60
            )
            files["spectrum.png"] = lambda path: write_atomic(
                path, spectrum_png(self, self.amplitudes)
            )
            files["sound.wav"] = lambda path: write_atomic(path, wav_bytes(signal()))
        return files

    def _write_surface(self, path) -> None:
        from fabrication import write_surface

        V, F = self.model.surface(self.alpha)
        write_surface(V, F, path, mm_per_unit=1000.0)


def height_map(bar, thickness, cell: float, points=None) -> tuple[np.ndarray, tuple, tuple]:
    """Thickness / t_max on a grid (nx, ny) of ``cell``-sized cells, linear per triangle, over
    the outline triangulation's ``points`` (default ``bar.points``; the deformed ones for a
    cage); returns the grid, the cell size and the origin."""
    from matplotlib.tri import LinearTriInterpolator, Triangulation

    points = bar.points if points is None else points
    lo, hi = points.min(0), points.max(0)
    n = np.maximum(1, np.ceil((hi - lo) / cell).astype(int))
    cx = lo[0] + (np.arange(n[0]) + 0.5) * cell
    cy = lo[1] + (np.arange(n[1]) + 0.5) * cell
    X, Y = np.meshgrid(cx, cy, indexing="ij")
    tri = Triangulation(points[:, 0], points[:, 1], bar.triangles)
    t = LinearTriInterpolator(tri, thickness)(X, Y)
    density = np.ma.filled(t, 0.0) / bar.bounds[1]
    return np.clip(density, 0, 1), (cell, cell), (float(lo[0]), float(lo[1]))


def _plate_fields(result: FrequencyResult) -> dict:
    """The density height map and the fields of a plate's record."""
    bar, alpha = result.model, result.alpha
    V, F = bar.surface(alpha)
    cage = hasattr(bar, "outline_points")
    points = bar.outline_points(alpha).detach().numpy() if cage else bar.points
    density, cell, origin = height_map(bar, result.thickness, result.problem.mesh_size / 2, points)
    fields = {
        "nodes": V,
        "faces": F.astype(np.int64),
        "thickness": result.thickness,
        "outline_points": points,
        "outline_triangles": bar.triangles,
        "alpha": alpha.numpy(),
        "frequencies": result.frequencies,
    }
    desc = {
        "nodes": "closed surface of the bar, vertices (n, 3) in metres",
        "faces": "closed surface triangles (f, 3)",
        "thickness": "thickness per outline vertex (m)",
        "outline_points": "outline triangulation vertices (n, 2), m (deformed, for a cage)",
        "outline_triangles": "outline triangulation (t, 3)",
        "alpha": "design parameters (manifold-harmonic coefficients or cage dofs, m)",
        "frequencies": "computed elastic mode frequencies (Hz)",
    }
    if cage:
        fields["cage"] = bar.cage.numpy()
        fields["deformed_cage"] = bar.deformed_cage(alpha).detach().numpy()
        desc["cage"] = "rest cage polygon (n, 2), m"
        desc["deformed_cage"] = "optimized cage polygon (n, 2), m"
    return dict(density=density, cell_size=cell, origin=origin, fields=fields,
                field_descriptions=desc)  # fmt: skip


def _bell_fields(result: FrequencyResult) -> dict:
    """The one-cell density and the fields of a bell's record: ``nodes``/``faces`` its closed
    surface (outer, inner and lip), ``wall`` the thickness per outer vertex."""
    bell, alpha = result.model, result.alpha
    V, F = bell.surface(alpha)
    lo, hi = V.min(0), V.max(0)
    fraction = float(bell.volume(alpha)) / float(np.prod(hi - lo))
    fields = {
        "nodes": V,
        "faces": F.astype(np.int64),
        "wall": result.thickness,
        "outer_points": bell.points,
        "outer_triangles": bell.triangles,
        "inner_points": bell.inner(alpha).detach().numpy(),
        "alpha": alpha.numpy(),
        "frequencies": result.frequencies,
    }
    desc = {
        "nodes": "closed surface of the bell, vertices (n, 3) in metres",
        "faces": "closed surface triangles (f, 3)",
        "wall": "wall thickness per outer-surface vertex (m)",
        "outer_points": "outer surface vertices (n, 3), m (fixed)",
        "outer_triangles": "outer (and inner) surface triangles (t, 3)",
        "inner_points": "inner surface vertices (n, 3), m (tuned)",
        "alpha": "design parameters (manifold-harmonic coefficients, m)",
        "frequencies": "computed elastic mode frequencies (Hz)",
    }
    return dict(density=np.full((1, 1, 1), fraction), cell_size=tuple((hi - lo).tolist()),
                origin=tuple(lo.tolist()), fields=fields, field_descriptions=desc)  # fmt: skip
