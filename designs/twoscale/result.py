"""What a two-scale run produced, its result directory record and its pictures."""

from __future__ import annotations

import dataclasses
import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..result import Result, write_atomic
from .problem import Problem, Settings

__all__ = ["TwoScaleResult", "deformed_png", "microstructure_png", "properties_png"]


@dataclass(frozen=True)
class TwoScaleResult:
    """What a two-scale run produced.

    Attributes
    ----------
    problem, settings : what was solved, and how.
    property_names : the gamut's coordinates (``("density", "E", "nu", "G")`` …).
    properties : (nx, ny, k) the cells' properties ``p`` (moduli relative to E0), on the gamut.
    normalized : (nx, ny, k) the same in the gamut's unit box.
    displacement, displacement_uniform : (nx + 1, ny + 1, 2) nodal displacements of the design
        and of the uniform start (the same mass, one material everywhere).
    target, target_weight : (nx + 1, ny + 1, 2) û and the diagonal of D (zero without targets).
    phi : (nx, ny) the gamut constraint of every cell (≤ 0 inside).
    objective, compliance, target_error, mass : the final values (target_error None without
        targets).
    max_phi, max_phi_optimized : the largest Φ of the result, and of the optimizer's last
        iterate before it was moved onto the gamut.
    history : per MMA iteration: ``objective``, ``compliance``, ``target_error``, ``mass``,
        ``max_phi``, ``change`` (mean change of the normalized properties).
    steps, iterations, converged : multiplier updates and MMA iterations done; whether the
        change fell under tol with Φ ≤ tol_phi.
    mapping : the microstructures (:class:`~designs.twoscale.mapping.Microstructures`), or None
        without a database.
    timings : ``optimization_s``, ``per_iteration_s``, ``mapping_s``, ``total_s``.
    anchors : (nx, ny) bool, cells touching a support or a load.
    cell_size, origin : (2,) model units.
    resumed_from : the checkpoint's iteration when the run resumed, else None.
    path, files : the result directory and its files, when ``out`` was given.
    """

    problem: Problem
    settings: Settings
    property_names: tuple
    properties: np.ndarray
    normalized: np.ndarray
    displacement: np.ndarray
    displacement_uniform: np.ndarray
    target: np.ndarray
    target_weight: np.ndarray
    phi: np.ndarray
    objective: float
    compliance: float
    target_error: float | None
    mass: float
    max_phi: float
    max_phi_optimized: float
    history: dict
    steps: int
    iterations: int
    converged: bool
    mapping: object | None
    timings: dict
    anchors: np.ndarray
    cell_size: tuple
    origin: tuple
    resumed_from: int | None = None
    path: Path | None = None
    files: dict = field(default_factory=dict)

    @property
    def density(self) -> np.ndarray:
        return self.properties[..., 0]

    def summary(self) -> dict:
        """Final scalars: ``objective``, ``compliance``, ``target_error``, ``mass``,
        ``max_phi`` (the result's largest Φ), ``max_phi_optimized``, the mapping's
        ``mismatch_before``/``mismatch_after`` (mismatched boundary voxels before and after the
        tiling), ``voxels`` (of the full-resolution model) and ``property_error`` (largest
        normalized distance of a chosen microstructure from its cell), ``iterations``,
        ``converged``, ``time_s``."""
        m = self.mapping
        return {
            "gamut": self.problem.gamut,
            "objective": self.objective,
            "compliance": self.compliance,
            "target_error": self.target_error,
            "mass": self.mass,
            "max_phi": self.max_phi,
            "max_phi_optimized": self.max_phi_optimized,
            "mismatch_before": None if m is None else m.mismatch_before,
            "mismatch_after": None if m is None else m.mismatch_after,
            "voxels": None if m is None else m.voxel_count,
            "property_error": None if m is None else m.property_error,
            "iterations": self.iterations,
            "converged": self.converged,
            "time_s": self.timings["total_s"],
        }

    def to_result(self) -> Result:
        """The result directory's record (``docs/results.md``): the density, and the fields
        ``properties``, ``normalized``, ``phi``, ``displacement`` (and ``tile_index`` when
        mapped back)."""
        summary = self.summary()
        fields = {
            "properties": self.properties,
            "normalized": self.normalized,
            "phi": self.phi,
            "displacement": self.displacement,
        }
        names = ", ".join(self.property_names)
        descriptions = {
            "properties": f"(nx, ny, k) cell properties p = [{names}], moduli relative to E0",
            "normalized": "(nx, ny, k) the properties in the gamut's unit box",
            "phi": "(nx, ny) gamut level set per cell (<= 0 inside)",
            "displacement": "(nx + 1, ny + 1, 2) nodal displacements",
        }
        if self.mapping is not None:
            fields["tile_index"] = self.mapping.database_index
            descriptions["tile_index"] = "(nx, ny) database microstructure of each cell"
            fields["tile_shifted"] = self.mapping.shifted
            descriptions["tile_shifted"] = "(nx, ny) bool, translated by half a period"
        return Result(
            design="twoscale",
            density=self.density,
            cell_size=self.cell_size,
            origin=self.origin,
            problem=self.problem.to_dict(),
            settings={**dataclasses.asdict(self.settings), "resumed_from": self.resumed_from},
            summary={k: v for k, v in summary.items() if k != "time_s"},
            history=self.history,
            timings=self.timings,
            seed=self.settings.seed,
            anchors=self.anchors,
            fields=fields,
            field_descriptions=descriptions,
        )

    def outputs(self) -> dict:
        """The files beside result.npz/json: properties.png, deformed.png (target problems),
        microstructure.png and one STL per material (when mapped back)."""
        out = {}
        if self.settings.plot:
            out["properties.png"] = lambda path: write_atomic(path, properties_png(self))
            if self.problem.objective == "target":
                out["deformed.png"] = lambda path: write_atomic(path, deformed_png(self))
            if self.mapping is not None:
                out["microstructure.png"] = lambda path: write_atomic(
                    path, microstructure_png(self.mapping.voxels, self.mapping.void)
                )
        if self.mapping is not None and self.settings.stl:
            for name in self.mapping.stl_names():
                out[name] = lambda path, name=name: self.mapping.write_stl(path, name)
        return out


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()


