"""Result directories of mass designs (``docs/results.md``, format version 1).

The hollow solid is a surface, not a grid: ``nodes``/``faces`` hold both surfaces (outer, then
inner with inward faces) and ``wall`` the thickness per outer vertex; ``density`` is a single
cell over the bounding box holding the solid fraction (volume / box volume).
"""

from __future__ import annotations

import numpy as np

from ..result import Result, write_result


def to_result(result) -> Result:
    V, F = result.surfaces()
    lo, hi = V.min(0), V.max(0)
    fraction = result.volume / float(np.prod(hi - lo))
    opt = result.optimizer
    p = result.problem
    return Result(
        design="mass",
        density=np.full((1, 1, 1), fraction),
        cell_size=tuple((hi - lo).tolist()),
        origin=tuple(lo.tolist()),
        problem=p.to_dict(),
        settings={"method": p.method, "subspace": p.subspace, "tau": p.tau, "tol": p.tol},
        summary=result.summary(),
        history={
            "objective": opt.history["objective"],
            "space": opt.history["space"],
            "time_s": opt.history["time"],
        },
        timings={"total_s": result.seconds},
        fields={
            "nodes": V,
            "faces": F.astype(np.int64),
            "wall": result.wall,
            "support_polygon": np.asarray(result.support),
            "alpha": result.alpha.numpy(),
        },
        field_descriptions={
            "nodes": "vertices of the outer then the inner surface (model units)",
            "faces": "triangles of both surfaces, outward from the solid",
            "wall": "wall thickness per outer vertex",
            "support_polygon": "convex hull of the contact points (x, y)",
            "alpha": "design parameters (manifold-harmonic coefficients)",
        },
        length_unit="model",
    )


def save(out, result):
    return write_result(out, to_result(result))
