"""Result directories of frequency designs (``docs/results.md``, format version 1).

``density`` is the bar as a height map: the thickness over t_max on a grid over the outline's
bounding box (0 outside the outline), so a result reader sees the plate it is cut from. The exact
geometry is in ``nodes``/``faces`` (the closed surface, metres) and ``thickness`` per outline
vertex with ``outline_points``/``outline_triangles``.
"""

from __future__ import annotations

import numpy as np

from ..result import Result, write_result
from .sound import spectrum_dict


def height_map(bar, thickness, cell: float, points=None) -> tuple[np.ndarray, tuple, tuple]:
    """Thickness / t_max on a grid (nx, ny) of ``cell``-sized cells, linear per triangle, over
    the outline triangulation's ``points`` (default ``bar.points``; the deformed ones for a
    cage)."""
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


def to_result(result) -> Result:
    """The :class:`~designs.result.Result` of a :class:`~designs.frequency.FrequencyResult`."""
    from .bell import OffsetSolid

    if isinstance(result.bar, OffsetSolid):
        return _bell_result(result)
    p, bar = result.problem, result.bar
    V, F = bar.surface(result.alpha)
    cage = hasattr(bar, "outline_points")
    points = bar.outline_points(result.alpha).detach().numpy() if cage else bar.points
    density, cell, origin = height_map(bar, result.thickness, p.mesh_size / 2, points)
    extra, extra_desc = {}, {}
    if cage:
        extra = {
            "cage": bar.cage.numpy(),
            "deformed_cage": bar.deformed_cage(result.alpha).detach().numpy(),
        }
        extra_desc = {
            "cage": "rest cage polygon (n, 2), m",
            "deformed_cage": "optimized cage polygon (n, 2), m",
        }
    opt = result.optimizer
    return Result(
        design="frequency",
        density=density,
        cell_size=cell,
        origin=origin,
        problem=p.to_dict(),
        settings=_settings(p),
        summary={**result.summary(), "spectrum": spectrum_dict(result)},
        history=_history(opt),
        timings={"total_s": result.seconds},
        seed=p.seed,
        fields={
            "nodes": V,
            "faces": F.astype(np.int64),
            "thickness": result.thickness,
            "outline_points": points,
            "outline_triangles": bar.triangles,
            "alpha": result.alpha.numpy(),
            "frequencies": result.frequencies,
            **extra,
        },
        field_descriptions={
            "nodes": "closed surface of the bar, vertices (n, 3) in metres",
            "faces": "closed surface triangles (f, 3)",
            "thickness": "thickness per outline vertex (m)",
            "outline_points": "outline triangulation vertices (n, 2), m (deformed, for a cage)",
            "outline_triangles": "outline triangulation (t, 3)",
            "alpha": "design parameters (manifold-harmonic coefficients or cage dofs, m)",
            "frequencies": "computed elastic mode frequencies (Hz)",
            **extra_desc,
        },
        length_unit="m",
    )


def _settings(p) -> dict:
    """The optimizer settings of a frequency problem, as a result directory records them."""
    return {"method": p.method, "subspace": p.subspace, "tau": p.tau, "tol": p.tol,
            "max_evals": p.max_evals}  # fmt: skip


def _history(opt) -> dict:
    """The optimizer's per-evaluation history: objective, space (full/sub) and time."""
    h = opt.history
    return {"objective": h["objective"], "space": h["space"], "time_s": h["time"]}


def _bell_result(result) -> Result:
    """A bell is a surface, not a plate: ``nodes``/``faces`` hold its closed surface (outer,
    inner and lip), ``wall`` the thickness per outer vertex; ``density`` is one cell over the
    bounding box holding the solid fraction (as for mass designs)."""
    p, bell, opt = result.problem, result.bar, result.optimizer
    V, F = bell.surface(result.alpha)
    lo, hi = V.min(0), V.max(0)
    fraction = float(bell.volume(result.alpha)) / float(np.prod(hi - lo))
    return Result(
        design="frequency",
        density=np.full((1, 1, 1), fraction),
        cell_size=tuple((hi - lo).tolist()),
        origin=tuple(lo.tolist()),
        problem={"shape": "bell", **p.to_dict()},
        settings=_settings(p),
        summary={**result.summary(), "spectrum": spectrum_dict(result)},
        history=_history(opt),
        timings={"total_s": result.seconds},
        fields={
            "nodes": V,
            "faces": F.astype(np.int64),
            "wall": result.thickness,
            "outer_points": bell.points,
            "outer_triangles": bell.triangles,
            "inner_points": bell.inner(result.alpha).detach().numpy(),
            "alpha": result.alpha.numpy(),
            "frequencies": result.frequencies,
        },
        field_descriptions={
            "nodes": "closed surface of the bell, vertices (n, 3) in metres",
            "faces": "closed surface triangles (f, 3)",
            "wall": "wall thickness per outer-surface vertex (m)",
            "outer_points": "outer surface vertices (n, 3), m (fixed)",
            "outer_triangles": "outer (and inner) surface triangles (t, 3)",
            "inner_points": "inner surface vertices (n, 3), m (tuned)",
            "alpha": "design parameters (manifold-harmonic coefficients, m)",
            "frequencies": "computed elastic mode frequencies (Hz)",
        },
        length_unit="m",
    )


def save(out, result):
    """Write the result directory; returns its path."""
    return write_result(out, to_result(result))
