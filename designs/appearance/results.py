"""What a structure-and-appearance run returns: :class:`AppearanceResult` (2D) and
:class:`PlanesResult` (interleaved planes), each with ``summary()``, ``to_result()`` (the result
directory's record, ``docs/results.md``) and ``outputs()`` (the PNG and the laser-cut files,
through :mod:`fabrication`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..result import Result, write_atomic

__all__ = ["AppearanceResult", "PlanesResult"]


def _settings_record(res) -> dict:
    s = res.settings
    return {**dataclasses.asdict(s), "iterations": s.caps, "copt_iterations": s.copt_caps,
            "resumed_from": res.resumed_from}  # fmt: skip


def _cut_files(density, anchors, names, settings) -> dict:
    """Writers of the laser-cut outline of one part in each of ``names`` (threshold 0.5,
    anchored components, bilinear ×2, iso-contour 0.5: Martínez et al. 2015 §6.1, via
    :func:`fabrication.cut_paths`), computed once for all of them."""
    cut: list = []

    def write(path):
        from fabrication import cut_paths, export

        if not cut:
            cut.append(cut_paths(density, anchors, cell_size_mm=settings.cell_size_mm))
        return export(cut[0], path)

    return {name: write for name in names}


@dataclass(frozen=True, kw_only=True)
class _Scores:
    """The fields and scalars both forms report (see :class:`AppearanceResult`)."""

    problem: object
    settings: object
    density: np.ndarray
    density_c_opt: np.ndarray
    compliance: float
    c_opt: float
    c_max: float
    appearance_energy: float
    appearance_energy_c_opt: float
    volume_fraction: float
    c_opt_per_level: list
    c_opt_iterations: list
    history: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    resumed_from: int | None = None
    path: Path | None = None
    files: dict = field(default_factory=dict)
    stress: dict | None = None

    @property
    def compliance_ratio(self) -> float:
        """C / C_opt at the finest level."""
        return self.compliance / self.c_opt

    def _scores(self, iterations) -> dict:
        return {
            "compliance": self.compliance,
            "c_opt": self.c_opt,
            "c_max": self.c_max,
            "compliance_ratio": self.compliance_ratio,
            "alpha": self.settings.alpha,
            "appearance_energy": self.appearance_energy,
            "appearance_energy_c_opt": self.appearance_energy_c_opt,
            "volume_fraction": self.volume_fraction,
            "iterations": iterations,
            **(self.stress or {}),
        }


@dataclass(frozen=True, kw_only=True)
class AppearanceResult(_Scores):
    """What :func:`~designs.appearance.run` returns for a 2D problem. Fields are NumPy
    arrays; densities are (nx, ny), indexed ``[ix, iy]``.

    Attributes
    ----------
    problem, settings : what was solved, and how.
    density, density_c_opt : the result and the plain SIMP optimum (the C_opt shape).
    exemplar : the binary exemplar (1 solid) at the finest level, ``[ix, iy]``.
    matches : (nx, ny, 2) exemplar centre pixel matched by each cell (final measurement).
    passive_solid, passive_void, anchors : (nx, ny) bool; anchors: cells touching a support or
        a load, and the passive solid (what a cut part keeps).
    compliance, c_opt, c_max : the result's compliance, the finest level's C_opt, α C_opt.
    stress : with a stress limit (``problem.sigma_allow``): ``sigma_allow``, ``max_stress``
        (the largest relaxed stress of the result), ``max_stress_thresholded`` (of the result
        thresholded at 0.5, by a fresh solve) and ``volume_fraction_thresholded``; else None.
    appearance_energy, appearance_energy_c_opt : eq. (2) of the result and of the C_opt shape
        against their nearest neighbourhoods.
    volume_fraction : of the result.
    iterations_per_level, c_opt_per_level, c_opt_iterations : per level, coarsest first.
    history : per iteration (all levels in order): ``level``, ``appearance`` (eq. 2),
        ``compliance``, ``compliance_ratio`` (C / C_max of the level), ``volume``,
        ``grad_ratio`` (‖∇A‖ / ‖A‖), and ``max_stress`` (the largest relaxed stress at the
        linearization point) with a stress limit.
    timings : seconds: ``c_opt_s``, ``fem_s``, ``matching_s``, ``appearance_s``,
        ``optimizer_s``, ``measure_s``, ``total_s`` (resumed runs included), and ``fe_solves``.
    resumed_from : the checkpoint's iteration when the run resumed, else None.
    path, files : the result directory and the files written there, when ``out`` was given.
    """

    exemplar: np.ndarray
    matches: np.ndarray
    passive_solid: np.ndarray
    passive_void: np.ndarray
    anchors: np.ndarray
    iterations_per_level: list

    def summary(self) -> dict:
        """The final scalars (the CLI's ``--json`` keys)."""
        return {
            **self._scores(int(sum(self.iterations_per_level))),
            "iterations_per_level": list(self.iterations_per_level),
            "c_opt_per_level": list(self.c_opt_per_level),
            "time_s": self.timings.get("total_s"),
        }

    def to_result(self) -> Result:
        """The result directory's record (design ``"appearance"``)."""
        summary = {k: v for k, v in self.summary().items() if k != "time_s"}
        return Result(
            design="appearance",
            density=self.density,
            cell_size=(1.0, 1.0),
            origin=(0.0, 0.0),
            problem=self.problem.to_dict(),
            settings=_settings_record(self),
            summary=summary,
            history=dict(self.history),
            timings=dict(self.timings),
            seed=self.settings.seed,
            anchors=self.anchors,
            passive_solid=self.passive_solid,
            passive_void=self.passive_void,
            fields={
                "density_c_opt": self.density_c_opt,
                "matches": self.matches.astype(np.int64),
                "exemplar": self.exemplar,
            },
            field_descriptions={
                "density_c_opt": "plain SIMP optimum (the C_opt shape), indexed [ix, iy]",
                "matches": "(nx, ny, 2) exemplar centre pixel [ix, iy] matched by each cell",
                "exemplar": "binary exemplar (1 solid) at the finest level, indexed [ix, iy]",
            },
        )

    def outputs(self) -> dict:
        """``panel.png`` (exemplar | C_opt shape | result) and the laser-cut ``shape.svg`` and
        ``shape.dxf``, as the settings ask."""
        from .output import panel_png

        files = {}
        if self.settings.plot:
            files["panel.png"] = lambda path: write_atomic(path, panel_png(self))
        if self.settings.cut:
            names = ("shape.svg", "shape.dxf")
            files.update(_cut_files(self.density, self.anchors, names, self.settings))
        return files


@dataclass(frozen=True, kw_only=True)
class PlanesResult(_Scores):
    """What :func:`~designs.appearance.run` returns for interleaved planes (NumPy arrays).

    Attributes
    ----------
    problem, settings : what was solved, and how.
    density, density_c_opt : the result and the C_opt shape, one value per mesh cell.
    images, images_c_opt : both planks' (n, h) images ``[i, iz]`` of them.
    anchors : per plank, (n, h) bool: cells at supports, loads or passive solid.
    field3d, anchors3d : the result and the anchors on the enclosing (n, n, h) grid (0 and
        False outside the planks).
    compliance, c_opt, c_max : the 3D compliance, C_opt, α C_opt.
    appearance_energy, appearance_energy_c_opt : Σ over both planks of eq. (2), of the result
        and of the C_opt shape.
    volume_fraction : of the planks' cells.
    iterations, c_opt_per_level, c_opt_iterations : iterations done; C_opt and its MMA
        iterations (one level).
    history, timings, resumed_from, path, files : as :class:`AppearanceResult`.
    """

    images: list
    images_c_opt: list
    anchors: list
    field3d: np.ndarray
    anchors3d: np.ndarray
    iterations: int

    def summary(self) -> dict:
        """The final scalars."""
        return {**self._scores(self.iterations), "time_s": self.timings.get("total_s")}

    def to_result(self) -> Result:
        """The result directory's record (design ``"appearance_planes"``): the density on the
        enclosing (n, n, h) grid."""
        summary = {k: v for k, v in self.summary().items() if k != "time_s"}
        return Result(
            design="appearance_planes",
            density=self.field3d,
            cell_size=(1.0, 1.0, 1.0),
            origin=(0.0, 0.0, 0.0),
            problem=self.problem.to_dict(),
            settings=_settings_record(self),
            summary=summary,
            history=dict(self.history),
            timings=dict(self.timings),
            seed=self.settings.seed,
            anchors=self.anchors3d,
            fields={"plank_a": self.images[0], "plank_b": self.images[1]},
            field_descriptions={
                "plank_a": "plank A's (x-z plane) density image, indexed [ix, iz]",
                "plank_b": "plank B's (y-z plane) density image, indexed [iy, iz]",
            },
        )

    def outputs(self) -> dict:
        """``planes.png`` and each plank's laser-cut outline ``plank_a.svg``,
        ``plank_b.svg``."""
        from .output import planes_png

        files = {}
        if self.settings.plot:
            files["planes.png"] = lambda path: write_atomic(path, planes_png(self))
        if self.settings.cut:
            for name, img, anchors in zip(("plank_a.svg", "plank_b.svg"), self.images,
                                          self.anchors, strict=True):  # fmt: skip
                files.update(_cut_files(img, anchors, (name,), self.settings))
        return files
