"""What a mass-property design produced: :class:`MassResult`, its summary, its record in the
result directory (``docs/results.md``, format version 1) and its STL.

The hollow solid is a surface, not a grid: ``nodes``/``faces`` hold both surfaces (outer, then
inner with inward faces) and ``wall`` the thickness per outer vertex; ``density`` is a single
cell over the bounding box holding the solid fraction (volume / box volume).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from torchfem.optim.subspace import SubspaceResult

from ..property_loop import optimizer_summary
from ..result import Result
from .problem import Problem, Settings
from .properties import support_margin
from .shell import OffsetShell


@dataclass(frozen=True)
class MassResult:
    """Outcome of :func:`~designs.mass.run`: parameters, walls, the hollow solid's surfaces and
    mass properties.

    Attributes
    ----------
    problem, settings : what was solved, and how.
    shell : the :class:`~designs.mass.OffsetShell` in the parameterization of the last
        re-centring.
    alpha : (m,) final parameters; wall : (n,) wall thickness per outer vertex.
    properties : the final φ; initial_properties : φ of the start.
    center, volume : centre of mass (3,) and volume of the hollow solid (model units).
    support : (h, 2) the support polygon (the contact points' convex hull).
    optimizer : the optimizer's :class:`~torchfem.optim.SubspaceResult`.
    iterations : outer iterations (steps with ``subspace=False``), resumed runs included.
    time_s : wall-clock seconds (resumed runs included).
    resumed_from : the checkpoint's iteration when the run resumed, else None.
    path, files : the result directory and the files written there, when ``out`` was given.
    """

    problem: Problem
    settings: Settings
    shell: OffsetShell
    alpha: torch.Tensor
    wall: np.ndarray
    properties: np.ndarray
    initial_properties: np.ndarray
    center: np.ndarray
    volume: float
    support: np.ndarray
    optimizer: SubspaceResult
    iterations: int
    time_s: float = 0.0
    resumed_from: int | None = None
    path: Path | None = None
    files: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """Final scalars: the objective, how the optimizer stopped and what it spent, the walls,
        the mass properties and what the objective asks of them (support margin, buoyancy,
        spin-axis offset)."""
        opt = self.optimizer
        out = {
            "objective": self.problem.objective,
            **optimizer_summary(opt, self.iterations),
            "time_s": self.time_s,
            "n_params": int(self.shell.n_params),
            "center": self.center.tolist(),
            "volume": self.volume,
            "wall_min": float(self.wall.min()),
            "wall_max": float(self.wall.max()),
            "initial_properties": self.initial_properties.tolist(),
            "achieved_properties": self.properties.tolist(),
        }
        out.update(_checks(self))
        return out

    def surfaces(self):
        """Vertices (2n, 3) and faces (2f, 3) of the hollow solid (numpy), outward from it."""
        V, F = self.shell.surfaces(self.alpha.detach())
        return V.detach().numpy(), F.numpy()

    def to_result(self) -> Result:
        """The result directory's record (see the module docstring)."""
        V, F = self.surfaces()
        lo, hi = V.min(0), V.max(0)
        fraction = self.volume / float(np.prod(hi - lo))
        return Result(
            design="mass",
            density=np.full((1, 1, 1), fraction),
            cell_size=tuple((hi - lo).tolist()),
            origin=tuple(lo.tolist()),
            problem=self.problem.record(),
            settings={**dataclasses.asdict(self.settings), "resumed_from": self.resumed_from},
            summary={k: v for k, v in self.summary().items() if k != "time_s"},
            history={k: list(self.optimizer.history[k]) for k in ("objective", "space")},
            timings={"total_s": self.time_s},
            fields={
                "nodes": V,
                "faces": F.astype(np.int64),
                "wall": self.wall,
                "support_polygon": np.asarray(self.support),
                "alpha": self.alpha.numpy(),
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

    def outputs(self) -> dict:
        """``shape.stl``: both surfaces of the hollow solid, in the model's units (read as mm)."""

        def write(path):
            from fabrication import write_surface

            V, F = self.surfaces()
            write_surface(V, F, path, mm_per_unit=1.0)

        return {"shape.stl": write}


def _checks(r: MassResult) -> dict:
    """What the objective asks of the result, measured."""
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
