"""What a stress run produced, its result directory record and its pictures."""

from __future__ import annotations

import dataclasses
import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..result import Result, write_atomic
from .problem import Problem, Settings


@dataclass(frozen=True)
class StressResult:
    """What a stress run produced.

    Attributes
    ----------
    problem, settings : what was solved, and how.
    density : grid-shaped physical densities in [0, 1], indexed ``[ix, iy(, iz)]``.
    von_mises : grid-shaped relaxed von Mises stress η(ρ) σ_vm of the final design (NaN where
        no stress is measured: outside the domain, passive void).
    thresholded_density, thresholded_von_mises : the design thresholded at
        ``problem.threshold`` (1 solid, 0 void) and the von Mises stress of its solid cells
        from a fresh solve (NaN elsewhere).
    contour_density, contour_von_mises : the smooth outline of the design at
        ``problem.threshold`` as area (volume) fractions per cell, and the von Mises stress of
        the cells at least half inside it from a fresh solve (NaN elsewhere), by
        :func:`~designs.stress.contour_stress`: the check without the voxels' staircase.
    max_von_mises, max_von_mises_thresholded, max_von_mises_contour : their maxima.
    volume_fraction, volume_fraction_thresholded, volume_fraction_contour : of the domain.
    compliance : of the final relaxed design.
    history : per MMA iteration: ``objective``, ``volume_fraction``, ``max_stress_ratio``
        (largest relaxed stress over σ_lim), ``compliance``, ``change`` (mean density change),
        ``beta``.
    steps, iterations, converged : steps and MMA iterations done; whether the design
        settled (mean change ≤ tol, relaxed stress ≤ (1 + tol_stress) times the limit, β at
        its maximum).
    thresholded_within_limit, contour_within_limit : whether the thresholded design's (the
        outline's) stress is within (1 + tol_threshold) σ_lim.
    corrections : one entry per lowering of local limits (see
        :meth:`~designs.stress.StressModel.correct`): the outline's ``max_von_mises_contour``
        that called for it, the relaxed design's
        ``volume_fraction`` and ``max_stress_ratio`` then, the ``cells`` whose limit fell, and
        the ``lowest_limit`` after it.
    lowest_limit : the lowest limit a cell's relaxed stress was held to at the end (σ_lim
        unless corrected).
    timings : ``total_s`` (resumed runs included) and ``per_iteration_s``.
    anchors, outside : grid-shaped bool: cells touching a support or a load; cells outside
        the domain.
    cell_size, origin : (dim,) model units.
    resumed_from : the checkpoint's MMA iteration when the run resumed, else None.
    path, files : the result directory and its files, when ``out`` was given.
    """

    problem: Problem
    settings: Settings
    density: np.ndarray
    von_mises: np.ndarray
    thresholded_density: np.ndarray
    thresholded_von_mises: np.ndarray
    max_von_mises: float
    contour_density: np.ndarray
    contour_von_mises: np.ndarray
    max_von_mises_thresholded: float
    max_von_mises_contour: float
    volume_fraction: float
    volume_fraction_thresholded: float
    volume_fraction_contour: float
    compliance: float
    history: dict
    steps: int
    iterations: int
    converged: bool
    thresholded_within_limit: bool
    contour_within_limit: bool
    corrections: list
    lowest_limit: float
    timings: dict
    anchors: np.ndarray
    outside: np.ndarray
    cell_size: tuple
    origin: tuple
    resumed_from: int | None = None
    path: Path | None = None
    files: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """Final scalars: ``volume_fraction``, ``max_von_mises`` (relaxed design),
        ``max_von_mises_thresholded`` (fresh solve of the thresholded design),
        ``volume_fraction_thresholded``, ``thresholded_within_limit``, the same three of the
        smooth outline (``max_von_mises_contour``, ...), ``sigma_allow``,
        ``lowest_limit`` and ``corrections`` (see the attributes), ``compliance``,
        ``iterations``, ``converged``, ``time_s``."""
        return {
            "volume_fraction": self.volume_fraction,
            "max_von_mises": self.max_von_mises,
            "max_von_mises_thresholded": self.max_von_mises_thresholded,
            "volume_fraction_thresholded": self.volume_fraction_thresholded,
            "thresholded_within_limit": self.thresholded_within_limit,
            "max_von_mises_contour": self.max_von_mises_contour,
            "volume_fraction_contour": self.volume_fraction_contour,
            "contour_within_limit": self.contour_within_limit,
            "sigma_allow": self.problem.sigma_allow,
            "lowest_limit": self.lowest_limit,
            "corrections": len(self.corrections),
            "compliance": self.compliance,
            "iterations": self.iterations,
            "converged": self.converged,
            "time_s": self.timings["total_s"],
        }

    def to_result(self) -> Result:
        """The result directory's record (``docs/results.md``)."""
        summary = self.summary()
        return Result(
            design="stress",
            density=self.density,
            cell_size=self.cell_size,
            origin=self.origin,
            problem=self.problem.to_dict(),
            settings={**dataclasses.asdict(self.settings), "resumed_from": self.resumed_from},
            summary={k: v for k, v in summary.items() if k != "time_s"},
            history={**self.history, "corrections": self.corrections},
            timings=self.timings,
            anchors=self.anchors,
            passive_void=self.outside,
            fields={
                "von_mises": np.nan_to_num(self.von_mises),
                "thresholded_density": self.thresholded_density,
                "thresholded_von_mises": np.nan_to_num(self.thresholded_von_mises),
                "contour_density": self.contour_density,
                "contour_von_mises": np.nan_to_num(self.contour_von_mises),
            },
            field_descriptions={
                "von_mises": "relaxed von Mises stress per cell (0 where not measured)",
                "thresholded_density": f"the design thresholded at {self.problem.threshold}",
                "thresholded_von_mises": "von Mises stress of the thresholded design's solid "
                "cells by a fresh solve (0 elsewhere)",
                "contour_density": "area (volume) fraction of each cell inside the design's "
                f"smooth outline at {self.problem.threshold}",
                "contour_von_mises": "von Mises stress of the outlined part by a fresh solve, "
                "at cells at least half inside it (0 elsewhere)",
            },
        )

    def outputs(self) -> dict:
        """The pictures beside result.npz/json: design.png and stress.png."""
        if not self.settings.plot:
            return {}
        return {
            "design.png": lambda path: write_atomic(path, design_png(self)),
            "stress.png": lambda path: write_atomic(path, stress_png(self)),
        }


