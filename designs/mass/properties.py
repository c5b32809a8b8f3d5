"""The properties of a hollowed shape that the mass objectives depend on (Musialski et al.
2016, §6.2; Bächer et al. 2014, Spin-It, for spinning).

Objectives, each a function of a few properties φ of the hollow solid so the subspace projection
optimizer applies (properties in model units, scaled by the shape's size ``s``):

* ``stand`` (eq. 12): φ = (c_x, c_y, c_z) relative to the centre of the support polygon (the
  convex hull of the contact points, the vertices within ``contact_tol`` of the lowest height);
  f = ω₁ (c_x² + c_y²)/s² + ω₂ c_z/s — the centre of mass over the support, as low as possible.
* ``float`` (eq. 13): neutral buoyancy of the whole outer volume with the centre of mass c below
  the centre of buoyancy c_b: φ = ((ρV − ρ_f V_out)/(ρ_f V_out), c − c_b);
  f = ω₁ φ₀² + ω₂ ((c_x − c_b,x)² + (c_y − c_b,y)²)/s² + ω₃ max(0, c_z + t − c_b,z)²/s² with
  the safety margin t (2 mm).
* ``spin`` (Spin-It, Bächer et al. 2014, for a top on its lowest point): centre of mass on the
  vertical axis through the contact point, z a principal axis with the largest moment:
  φ = (c_x, c_y, I_xz/I₀, I_yz/I₀, I_xx/I_zz, I_yy/I_zz);
  f = ω₁ (c_x² + c_y²)/s² + ω₂ (I_xz² + I_yz²)/I₀² + ω₃ ((I_xx/I_zz)² + (I_yy/I_zz)²).
"""

from __future__ import annotations

import numpy as np
import torch

from .problem import Problem
from .shell import OffsetShell


def support_polygon(vertices: np.ndarray, tol: float) -> np.ndarray:
    """Convex hull (h, 2) of the vertices within ``tol`` of the lowest height, counter-clockwise.

    A single contact point or a line (fewer than 3 independent points) gives a degenerate hull,
    returned as those points."""
    from scipy.spatial import ConvexHull, QhullError

    z = vertices[:, 2]
    pts = vertices[z <= z.min() + tol, :2]
    if len(pts) < 3:
        return pts
    try:
        hull = ConvexHull(pts)
    except QhullError:
        return pts
    return pts[hull.vertices]


def support_margin(point, polygon) -> float:
    """Signed distance of a 2D point to the polygon boundary: positive inside."""
    from shapely.geometry import Point, Polygon

    if len(polygon) < 3:
        return -float(np.linalg.norm(np.asarray(polygon) - np.asarray(point), axis=1).min())
    poly = Polygon(polygon)
    d = poly.exterior.distance(Point(point))
    return d if poly.contains(Point(point)) else -d


class MassProperties:
    """φ(α) of a mass objective for an :class:`~designs.mass.OffsetShell` (see the module
    docstring), and the objective f(φ) (:meth:`objective`) with the scales of φ
    (:attr:`scales`)."""

    def __init__(self, shell: OffsetShell, problem: Problem):
        self.shell, self.problem = shell, problem
        V = shell.outer.numpy()
        s = shell.size
        self.polygon = support_polygon(V, problem.contact_tol * s)
        lowest = V[np.argmin(V[:, 2])]
        if problem.objective == "stand":
            c = self.polygon.mean(0) if len(self.polygon) else lowest[:2]
            self.origin = torch.tensor([c[0], c[1], float(V[:, 2].min())])
        else:
            self.origin = torch.as_tensor(lowest)
        outer = shell.outer_properties()
        self.buoyancy_centre = outer["center"].detach()
        self.outer_volume = float(outer["volume"])
        self.I0 = float(torch.trace(outer["inertia"])) / 3

    def __call__(self, alpha: torch.Tensor) -> torch.Tensor:
        p = self.problem
        mp = self.shell.mass_properties(alpha, 1.0)
        c = mp["center"]
        if p.objective == "stand":
            return c - self.origin.to(c)
        if p.objective == "float":
            excess = (p.density * mp["volume"] - p.fluid_density * self.outer_volume) / (
                p.fluid_density * self.outer_volume
            )
            return torch.cat([excess[None], c - self.buoyancy_centre.to(c)])
        inertia = mp["inertia"]
        d = c - self.origin.to(c)
        return torch.stack(
            [
                d[0],
                d[1],
                inertia[0, 2] / self.I0,
                inertia[1, 2] / self.I0,
                inertia[0, 0] / inertia[2, 2],
                inertia[1, 1] / inertia[2, 2],
            ]
        )

    @property
    def scales(self) -> list[float]:
        s = self.shell.size
        return {"stand": [s, s, s], "float": [1.0, s, s, s], "spin": [s, s, 1, 1, 1, 1]}[
            self.problem.objective
        ]

    def objective(self):
        """f(φ) of the problem, a torch function of φ."""
        p, s = self.problem, self.shell.size
        w = p.weights
        if p.objective == "stand":
            w = w or (1.0, 0.05)
            return lambda q: w[0] * (q[0] ** 2 + q[1] ** 2) / s**2 + w[1] * q[2] / s
        if p.objective == "float":
            w = w or (1.0, 1.0, 1.0)
            t = p.margin
            return lambda q: (
                w[0] * q[0] ** 2
                + w[1] * (q[1] ** 2 + q[2] ** 2) / s**2
                + w[2] * torch.relu(q[3] + t) ** 2 / s**2
            )
        w = w or (1.0, 1.0, 1.0)
        return lambda q: (
            w[0] * (q[0] ** 2 + q[1] ** 2) / s**2
            + w[1] * (q[2] ** 2 + q[3] ** 2)
            + w[2] * (q[4] ** 2 + q[5] ** 2)
        )
