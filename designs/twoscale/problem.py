"""The two-scale problem description: a dataclass that round-trips through TOML.

Supports and loads are the regions of the compliance problem (:mod:`designs.compliance.problem`:
boxes in model coordinates or masks). A :class:`Target` asks the nodes of a box (or mask) to
move by a given displacement (Zhu et al. 2017, eq. 13).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field

from torchfem.errors import TorchFEMError

from ..compliance.problem import Box, Load, Support, check_regions, resolve_masks
from ..compliance.problem import Settings as ComplianceSettings
from ..config import (
    Config,
    Fraction,
    Iterations,
    NonNegativeFloat,
    PoissonRatio,
    PositiveFloat,
    PositiveInt,
    load_toml,
    problem_from_base,
    size_keys,
)

GAMUTS = ("2d-cubic", "analytic")


@dataclass
class Target(Config):
    """Target displacement ``displacement`` (one value per axis) of every node in ``box`` (or
    ``mask``), weighted by ``weight`` on the axes in ``dofs`` (the diagonal of D in
    ``(u − û)ᵀ D (u − û)``; the other axes are free)."""

    displacement: list[float]
    box: Box | None = None
    mask: Any = None
    dofs: Annotated[str, Field(pattern="^[xy]+$")] = "xy"
    weight: NonNegativeFloat = 1.0

    def check(self):
        if (self.box is None) == (self.mask is None):
            raise TorchFEMError("each of targets needs exactly one of box or mask")


@dataclass
class Problem(Config):
    """A two-scale topology optimization problem in property space (Zhu et al. 2017, §6) on a
    2D grid of macro cells: every cell holds ``p = [ρ, e…]`` (density and the engineering
    constants of the gamut's symmetry class), constrained by ``Φ(p) ≤ 0``.

    Attributes
    ----------
    name : label of the problem.
    shape : macro cells per axis (2 ints).
    cell_size : macro cell edge length (model units).
    loads : list of :class:`~designs.compliance.problem.Load` (one load case).
    supports : list of :class:`~designs.compliance.problem.Support`.
    targets : list of :class:`Target` (objective ``"target"``).
    gamut : ``"2d-cubic"`` (the shipped cubic microstructure gamut), ``"analytic"`` (E ≤ ρ^q E0,
        isotropic) or the path of a database ``.npz`` (its gamut and its microstructures).
    exponent : q of the analytic gamut.
    nu : Poisson's ratio of the analytic gamut's cells.
    E0 : Young's modulus of the stiffest base material (the gamut's moduli are relative to it).
    E_min : stiffness of void as a fraction of E0 (added to every cell, keeps K regular).
    objective : ``"compliance"`` (fᵀu, eq. 14) or ``"target"`` (eq. 13, plus the compliance and
        mass terms below).
    volfrac : mass budget: mean density ≤ volfrac (None: no budget).
    mass_target, mass_weight : the paper's mass term mass_weight (mean ρ − mass_target)² (eq.
        11 with cell volumes as fractions of the domain); off with weight 0.
    compliance_weight : weight of the compliance (over the start's) beside the target term.
    rmin : radius of the smoothing filter (model units; 0: none).
    smooth : what it smooths: ``"density"`` (as a density filter does; the constants stay
        per cell, bounded by the gamut at the smoothed density) or ``"all"`` the normalized
        properties (the paper's kernel on the material properties, §6.1).
    start : density of the start (None: volfrac, or mass_target, or 0.5).
    constraint : how the per-cell gamut constraints Φ(p_i) ≤ 0 are held: ``"projection"``
        (the physics sees the optimizer's properties moved onto the gamut by a Newton step
        along ∇Φ wherever they lie outside, so every evaluated design is realizable; see
        docs/twoscale.md) or ``"al"`` (an augmented Lagrangian of the constraints beside the
        objective, PolyStress's multiplier updates).
    mu0, mu_max, al_alpha : the augmented Lagrangian's penalty: start, cap and growth per step.
    optimizer : ``"mma"`` or ``"gcmma"`` (conservative steps: target deformations, whose
        displacements are far from convex in the stiffness, send plain MMA's first steps
        hundreds of times away from the target).
    mma_per_step : MMA iterations per step (per multiplier update of ``"al"``).
    move : MMA move limit (normalized property change per iteration).
    max_steps : cap on the steps.
    tol : converged after a step whose every iteration changed the normalized properties the
        physics sees by ≤ tol on average, with the largest Φ ≤ tol_phi.
    tol_phi : the gamut constraint's allowed violation at convergence (normalized distance).
    """

    name: str = "custom"
    shape: Annotated[list[PositiveInt], Field(min_length=2, max_length=2)] = field(
        default_factory=lambda: [48, 12]
    )
    cell_size: PositiveFloat = 1.0
    loads: list[Load] = field(default_factory=list)
    supports: list[Support] = field(default_factory=list)
    targets: list[Target] = field(default_factory=list)
    gamut: Annotated[str, Field(min_length=1)] = "2d-cubic"
    exponent: Annotated[float, Field(ge=1, le=10)] = 3.0
    nu: PoissonRatio = 0.3
    E0: PositiveFloat = 1.0
    E_min: Annotated[float, Field(gt=0, lt=1)] = 1e-9
    objective: Literal["compliance", "target"] = "compliance"
    volfrac: Fraction | None = 0.5
    mass_target: Fraction = 0.5
    mass_weight: NonNegativeFloat = 0.0
    compliance_weight: NonNegativeFloat = 0.0
    rmin: NonNegativeFloat = 1.5
    smooth: Literal["density", "all"] = "density"
    start: Fraction | None = None
    constraint: Literal["projection", "al"] = "projection"
    mu0: PositiveFloat = 10.0
    mu_max: PositiveFloat = 1e4
    al_alpha: Annotated[float, Field(ge=1, le=10)] = 1.2
    optimizer: Literal["mma", "gcmma"] = "mma"
    mma_per_step: Annotated[int, Field(ge=1, le=100)] = 5
    move: Fraction = 0.2
    max_steps: Iterations = 40
    tol: NonNegativeFloat = 0.002
    tol_phi: NonNegativeFloat = 0.002

    def check(self) -> None:
        """The rules between fields (each field's own range is in its type)."""
        checks = [
            (self.mu0 <= self.mu_max, f"need mu0 <= mu_max, got {self.mu0}, {self.mu_max}"),
            (bool(self.supports), "the problem has no supports"),
            (bool(self.loads), "the problem has no loads"),
            (all(ld.case == 0 for ld in self.loads), "two-scale problems have one load case"),
            (
                self.objective != "target" or bool(self.targets),
                "objective 'target' needs targets",
            ),
            (
                self.gamut in GAMUTS or self.gamut.endswith(".npz"),
                f"gamut = {self.gamut!r}: choose {' or '.join(GAMUTS)} or a database .npz file",
            ),
        ]
        for ok, message in checks:
            if not ok:
                raise TorchFEMError(message)
        check_regions(2, {"loads": self.loads, "supports": self.supports})
        for t in self.targets:
            if len(t.displacement) != 2 or (t.box is not None and any(len(c) != 2 for c in t.box)):
                raise TorchFEMError(f"a target needs 2 components and 2D boxes, got {t}")

    @classmethod
    def from_toml(cls, path) -> Problem:
        """Read a problem from a TOML file (``[[loads]]``, ``[[supports]]``, ``[[targets]]``
        tables and top-level scalars; ``base = "cantilever"`` starts from a built-in problem,
        ``nelx``/``nely`` sizing it; a relative ``gamut`` file is found beside the TOML file)."""
        path = Path(path)
        data = load_toml(path)
        resolve_masks(data, path, ("loads", "supports", "targets"))
        gamut = data.get("gamut")
        if isinstance(gamut, str) and gamut.endswith(".npz") and not Path(gamut).is_absolute():
            data["gamut"] = str((path.parent / gamut).resolve())
        from .problems import builtin

        return problem_from_base(cls, data, path, builtin, size_keys("nelx", "nely"))


@dataclass(frozen=True)
class Settings(ComplianceSettings):
    """How a two-scale problem is solved and what the run writes (the compliance design's
    solver and output fields, and the mapping back).

    Attributes
    ----------
    backend : linear solver: ``"auto"``, or one of ``torchfem.linalg.backend_names()``.
    checkpoint_every : save OUT/checkpoint.pt after each step whose MMA iteration count is a
        multiple of this (0: only when stopped by SIGINT/SIGTERM, and at the end).
    progress : show a progress bar on stderr.
    plot : write properties.png (and deformed.png for target problems, microstructure.png when
        mapped back) into the output directory.
    max_memory : refuse a problem whose estimated peak memory exceeds this (bytes, or a size
        such as ``"8GB"``); default: the memory this machine has available.
    map_back : map the cells to the database's microstructures (needs a database gamut).
    candidates : database microstructures nearest to each cell's properties that the tiling
        may choose from (Zhu et al. §7; each also half-period translated).
    tolerance : a candidate is kept when it lies within this normalized distance of the
        cell's nearest one.
    stl : write one STL per material of the full-resolution model (the 2D design extruded).
    depth : voxels through the thickness of the extruded model.
    voxel_size : edge of one voxel in the STL (mm).
    decimate : merge the STL's triangles while its surface moves less than this (mm;
        :func:`fabrication.decimate`, manifold3d); 0 keeps every voxel face.
    seed : random seed of the tiling's initial choice.
    """

    map_back: bool = True
    candidates: Annotated[int, Field(ge=1, le=64)] = 8
    tolerance: Annotated[float, Field(ge=0, le=1)] = 0.03
    stl: bool = True
    depth: Annotated[int, Field(ge=1, le=256)] = 16
    voxel_size: PositiveFloat = 0.1
    decimate: Annotated[float, Field(ge=0, le=10)] = 0.02
    seed: Annotated[int, Field(ge=0, lt=2**32)] = 0
