"""Outputs of an appearance run: the result directory (``docs/results.md``), the PNG panel
(exemplar, C_opt shape, final shape) and laser-cut SVG/DXF through :mod:`fabrication`."""

from __future__ import annotations

import io
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..result import Result, write_atomic
from .solver import AppearanceResult

__all__ = ["panel_png", "save_result", "to_result"]


def to_result(res: AppearanceResult) -> Result:
    """The run as a generic :class:`designs.result.Result` (design ``"appearance"``)."""
    settings = asdict(res.settings)
    summary = res.summary()
    summary["compliance_ratio"] = res.compliance_ratio
    summary["c_opt_per_level"] = list(res.c_opt_per_level)
    return Result(
        design="appearance",
        density=res.density.numpy(),
        cell_size=(1.0, 1.0),
        origin=(0.0, 0.0),
        problem=res.problem.to_dict(),
        settings=settings,
        summary=summary,
        history=dict(res.history),
        timings=dict(res.timings),
        seed=res.settings.seed,
        anchors=res.anchors.numpy(),
        passive_solid=res.passive_solid.numpy(),
        passive_void=res.passive_void.numpy(),
        fields={
            "density_c_opt": res.density_c_opt.numpy(),
            "matches": res.matches.numpy().astype(np.int64),
            "exemplar": res.exemplar.numpy(),
        },
        field_descriptions={
            "density_c_opt": "plain SIMP optimum (the C_opt shape), indexed [ix, iy]",
            "matches": "(nx, ny, 2) exemplar centre pixel [ix, iy] matched by each cell",
            "exemplar": "binary exemplar (1 solid) at the finest level, indexed [ix, iy]",
        },
    )


def panel_png(res: AppearanceResult, path=None, *, dpi: int = 120) -> bytes:
    """A PNG of exemplar | C_opt shape | final shape (solid black), with C / C_opt and the
    appearance energies in the titles. Written to ``path`` if given; returns the bytes."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    nx, ny = res.density.shape
    ex = res.exemplar.numpy()
    fig = Figure(figsize=(3 + 6 * nx / max(ny, 1) * 0.5, 3.0), layout="constrained")
    axes = fig.subplots(1, 3, width_ratios=[ex.shape[0] / ex.shape[1], nx / ny, nx / ny])
    panels = [
        (ex, "exemplar"),
        (res.density_c_opt.numpy(), f"C_opt shape\nA = {res.appearance_energy_c_opt:.4g}"),
        (
            res.density.numpy(),
            f"α = {res.settings.alpha:g}: C/C_opt = {res.compliance_ratio:.3f}\n"
            f"A = {res.appearance_energy:.4g}",
        ),
    ]
    for ax, (img, title) in zip(axes, panels, strict=True):
        ax.imshow(img.T, origin="lower", cmap="Greys", vmin=0, vmax=1, interpolation="nearest")
        ax.set_title(title, fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    data = buf.getvalue()
    if path is not None:
        write_atomic(Path(path), data)
    return data


def save_result(
    res: AppearanceResult,
    out,
    *,
    png: bool = True,
    svg: bool = True,
    dxf: bool = True,
    cell_size_mm: float = 1.0,
) -> dict:
    """Write the result directory ``out`` (result.npz + result.json), ``panel.png`` and the
    laser-cut ``shape.svg`` / ``shape.dxf`` (paper §6.1: threshold 0.5, anchored components,
    bilinear ×2, iso-contour 0.5, via :func:`fabrication.cut_paths`).

    Returns
    -------
    dict of what was written: ``result`` (directory) and, per file, its path and measurements.
    """
    out = Path(out)
    to_result(res).save(out)
    written = {"result": str(out)}
    if png:
        panel_png(res, out / "panel.png")
        written["panel"] = str(out / "panel.png")
    if svg or dxf:
        from fabrication import cut_paths, export

        cut = cut_paths(res.density.numpy(), res.anchors.numpy(), cell_size_mm=cell_size_mm)
        for flag, name in ((svg, "shape.svg"), (dxf, "shape.dxf")):
            if flag:
                written[name] = export(cut, out / name)
    return written
