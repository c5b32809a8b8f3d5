"""Mass-property design of hollowed shapes (Musialski et al. 2016, §6.2; Spin-It for spinning).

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

import time
from dataclasses import asdict, dataclass

import numpy as np
import torch

from torchfem.errors import TorchFEMError
from torchfem.optim.subspace import SubspaceResult, minimize_properties

from .shell import OffsetShell

OBJECTIVES = ("stand", "float", "spin")


@dataclass
class MassProblem:
    """A hollowing problem.

    Attributes
    ----------
    objective : ``"stand"``, ``"float"`` or ``"spin"``.
    n_harmonics : design parameters m.
    min_wall : smallest wall (model units; default 1 % of the size).
    max_fraction : largest wall as a fraction of the local inner depth.
    density, fluid_density : kg/m³ of the material and the fluid (float).
    margin : c_b,z − c_z safety margin for floating, model units (2 mm for mm models).
    weights : (ω₁, ω₂[, ω₃]); defaults per objective.
    contact_tol : vertices within this height of the lowest one touch the ground (stand), as
        a fraction of the size.
    method, subspace, tau, max_evals, max_outer : optimizer settings (outer iterations are
        short here, a step or two each, so the evaluation budget is the binding one).
    tol : the run has converged when an outer iteration of the subspace method (a step of the
        full-space method) lowers f by less than ``tol`` relative. These objectives approach
        their minimum only asymptotically: the centre of mass keeps sinking, the inertia
        ratios keep falling while walls saturate at their bounds, so ∇f → 0 only in the limit.
    gtol : stationarity tolerance ‖∇f‖ of the optimizer (in the current space's variables).
    """

    objective: str = "stand"
    n_harmonics: int = 72
    min_wall: float | None = None
    max_fraction: float = 0.35
    density: float = 1240.0
    fluid_density: float = 1000.0
    margin: float = 2.0
    weights: tuple | None = None
    contact_tol: float = 1e-3
    method: str = "qn"
    subspace: bool = True
    tau: float = 0.75
    tol: float = 1e-4
    max_evals: int = 300
    gtol: float = 1e-12
    max_outer: int = 300

    def __post_init__(self):
        if self.objective not in OBJECTIVES:
            raise TorchFEMError(f"objective must be one of {OBJECTIVES}, got {self.objective!r}")
        if self.method != "qn" and self.objective != "float":
            raise TorchFEMError("mass objectives are not least squares: use method='qn'")

    def to_dict(self) -> dict:
        return asdict(self)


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
    """φ(α) of a mass objective for an :class:`OffsetShell` (see the module docstring)."""

    def __init__(self, shell: OffsetShell, problem: MassProblem):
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


@dataclass(frozen=True)
class MassResult:
    """A hollowed shape: parameters, walls, the hollow solid's surfaces and mass properties."""

    problem: MassProblem
    shell: OffsetShell
    alpha: torch.Tensor
    wall: np.ndarray
    properties: np.ndarray
    center: np.ndarray
    volume: float
    support: np.ndarray
    optimizer: SubspaceResult
    initial: dict
    seconds: float

    def summary(self) -> dict:
        out = {
            "objective": self.problem.objective,
            "objective_value": self.optimizer.objective,
            "converged": bool(self.optimizer.converged),
            "reason": self.optimizer.reason,
            "iterations": self.optimizer.iterations,
            "outer_iterations": self.optimizer.outer_iterations,
            "n_full_evaluations": self.optimizer.n_full,
            "n_subspace_evaluations": self.optimizer.n_sub,
            "time_s": self.seconds,
            "n_params": int(self.shell.n_params),
            "center": self.center.tolist(),
            "volume": self.volume,
            "wall_min": float(self.wall.min()),
            "wall_max": float(self.wall.max()),
            "initial": self.initial,
        }
        out.update(_checks(self))
        return out

    def surfaces(self):
        """Vertices and faces (numpy) of the hollow solid, for STL."""
        V, F = self.shell.surfaces(self.alpha.detach())
        return V.detach().numpy(), F.numpy()


def _checks(r: MassResult) -> dict:
    p = r.problem
    if p.objective == "stand":
        return {
            "support_margin": support_margin(r.center[:2], r.support),
            "height_of_center": float(r.center[2] - r.shell.outer[:, 2].min()),
        }
    if p.objective == "float":
        cb = r.shell.outer_properties()["center"].detach().numpy()
        outer_v = float(r.shell.outer_properties()["volume"])
        return {
            "buoyancy_rel_error": float(
                (p.density * r.volume - p.fluid_density * outer_v) / (p.fluid_density * outer_v)
            ),
            "xy_offset_to_buoyancy": float(np.linalg.norm(r.center[:2] - cb[:2])),
            "buoyancy_above_mass": float(cb[2] - r.center[2]),
        }
    q = r.properties
    return {
        "axis_offset": float(np.hypot(q[0], q[1])),
        "Ixx_over_Izz": float(q[4]),
        "Iyy_over_Izz": float(q[5]),
        "Ixz_Iyz_over_I0": [float(q[2]), float(q[3])],
    }


def run(problem: MassProblem, mesh, callback=None) -> MassResult:
    """Hollow ``mesh`` (a watertight trimesh or a path) for the problem's objective."""
    t0 = time.perf_counter()
    shell = OffsetShell(mesh, problem.n_harmonics, problem.min_wall, problem.max_fraction)
    props = MassProperties(shell, problem)
    a0 = torch.zeros(shell.n_params, dtype=torch.float64)
    phi0 = props(a0).detach()
    initial = {"properties": phi0.tolist()}
    opt = minimize_properties(
        props,
        a0,
        objective=props.objective(),
        scales=props.scales,
        method="qn",
        subspace=problem.subspace,
        tau=problem.tau,
        tol=problem.tol,
        max_evals=problem.max_evals,
        max_outer=problem.max_outer,
        recentre=shell.recentre,
        callback=callback,
        gtol=problem.gtol,
    )
    mp = shell.mass_properties(opt.x.detach())
    return MassResult(
        problem=problem,
        shell=shell,
        alpha=opt.x,
        wall=shell.wall(opt.x).detach().numpy(),
        properties=opt.properties.numpy(),
        center=mp["center"].detach().numpy(),
        volume=float(mp["volume"]),
        support=props.polygon,
        optimizer=opt,
        initial=initial,
        seconds=time.perf_counter() - t0,
    )


# ---------------------------------------------------------------------------------- shapes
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
