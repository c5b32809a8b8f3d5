"""One shape-edit run end to end: analyse, optimize the scaling, check by a fresh solve,
estimate the error, write the files.

Files in the output directory: ``edited.stl`` (the edited surface, for printing),
``edited.vtu`` (the edited T10 mesh with ``von_mises_before``, ``von_mises_after`` (Pa) and
``displacement`` at the nodes, ``domain`` and the error estimate ``error_eta`` per cell),
``stress.png`` (the von Mises field before and after, same colour scale) and ``result.json``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .editor import PLA_LIMIT, ShapeEditor
from .optimize import optimize_scaling

__all__ = ["ShapeEditResult", "run_shape_edit"]


@dataclass(frozen=True)
class ShapeEditResult:
    """Summary of :func:`run_shape_edit` (``summary()`` is the CLI's JSON)."""

    max_von_mises_before: float
    max_von_mises_after: float
    max_von_mises_optimizer: float
    iterations: int
    constrained_vertices: list
    domains_optimized: list
    scales: dict
    converged: bool
    error_before: float
    error_after: float
    time_s: float
    history: list = field(default_factory=list)
    files: dict = field(default_factory=dict)

    def summary(self) -> dict:
        return {
            "max_von_mises_before": self.max_von_mises_before,
            "max_von_mises_after": self.max_von_mises_after,
            "iterations": self.iterations,
            "constrained_vertices": len(self.constrained_vertices),
            "domains_optimized": self.domains_optimized,
            "scales": self.scales,
            "converged": self.converged,
            "error_estimate_before": self.error_before,
            "error_estimate_after": self.error_after,
            "time_s": self.time_s,
        }


def run_shape_edit(
    editor: ShapeEditor,
    *,
    limit: float = PLA_LIMIT,
    out=None,
    max_iter: int = 10,
    picture: bool = True,
    callback=None,
) -> ShapeEditResult:
    """Optimize ``editor``'s scaling to bring its stress under ``limit`` (Pa), check the result
    by a fresh assembly and solve of the edited mesh, and write the files to ``out``."""
    t0 = time.perf_counter()
    before = editor.analyse()
    mesh0 = editor.edited_mesh()
    err0 = editor.error_estimate(before)
    res = optimize_scaling(editor, limit, max_iter=max_iter, callback=callback)
    fresh = editor.check()
    mesh1 = editor.edited_mesh()
    err1 = editor.error_estimate(fresh)
    names = editor.domains.names
    scales = {names[d]: editor.state.scales[d].tolist() for d in editor.domains.scalable()}
    result = ShapeEditResult(
        before.max_von_mises,
        fresh.max_von_mises,
        res.max_von_mises_after,
        res.iterations,
        res.constrained_vertices,
        res.domains_optimized,
        scales,
        res.converged,
        float(err0.eta.reshape(-1)[0]),
        float(err1.eta.reshape(-1)[0]),
        time.perf_counter() - t0,
        res.history,
    )
    if out is None:
        return result
    files = _write(Path(out), editor, result, mesh0, mesh1, before, fresh, err1, picture)
    return ShapeEditResult(**{**result.__dict__, "files": files})


def _write(out: Path, editor, result, mesh0, mesh1, before, after, err, picture) -> dict:
    from designs.result import json_safe, versions
    from torchfem.io import check_writable, write_atomic, write_mesh
    from torchfem.tetmesh import surface_of

    out.mkdir(parents=True, exist_ok=True)
    check_writable(out / "result.json")
    files = {}
    v, f = surface_of(mesh1)
    files["stl"] = _write_stl(out / "edited.stl", v, f)
    files["vtu"] = write_mesh(
        out / "edited.vtu",
        mesh1,
        point_data={
            "von_mises_before": before.von_mises.numpy(),
            "von_mises_after": after.von_mises.numpy(),
            "displacement": after.displacements.numpy(),
        },
        cell_data={
            "domain": editor.domains.labels.astype(np.int32),
            "error_eta": err.cell_eta.detach().numpy().reshape(-1, mesh1.n_cells)[0],
        },
    )
    if picture:
        files["png"] = stress_png(out / "stress.png", mesh0, mesh1, before, after, result)
    payload = {
        "format_version": 1,
        "method": "shapeedit",
        **result.summary(),
        "domains": dict(zip(editor.domains.names, editor.domains.kinds, strict=True)),
        "history": result.history,
        "versions": versions(),
    }
    files["json"] = write_atomic(out / "result.json", json.dumps(json_safe(payload), indent=1))
    return {k: str(p) for k, p in files.items()}


def _write_stl(path: Path, vertices, faces) -> Path:
    import trimesh

    from torchfem.io import atomic_path

    with atomic_path(path) as tmp:
        trimesh.Trimesh(vertices, faces, process=False).export(tmp, file_type="stl")
    return path


def stress_png(path, mesh0, mesh1, before, after, result=None) -> Path:
    """Two views of the surface von Mises stress (MPa), before and after, one colour scale."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import Normalize
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from torchfem.io import atomic_path
    from torchfem.tetmesh import surface_of

    vmax = float(max(before.max_von_mises, after.max_von_mises)) / 1e6
    norm = Normalize(0, vmax)
    fig = plt.figure(figsize=(11, 4.6))
    for k, (mesh, a, title) in enumerate(
        [(mesh0, before, "before"), (mesh1, after, "after (fresh solve)")]
    ):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        v, f = surface_of(mesh)
        vm = a.von_mises.numpy()[f].mean(1) / 1e6
        poly = Poly3DCollection(v[f], facecolors=plt.cm.turbo(norm(vm)), linewidths=0)
        ax.add_collection3d(poly)
        lo, hi = v.min(0), v.max(0)
        ax.set_xlim(lo[0], hi[0]), ax.set_ylim(lo[1], hi[1]), ax.set_zlim(lo[2], hi[2])
        ax.set_box_aspect(np.maximum(hi - lo, 1e-3 * (hi - lo).max()), zoom=1.0)
        ax.set_axis_off()
        ax.view_init(elev=35, azim=-60)
        ax.set_title(f"{title}: max {a.max_von_mises / 1e6:.1f} MPa")
    sm = plt.cm.ScalarMappable(norm=norm, cmap="turbo")
    fig.colorbar(sm, ax=fig.axes, shrink=0.7, label="von Mises stress (MPa)")
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png", bbox_inches="tight")
    plt.close(fig)
    return path
