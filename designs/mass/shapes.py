"""Built-in closed surfaces for the mass objectives (model units: mm)."""

from __future__ import annotations

import numpy as np


def leaning_shape(
    height: float = 60.0, radius: float = 15.0, lean: float = 0.4, subdivisions: int = 3
):
    """A leaning egg with a flat base (model units, mm): an ellipsoid flattened below
    z = 0 and sheared by ``lean`` (x += lean · z). Solid, it topples when lean · (height of its
    centroid) exceeds the base radius."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    V = np.asarray(m.vertices) * np.array([radius, radius, height / 2])
    V[:, 2] += height / 2 - 0.2 * height / 2  # the base plane at z = 0 cuts the lowest 10 %
    V[:, 2] = np.maximum(V[:, 2], 0.0)
    V[:, 0] += lean * V[:, 2]
    return trimesh.Trimesh(V, np.asarray(m.faces), process=False)


def egg(length: float = 100.0, radius: float = 30.0, subdivisions: int = 3):
    """An egg (mm) lying along x with a blunter head at +x: a shape to float."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    V = np.asarray(m.vertices) * np.array([length / 2, radius, radius])
    V[:, 1:] *= 1 + 0.15 * V[:, :1] / (length / 2)
    return trimesh.Trimesh(V, np.asarray(m.faces), process=False)


def top():
    """A squat top (mm): :func:`leaning_shape` 30 mm high, radius 25 mm, leaning 0.1, to spin on
    its lowest point (Musialski et al. 2016, Table 4)."""
    return leaning_shape(height=30.0, radius=25.0, lean=0.1, subdivisions=3)


#: Built-in shapes by name.
SHAPES = {"leaning": leaning_shape, "egg": egg, "top": top}