def _plane(a: np.ndarray) -> np.ndarray:
    """A 2D field as it is; a 3D field's middle slice through z."""
    return a if a.ndim == 2 else a[:, :, a.shape[2] // 2]


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()


def design_png(result: StressResult) -> bytes:
    """The density as a grey image (2D; the middle z slice in 3D), the cells outside the
    domain tinted so its outline shows, as PNG bytes."""
    import matplotlib
    from matplotlib.figure import Figure

    d = np.ma.masked_where(_plane(result.outside), _plane(result.density))
    cmap = matplotlib.colormaps["gray_r"].with_extremes(bad="#dbe4ee")
    fig = Figure(figsize=(5, 5 * d.shape[1] / d.shape[0]), layout="constrained")
    ax = fig.subplots()
    ax.imshow(d.T, origin="lower", cmap=cmap, vmin=0, vmax=1, interpolation="nearest")
    ax.set_axis_off()
    return _png(fig)


def stress_png(result: StressResult) -> bytes:
    """Three panels with one colour bar: the relaxed von Mises stress of the design, and the
    stress of the thresholded voxels and of the smooth outline by fresh solves, in units of
    σ_lim."""
    from matplotlib.figure import Figure

    limit = result.problem.sigma_allow
    relaxed = np.where(_plane(result.density) >= 0.05, _plane(result.von_mises), np.nan)
    panels = [
        (relaxed / limit, "relaxed design (ρ ≥ 0.05)", result.max_von_mises),
        (
            _plane(result.thresholded_von_mises) / limit,
            "thresholded voxels",
            result.max_von_mises_thresholded,
        ),
        (_plane(result.contour_von_mises) / limit, "smooth outline", result.max_von_mises_contour),
    ]
    nx, ny = panels[0][0].shape
    fig = Figure(figsize=(14, 4.3 * ny / nx + 0.7), layout="constrained")
    axes = fig.subplots(1, 3)
    for ax, (field_, title, peak) in zip(axes, panels, strict=True):
        image = ax.imshow(
            field_.T, origin="lower", cmap="turbo", vmin=0, vmax=1.1, interpolation="nearest"
        )
        ax.set_title(f"{title}: max {peak / limit:.3f} σ_lim")
        ax.set_axis_off()
    fig.colorbar(image, ax=axes, label=f"von Mises / σ_lim (σ_lim = {limit:g})", shrink=0.85)
    return _png(fig)