#: colours of the normalized coordinates after the density (Fig. 8 blends one per axis)
PALETTE = np.array([[0.85, 0.25, 0.1], [0.1, 0.45, 0.85], [0.2, 0.7, 0.3], [0.6, 0.3, 0.75]])


def property_colours(normalized: np.ndarray, free) -> np.ndarray:
    """RGB (nx, ny, 3) of the cells as Fig. 8 colours them: one colour per normalized
    constant, blended by its value, shaded towards white by the density (void is white)."""
    rho = np.clip(normalized[..., 0], 0, 1)
    consts = [j for j in range(1, normalized.shape[-1]) if free[j]]
    if not consts:
        mix = np.zeros((*rho.shape, 3))
    else:
        w = np.clip(normalized[..., consts], 0, 1)
        mix = (w[..., None] * PALETTE[: len(consts)]).sum(-2) / len(consts)
        mix = mix / max(float(mix.max()), 1e-12)
    return 1 - rho[..., None] * (1 - mix)


def properties_png(result: TwoScaleResult) -> bytes:
    """The cells in property space: the Fig. 8 colour blend, then one panel per free property
    with its colour bar (moduli relative to E0)."""
    from matplotlib.figure import Figure

    props, names = result.properties, result.property_names
    span = np.ptp(props.reshape(-1, props.shape[-1]), axis=0)
    free = [j for j in range(len(names)) if span[j] > 0 or j == 0]
    nx, ny = props.shape[:2]
    panels = 1 + len(free)
    cols = 2 if panels > 2 else panels
    rows = -(-panels // cols)
    width = 11 if cols == 2 else 6
    fig = Figure(
        figsize=(width, rows * (width / cols) * ny / nx + 0.9 * rows), layout="constrained"
    )
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    colours = property_colours(result.normalized, [j in free for j in range(len(names))])
    axes[0].imshow(colours.transpose(1, 0, 2), origin="lower", interpolation="nearest")
    axes[0].set_title("normalized properties (Fig. 8 colours)")
    for ax, j in zip(axes[1:], free, strict=False):
        image = ax.imshow(props[..., j].T, origin="lower", cmap="viridis", interpolation="nearest")
        ax.set_title(names[j])
        fig.colorbar(image, ax=ax, shrink=0.8)
    for ax in axes:
        ax.set_axis_off()
    return _png(fig)


def _outline(u: np.ndarray, scale: float):
    """The boundary of the deformed grid, (n, 2) closed, displacements ``u`` (nx+1, ny+1, 2)
    scaled by ``scale``."""
    nx, ny = u.shape[0] - 1, u.shape[1] - 1
    X, Y = np.meshgrid(np.arange(nx + 1), np.arange(ny + 1), indexing="ij")
    P = np.stack([X, Y], -1) + scale * u
    return np.concatenate([P[:, 0], P[-1, 1:], P[-2::-1, -1], P[0, -2::-1]])


def deformed_png(result: TwoScaleResult) -> bytes:
    """The undeformed grid, the design's and the uniform start's deformed outlines and the
    targets (on the axes they weigh; a free axis follows the design), displacements magnified
    so the largest target is a quarter of the height."""
    from matplotlib.figure import Figure

    u, t, w = result.displacement, result.target, result.target_weight
    nx, ny = u.shape[0] - 1, u.shape[1] - 1
    peak = float(np.abs(t[w > 0]).max()) if (w > 0).any() else float(np.abs(u).max())
    scale = 0.25 * ny / max(peak, 1e-30)
    fig = Figure(figsize=(9, 9 * 1.35 * ny / nx + 1.0), layout="constrained")
    ax = fig.subplots()
    rest = _outline(np.zeros_like(u), 0)
    ax.fill(rest[:, 0], rest[:, 1], color="#eeeeee", label="undeformed")
    for disp, style, label in ((result.displacement_uniform, "--", "uniform material"),
                               (u, "-", "optimized")):  # fmt: skip
        line = _outline(disp, scale)
        ax.plot(line[:, 0], line[:, 1], style, lw=1.6, label=label)
    X, Y = np.meshgrid(np.arange(nx + 1), np.arange(ny + 1), indexing="ij")
    goal = np.where(w > 0, t, u)[(w > 0).any(-1)]
    sel = (w > 0).any(-1)
    ax.plot(X[sel] + scale * goal[:, 0], Y[sel] + scale * goal[:, 1], ".", ms=4, color="k",
            label="targets")  # fmt: skip
    error = "" if result.target_error is None else f", target error {result.target_error:.3f}"
    ax.set_title(f"{result.problem.name}: displacements × {scale:.3g}{error}")
    ax.set_aspect("equal")
    fig.legend(loc="outside lower center", fontsize=8, ncols=4, frameon=False)
    ax.set_axis_off()
    return _png(fig)


def microstructure_png(voxels: np.ndarray, void: bool = True, max_side: int = 4000) -> bytes:
    """The full-resolution 2D model (bool, True the stiff material) as an image, one pixel per
    voxel (every k-th voxel when a side exceeds ``max_side``): the stiff material black, void
    white (a soft material grey)."""
    from PIL import Image

    v = np.asarray(voxels, dtype=bool)
    step = max(1, -(-max(v.shape) // max_side))
    v = v[::step, ::step]
    levels = np.array([255 if void else 170, 0], dtype=np.uint8)
    image = levels[v.astype(np.int64)].T[::-1]  # y up
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buf, format="PNG", optimize=True)
    return buf.getvalue()
