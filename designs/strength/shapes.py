"""Built-in closed surfaces for the strength design (model units: mm)."""

from __future__ import annotations

import numpy as np


def revolved(x, r, n_around: int = 16):
    """A closed surface of revolution about the x axis: the profile (x_j, r_j), j = 0 … p−1, with
    r_0 = r_{p−1} = 0 (the poles), revolved with ``n_around`` vertices per ring.

    Returns
    -------
    trimesh.Trimesh with outward faces: 2 + (p − 2) · n_around vertices.
    """
    import trimesh

    x, r = np.asarray(x, dtype=float), np.asarray(r, dtype=float)
    t = 2 * np.pi * np.arange(n_around) / n_around
    rings = np.stack(
        [np.column_stack([np.full(n_around, xi), ri * np.cos(t), ri * np.sin(t)])
         for xi, ri in zip(x[1:-1], r[1:-1], strict=True)]
    )  # fmt: skip
    V = np.concatenate([[[x[0], 0, 0]], rings.reshape(-1, 3), [[x[-1], 0, 0]]])
    n_rings = len(x) - 2
    idx = 1 + np.arange(n_rings * n_around).reshape(n_rings, n_around)
    nxt = np.roll(idx, -1, axis=1)
    last = len(V) - 1
    first_fan = np.column_stack([np.zeros(n_around, dtype=np.int64), nxt[0], idx[0]])
    last_fan = np.column_stack([np.full(n_around, last), idx[-1], nxt[-1]])
    a, b, c, d = idx[:-1], nxt[:-1], nxt[1:], idx[1:]
    quads = np.concatenate(
        [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    )
    F = np.concatenate([first_fan, quads, last_fan]).astype(np.int64)
    mesh = trimesh.Trimesh(V, F, process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def tube(length: float = 100.0, radius: float = 10.0, n_around: int = 16, n_along: int = 16):
    """A closed tube along x from 0 to ``length`` (mm): a cylinder with hemispherical caps, its
    cylinder ``n_along`` rings long, 4 rings per cap besides the pole. A cantilever when clamped
    at one cap and loaded at the other."""
    cap = np.linspace(0, np.pi / 2, 5)
    x_cap = radius * (1 - np.cos(cap))
    r_cap = radius * np.sin(cap)
    body = np.linspace(radius, length - radius, n_along + 1)[1:-1]
    x = np.concatenate([x_cap, body, length - x_cap[::-1]])
    r = np.concatenate([r_cap, np.full(len(body), radius), r_cap[::-1]])
    return revolved(x, r, n_around)


def egg(height: float = 60.0, radius: float = 15.0, subdivisions: int = 2):
    """An upright egg with a flat base (mm): :func:`designs.mass.leaning_shape` without lean,
    standing on z = 0, pressed on its top by default."""
    from ..mass.shapes import leaning_shape

    return leaning_shape(height=height, radius=radius, lean=0.0, subdivisions=subdivisions)


#: Built-in shapes by name.
SHAPES = {"egg": egg, "tube": tube}
