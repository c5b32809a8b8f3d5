"""What a mass-property design is (:class:`Problem`) and how it runs (:class:`Settings`)
(Musialski et al. 2016, §6.2; Bächer et al. 2014, Spin-It, for spinning).

The objectives ``stand``, ``float`` and ``spin`` and the properties φ each depends on are
written out in :mod:`designs.mass.properties`, which computes them.
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field

from torchfem.errors import TorchFEMError

from ..config import (
    Config,
    Iterations,
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    load_toml,
    resolve_file,
)

OBJECTIVES = ("stand", "float", "spin")
#: The built-in shapes (:mod:`designs.mass.shapes`).
SHAPE_NAMES = ("leaning", "egg", "top")


@dataclass(frozen=True)
class Problem(Config):
    """A hollowing problem.

    Attributes
    ----------
    objective : ``"stand"``, ``"float"`` or ``"spin"``.
    shape : the closed surface: a file (STL, OBJ, PLY, …, model units), a built-in
        (``"leaning"`` a leaning egg with a flat base, ``"egg"`` a 100 mm egg, ``"top"`` a squat
        top), or a trimesh.Trimesh (from Python).
    n_harmonics : design parameters m (manifold harmonics of the surface).
    min_wall : smallest wall (model units; default 1 % of the size).
    max_fraction : largest wall as a fraction of the local inner depth (< 0.5).
    density : material density (kg/m³).
    fluid_density : density of the fluid the shape floats in (kg/m³).
    margin : float: the centre of buoyancy above the centre of mass by at least this (model
        units; 2 mm for mm models).
    weights : ω₁,ω₂ (stand) or ω₁,ω₂,ω₃ (float, spin) of the objective; default 1, 0.05 for
        stand and ones otherwise.
    contact_tol : vertices within this height of the lowest one touch the ground (stand), as a
        fraction of the size.
    """

    objective: Literal["stand", "float", "spin"] = "stand"
    shape: Any = "leaning"
    n_harmonics: PositiveInt = 72
    min_wall: PositiveFloat | None = None
    max_fraction: Annotated[float, Field(gt=0, lt=0.5)] = 0.35
    density: PositiveFloat = 1240.0
    fluid_density: PositiveFloat = 1000.0
    margin: NonNegativeFloat = 2.0
    weights: list[PositiveFloat] | None = None
    contact_tol: PositiveFloat = 1e-3

    def check(self) -> None:
        shape = self.shape
        if isinstance(shape, Path):
            object.__setattr__(self, "shape", str(shape))
        elif not isinstance(shape, str) and not _is_mesh(shape):
            raise TorchFEMError(
                f"shape = {_short(shape)}: give a surface file, one of "
                f"{', '.join(SHAPE_NAMES)}, or a trimesh.Trimesh"
            )
        if isinstance(self.shape, str) and self.shape not in SHAPE_NAMES:
            if not _is_file(self.shape):
                raise FileNotFoundError(f"shape file not found: {self.shape}")
        n = 2 if self.objective == "stand" else 3
        if self.weights is not None and len(self.weights) != n:
            raise TorchFEMError(
                f"weights = {self.weights}: the {self.objective} objective has {n} weights"
            )

    def to_dict(self) -> dict:
        """The fields (None entries dropped); ``shape`` as given (a mesh stays a mesh)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return {k: v for k, v in out.items() if v is not None}

    def record(self) -> dict:
        """:meth:`to_dict` as plain data: a mesh given as ``shape`` becomes its description and
        digest (its vertices and faces are in the result's ``nodes``/``faces``)."""
        out = self.to_dict()
        if _is_mesh(self.shape):
            V, F = np.asarray(self.shape.vertices), np.asarray(self.shape.faces)
            digest = hashlib.sha256(
                np.ascontiguousarray(V, np.float64).tobytes()
                + np.ascontiguousarray(F, np.int64).tobytes()
            ).hexdigest()[:16]
            out["shape"] = f"mesh of {len(V)} vertices and {len(F)} faces (sha256 {digest})"
        return out

    @classmethod
    def from_toml(cls, path) -> Problem:
        """Read a problem from a TOML file whose keys are the fields; a surface file named by
        ``shape`` is found relative to the TOML file."""
        data = resolve_file(load_toml(path), "shape", path, keep=SHAPE_NAMES)
        return cls.from_dict(data, source=str(path))

    def surface(self):
        """The closed surface as a watertight trimesh (a clear error otherwise)."""
        from .shapes import SHAPES
        from .shell import load_surface

        shape = (
            SHAPES[self.shape]()
            if isinstance(self.shape, str) and self.shape in SHAPES
            else (self.shape)
        )
        return load_surface(shape)


def _is_file(name: str) -> bool:
    """Whether ``name`` is a file (False for names the file system refuses, e.g. too long)."""
    try:
        return Path(name).is_file()
    except OSError:
        return False


def _is_mesh(value) -> bool:
    return hasattr(value, "vertices") and hasattr(value, "faces")


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


#: Settings that change neither the iterates nor the stopping rule's path.
RESUMABLE = ("max_evals", "max_outer", "checkpoint_every", "progress")


@dataclass(frozen=True)
class Settings(Config):
    """How a mass-property design runs (BFGS: the objectives are not least squares).

    Attributes
    ----------
    subspace : optimize in local subspaces (Musialski et al. 2016, §4.3); off: all parameters.
    tau : diagonal-dominance threshold below which the subspace is rebuilt (0 < tau < 1).
    tol : converged when an outer iteration (a step, in the full space) lowers f by less than
        this, relative: these objectives approach their minimum only asymptotically (walls
        saturate at their bounds), so the gradient vanishes only in the limit.
    gtol : stationarity tolerance ‖∇f‖ (in the current space's variables).
    max_evals : evaluation budget (mass properties with their Jacobian).
    max_outer : outer iterations at most (outer iterations are short here, a step or two each,
        so the evaluation budget is the binding one).
    checkpoint_every : save OUT/checkpoint.pt every this many outer iterations (steps in the full
        space); 0: only when stopped by SIGINT/SIGTERM, and at the end. Needs an output directory.
    progress : show a progress bar on stderr.
    """

    subspace: bool = True
    tau: Annotated[float, Field(gt=0, lt=1)] = 0.75
    tol: PositiveFloat = 1e-4
    gtol: NonNegativeFloat = 1e-12
    max_evals: Iterations = 300
    max_outer: Iterations = 300
    checkpoint_every: NonNegativeInt = 1
    progress: bool = True

    def identity(self) -> dict:
        """The settings a checkpoint must agree on (all but :data:`RESUMABLE`)."""
        return {k: v for k, v in self.to_dict().items() if k not in RESUMABLE}
