"""What a strength design is (:class:`Problem`) and how it runs (:class:`Settings`)
(Musialski et al. 2016, §6.3).

Lengths of the geometry (the shape, walls, load point and radius, boxes) are in model units,
``unit`` metres each (1e-3: the shape file is in mm); the physics is SI: forces in N, moduli and
stresses in Pa, densities in kg/m³, masses in kg.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Annotated, Any

from pydantic import Field

from torchfem.errors import TorchFEMError

from ..config import (
    Config,
    Iterations,
    NonNegativeFloat,
    PoissonRatio,
    PositiveFloat,
    PositiveInt,
    load_toml,
    resolve_file,
)
from ..mass.problem import Settings as MassSettings
from ..mass.problem import _is_file, _is_mesh, _short

#: The built-in shapes (:mod:`designs.strength.shapes`).
SHAPE_NAMES = ("egg", "tube")

Box = Annotated[list[float], Field(min_length=6, max_length=6)]
Vector = Annotated[list[float], Field(min_length=3, max_length=3)]


@dataclass(frozen=True)
class Problem(Config):
    """A strength problem: the least mass of a hollowed closed surface whose von Mises stress
    stays below yield under one load case.

    Attributes
    ----------
    shape : the closed outer surface: a file (STL, OBJ, PLY, …, model units), a built-in
        (``"egg"`` an upright 60 mm egg with a flat base, ``"tube"`` a 100 mm capped tube along
        x), or a trimesh.Trimesh (from Python).
    unit : metres per model unit (1e-3: the shape is in mm).
    n_harmonics : design parameters m (manifold harmonics of the outer surface).
    wall : the start's uniform wall thickness (model units).
    min_wall : the thinnest wall (model units; default 0.4 wall).
    max_fraction : the thickest wall as a fraction of the local inner depth (< 0.5).
    E : Young's modulus (Pa; PLA 2.3 GPa).
    nu : Poisson's ratio.
    density : material density (kg/m³).
    yield_stress : tensile yield stress σ_y (Pa); the shear yield stress is κ = σ_y/√3 and
        yielding begins where J₂ = σ_vm²/3 reaches κ².
    epsilon : safety margin ε: a design is valid where J₂ ≤ (1 − ε) κ² at every node of every
        element.
    force : the load's resultant (N), spread as a uniform traction over the loaded outer
        triangles.
    load_point : centre of the loaded region (model units; default: the highest vertex).
    load_radius : outer triangles whose corners lie within this distance of load_point carry
        the load (model units; default 10 % of the size).
    load_box : instead of load_point and load_radius: the triangles with all corners in this
        box [x0, y0, z0, x1, y1, z1] (model units).
    support_box : the outer vertices in this box [x0, y0, z0, x1, y1, z1] are clamped through
        the wall (model units).
    support_height : without support_box: the vertices within this fraction of the height above
        the lowest one are clamped.
    weights : ω₁, ω₂ of f = ω₁ (m/m₀)² + ω₂ Σ (J₂/κ² − (1 − ε))² over the overstressed nodes.
    """

    shape: Any = "egg"
    unit: PositiveFloat = 1e-3
    n_harmonics: PositiveInt = 24
    wall: PositiveFloat = 1.0
    min_wall: PositiveFloat | None = None
    max_fraction: Annotated[float, Field(gt=0, lt=0.5)] = 0.35
    E: PositiveFloat = 2.3e9
    nu: PoissonRatio = 0.35
    density: PositiveFloat = 1300.0
    yield_stress: PositiveFloat = 55e6
    epsilon: Annotated[float, Field(ge=0, lt=1)] = 0.05
    force: Vector = dataclasses.field(default_factory=lambda: [0.0, 0.0, -600.0])
    load_point: Vector | None = None
    load_radius: PositiveFloat | None = None
    load_box: Box | None = None
    support_box: Box | None = None
    support_height: NonNegativeFloat = 0.02
    weights: Annotated[list[PositiveFloat], Field(min_length=2, max_length=2)] = dataclasses.field(
        default_factory=lambda: [1.0, 10.0]
    )

    def check(self) -> None:
        shape = self.shape
        if not isinstance(shape, str) and not _is_mesh(shape):
            if hasattr(shape, "__fspath__"):
                object.__setattr__(self, "shape", str(shape))
            else:
                raise TorchFEMError(
                    f"shape = {_short(shape)}: give a surface file, one of "
                    f"{', '.join(SHAPE_NAMES)}, or a trimesh.Trimesh"
                )
        if isinstance(self.shape, str) and self.shape not in SHAPE_NAMES:
            if not _is_file(self.shape):
                raise FileNotFoundError(f"shape file not found: {self.shape}")
        if self.min_wall is not None and self.min_wall >= self.wall:
            raise TorchFEMError(
                f"min_wall = {self.min_wall} must be below the start's wall = {self.wall}"
            )
        if math.hypot(*self.force) == 0:
            raise TorchFEMError("force = [0, 0, 0]: a strength problem needs a load")
        if self.load_box is not None and (
            self.load_point is not None or self.load_radius is not None
        ):
            raise TorchFEMError("give load_box, or load_point/load_radius, not both")
        for name in ("load_box", "support_box"):
            box = getattr(self, name)
            if box is not None and any(box[i] > box[i + 3] for i in range(3)):
                raise TorchFEMError(f"{name} = {box}: the lower corner must not exceed the upper")

    @property
    def kappa(self) -> float:
        """Shear yield stress κ = σ_y/√3 (Pa)."""
        return self.yield_stress / math.sqrt(3)

    @property
    def min_wall_or_default(self) -> float:
        return 0.4 * self.wall if self.min_wall is None else self.min_wall

    def to_dict(self) -> dict:
        """The fields (None entries dropped); ``shape`` as given (a mesh stays a mesh)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return {k: v for k, v in out.items() if v is not None}

    def record(self) -> dict:
        """:meth:`to_dict` as plain data: a mesh given as ``shape`` becomes its description."""
        out = self.to_dict()
        if _is_mesh(self.shape):
            out["shape"] = f"mesh of {len(self.shape.vertices)} vertices"
        return out

    @classmethod
    def from_toml(cls, path) -> Problem:
        """Read a problem from a TOML file whose keys are the fields; a surface file named by
        ``shape`` is found relative to the TOML file."""
        data = resolve_file(load_toml(path), "shape", path, keep=SHAPE_NAMES)
        return cls.from_dict(data, source=str(path))

    def surface(self):
        """The closed outer surface as a watertight trimesh (a clear error otherwise)."""
        from ..mass.shell import load_surface
        from .shapes import SHAPES

        if isinstance(self.shape, str) and self.shape in SHAPES:
            return load_surface(SHAPES[self.shape]())
        return load_surface(self.shape)


@dataclass(frozen=True)
class Settings(MassSettings):
    """How a strength design runs (BFGS on the penalty objective).

    Attributes
    ----------
    subspace : optimize in local two-dimensional subspaces (mass, stress penalty; Musialski et
        al. 2016, §4.3); off: all parameters at once.
    tau : diagonal-dominance threshold below which the subspace is rebuilt (0 < tau < 1).
    tol : converged when an outer iteration (a step, in the full space) lowers f by less than
        this, relative.
    gtol : stationarity tolerance ‖∇f‖ (in the current space's variables).
    max_evals : evaluation budget (a static solve with its Jacobian each).
    max_outer : outer iterations at most.
    checkpoint_every : save OUT/checkpoint.pt every this many outer iterations (steps in the full
        space); 0: only when stopped by SIGINT/SIGTERM, and at the end. Needs an output directory.
    progress : show a progress bar on stderr.
    """

    max_evals: Iterations = 200
    max_outer: Iterations = 100


__all__ = ["SHAPE_NAMES", "Problem", "Settings"]
