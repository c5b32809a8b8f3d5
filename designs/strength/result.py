"""What a strength design produced: :class:`StrengthResult`, its summary, its record in the
result directory (``docs/results.md``, format version 1), its STL and its stress picture.

The hollow solid is a surface pair, not a grid: ``nodes``/``faces`` hold both surfaces (outer,
then inner with faces into the cavity, model units) and ``wall`` the thickness per outer vertex;
``density`` is a single cell over the bounding box holding the solid fraction.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from torchfem.optim.subspace import SubspaceResult

from ..property_loop import optimizer_summary
from ..result import Result
from .model import StrengthModel
from .problem import Problem, Settings


@dataclass(frozen=True)
class StrengthResult:
    """Outcome of :func:`~designs.strength.run`.

    Attributes
    ----------
    problem, settings : what was solved, and how.
    model : the :class:`~designs.strength.StrengthModel` (shell, wedge mesh, loads, supports).
    wall, initial_wall : (n,) wall per outer vertex of the result and of the start (model units).
    ratio, initial_ratio : (n_cells, 15) J₂/κ² at every node of every wedge, result and start.
    mass, initial_mass : kg.
    uniform_wall, uniform_mass : the thinnest valid uniform wall (model units) and its mass
        (kg); None when no uniform wall is valid.
    first_valid : the first valid design met (``mass``, ``max_ratio``, ``n_full``, ``n_sub``,
        ``time_s``: the paper's "until valid"), or None.
    optimizer : the optimizer's :class:`~torchfem.optim.SubspaceResult`.
    iterations : outer iterations (steps with ``subspace=False``), resumed runs included.
    time_s : wall-clock seconds (resumed runs included).
    resumed_from : the checkpoint's iteration when the run resumed, else None.
    path, files : the result directory and the files written there, when ``out`` was given.
    """

    problem: Problem
    settings: Settings
    model: StrengthModel
    wall: np.ndarray
    initial_wall: np.ndarray
    ratio: np.ndarray
    initial_ratio: np.ndarray
    mass: float
    initial_mass: float
    uniform_wall: float | None
    uniform_mass: float | None
    first_valid: dict | None
    optimizer: SubspaceResult
    iterations: int
    time_s: float = 0.0
    resumed_from: int | None = None
    path: Path | None = None
    files: dict = field(default_factory=dict)

    @property
    def valid(self) -> bool:
        """Whether J₂ ≤ (1 − ε) κ² at every node of every element."""
        return bool(self.ratio.max() <= self.model.ratio_max)

    def message(self) -> str:
        """One line on how the design compares with the constraint and the uniform wall."""
        top, bound = float(self.ratio.max()), self.model.ratio_max
        if not self.valid:
            return (
                f"no valid design found: max J2/kappa^2 = {top:.3g} > {bound:.3g}; raise the "
                "evaluation budget, the thickest wall (max_fraction) or lower the load"
            )
        if self.uniform_mass is None:
            return "valid; no uniform wall is valid for this load"
        saving = 1 - self.mass / self.uniform_mass
        if saving <= 0:
            return (
                f"valid, but not lighter than the thinnest valid uniform wall "
                f"({self.uniform_wall:.4g} model units; {-100 * saving:.2g} % heavier)"
            )
        return (
            f"valid, {100 * saving:.1f} % lighter than the thinnest valid uniform wall "
            f"({self.uniform_wall:.4g} model units)"
        )

    def summary(self) -> dict:
        """Final scalars: masses before and after and of the valid uniform wall, the largest
        J₂/κ² before and after, validity, what the optimizer spent (full and subspace
        evaluations, until valid and in all), the walls."""
        opt = self.optimizer
        fv = self.first_valid or {}
        return {
            "valid": self.valid,
            "message": self.message(),
            "mass_initial_kg": self.initial_mass,
            "mass_kg": self.mass,
            "mass_uniform_kg": self.uniform_mass,
            "uniform_wall": self.uniform_wall,
            "lighter_than_uniform": bool(
                self.valid and self.uniform_mass is not None and self.mass < self.uniform_mass
            ),
            "max_ratio_initial": float(self.initial_ratio.max()),
            "max_ratio": float(self.ratio.max()),
            "ratio_max": self.model.ratio_max,
            "max_von_mises_initial_pa": _von_mises(self, self.initial_ratio),
            "max_von_mises_pa": _von_mises(self, self.ratio),
            **optimizer_summary(opt, self.iterations),
            "until_valid_full_evaluations": fv.get("n_full"),
            "until_valid_subspace_evaluations": fv.get("n_sub"),
            "until_valid_time_s": fv.get("time_s"),
            "time_s": self.time_s,
            "n_params": int(self.model.shell.n_params),
            "n_elements": int(self.model.layer.n_cells),
            "wall_min": float(self.wall.min()),
            "wall_max": float(self.wall.max()),
        }

    def surfaces(self):
        """Vertices (2n, 3) (model units) and faces (2f, 3) of the hollow solid, outward."""
        return self.model.surfaces(self.wall)

    def to_result(self) -> Result:
        """The result directory's record (see the module docstring)."""
        V, F = self.surfaces()
        lo, hi = V.min(0), V.max(0)
        volume = self.mass / self.problem.density / self.problem.unit**3
        return Result(
            design="strength",
            density=np.full((1, 1, 1), min(1.0, volume / float(np.prod(hi - lo)))),
            cell_size=tuple((hi - lo).tolist()),
            origin=tuple(lo.tolist()),
            problem=self.problem.record(),
            settings={**dataclasses.asdict(self.settings), "resumed_from": self.resumed_from},
            summary={k: v for k, v in self.summary().items() if not k.endswith("time_s")},
            history={k: list(self.optimizer.history[k]) for k in ("objective", "space")},
            timings={"total_s": self.time_s},
            fields={
                "nodes": V,
                "faces": F.astype(np.int64),
                "wall": self.wall,
                "initial_wall": self.initial_wall,
                "stress_ratio": self.ratio,
                "initial_stress_ratio": self.initial_ratio,
                "support_vertices": self.model.support.astype(np.int64),
                "loaded_faces": self.model.loaded.astype(np.int64),
            },
            field_descriptions={
                "nodes": "vertices of the outer then the inner surface (model units)",
                "faces": "triangles of both surfaces, outward from the solid",
                "wall": "wall thickness per outer vertex (model units)",
                "initial_wall": "the start's wall thickness per outer vertex (model units)",
                "stress_ratio": "J2/kappa^2 at the 15 nodes of each wedge (one per outer face)",
                "initial_stress_ratio": "J2/kappa^2 of the start, as stress_ratio",
                "support_vertices": "outer vertices clamped through the wall",
                "loaded_faces": "outer faces carrying the load",
            },
            length_unit="model",
        )

    def outputs(self) -> dict:
        """``shape.stl``: both surfaces in mm; ``stress.png``: J₂/κ² before and after."""

        def write_stl(path):
            from fabrication import write_surface

            V, F = self.surfaces()
            write_surface(V, F, path, mm_per_unit=1000 * self.problem.unit)

        return {"shape.stl": write_stl, "stress.png": lambda path: stress_picture(self, path)}


def _von_mises(r: StrengthResult, ratio: np.ndarray) -> float:
    """The largest von Mises stress (Pa) from J₂/κ²: σ_vm = √(3 J₂)."""
    return float(np.sqrt(3 * float(ratio.max()) * r.model.kappa2))


def stress_picture(r: StrengthResult, path) -> None:
    """The largest J₂/κ² through the wall under each outer triangle, start and result side by
    side on one colour scale, the bound 1 − ε marked on the colour bar (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import colors
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from torchfem.io import write_atomic

    V = r.model.shell.outer.numpy()
    F = r.model.shell.faces.numpy()
    before, after = r.initial_ratio.max(1), r.ratio.max(1)
    norm = colors.Normalize(0.0, max(float(before.max()), float(after.max()), 1.0))
    cmap = plt.get_cmap("inferno")
    fig = plt.figure(figsize=(9, 4.2), dpi=100)
    lo, hi = V.min(0), V.max(0)
    titles = (f"start: max {before.max():.2f}", f"result: max {after.max():.2f}")
    for i, (values, title) in enumerate(zip((before, after), titles, strict=True)):
        ax = fig.add_subplot(1, 2, i + 1, projection="3d")
        ax.add_collection3d(
            Poly3DCollection(V[F], facecolors=cmap(norm(values)), edgecolors="none")
        )
        ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), zlim=(lo[2], hi[2]), title=title)
        ax.set_box_aspect(np.maximum(hi - lo, 1e-9 * np.ptp(V)))
        ax.view_init(elev=20, azim=-60)
        ax.set_axis_off()
    bar = fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), ax=fig.axes, shrink=0.8)
    bar.set_label("J2 / kappa^2 (largest through the wall)")
    bar.ax.axhline(r.model.ratio_max, color="cyan", lw=2)
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    write_atomic(Path(path), buf.getvalue())
