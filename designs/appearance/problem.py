"""The problems and settings of structure-and-appearance design (Martínez et al. 2015).

A 2D problem is resolution independent: supports, loads and passive regions are boxes in unit
coordinates of the design domain (``(0, 0)`` bottom left, ``(1, 1)`` top right), so the same
description is discretized on every level of the multi-resolution scheme. The exemplar (a
procedural pattern or an image file) is part of the problem, so a TOML file and the command line
carry it. Names shared with the compliance design mean the same there (``volfrac``, ``vmin``,
``penal``, ``pedersen_mu``, ``E0``, ``E_min``, ``nu``, ``rmin``, ``self_weight``,
``symmetry``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

from pydantic import ByteSize, Field

from torchfem.errors import TorchFEMError

from ..config import (
    Config,
    Fraction,
    Iterations,
    IterationsOrZero,
    NonNegativeFloat,
    NonNegativeInt,
    PoissonRatio,
    PositiveFloat,
    PositiveInt,
    Seed,
    UnitInterval,
    load_toml,
    problem_from_base,
    resolve_file,
    shape_sizes,
)
from ..stress_keys import (
    KsRho,
    NormalizationAlpha,
    PnormP,
    RelaxationEps,
    RelaxationQ,
    SigmaAllow,
    StressMethod,
    StressRelaxation,
    drop_idle_stress_keys,
)
from .exemplars import PROCEDURAL

__all__ = ["Load", "Problem", "Region", "Settings", "Support"]

#: A point of the unit square.
UnitPoint = Annotated[list[UnitInterval], Field(min_length=2, max_length=2)]
#: A box ``[[x0, y0], [x1, y1]]`` in unit coordinates of the domain.
UnitBox = Annotated[list[UnitPoint], Field(min_length=2, max_length=2)]


def _check_box(box, what: str) -> None:
    (x0, y0), (x1, y1) = box
    if x1 < x0 or y1 < y0:
        raise TorchFEMError(f"{what} box {box} needs x0 <= x1 and y0 <= y1")


@dataclass
class Support(Config):
    """Fix the nodes in ``box`` along ``dofs`` (``"xy"``, ``"x"`` or ``"y"``); a thin box
    catches the nodes within half a cell of it on every level."""

    box: UnitBox
    dofs: Annotated[str, Field(pattern="^(xy|yx|x|y)$")] = "xy"

    def check(self):
        _check_box(self.box, "a support")


@dataclass
class Load(Config):
    """A total force ``force`` (fx, fy) shared equally by the nodes in ``box``."""

    box: UnitBox
    force: Annotated[list[float], Field(min_length=2, max_length=2)]

    def check(self):
        _check_box(self.box, "a load")


@dataclass
class Region(Config):
    """The cells that overlap ``box`` (so a thin strip survives on coarse levels), fixed to
    density ``value`` (1 solid, 0 void; where regions overlap the larger value wins)."""

    box: UnitBox
    value: UnitInterval = 1.0

    def check(self):
        _check_box(self.box, "a passive")


@dataclass
class Problem(Config):
    """A 2D structure-and-appearance problem: minimize the appearance energy of ``exemplar``
    under ``C <= α C_opt`` and ``vmin <= V <= volfrac`` (Martínez et al. 2015, eq. 1).

    Attributes
    ----------
    name : label of the problem.
    shape : cells of the finest grid along x and y (unit cells).
    supports : list of :class:`Support` (boxes in unit coordinates).
    loads : list of :class:`Load` (total forces on boxes).
    passive : list of :class:`Region`, cells fixed solid (1) or void (0).
    symmetry : mirror axes: ``"x"`` mirrors about the vertical mid-line, ``"y"`` about the
        horizontal one (Kosaka & Swan 1999; Martínez et al. 2015 §5.2).
    self_weight : gravity times density (force per unit area, downwards); with self-weight the
        stiffness follows Pedersen's law (Martínez et al. 2015 §5.1).
    volfrac : upper volume bound v_max (fraction of the whole domain).
    vmin : lower volume bound (a self-weight problem without loads needs vmin > 0).
    E0 : Young's modulus of the solid.
    E_min : Young's modulus of void.
    nu : Poisson's ratio.
    penal : SIMP penalization p.
    pedersen_mu : μ of Pedersen's law (self-weight only).
    rmin : filter radius, in cells of each level.
    exemplar : the pattern: a procedural name (cells, grid, sponge, web) or an image file.
    exemplar_size : width and height in pixels of a procedural exemplar.
    exemplar_feature : feature size in pixels of a procedural exemplar.
    exemplar_invert : swap solid and void of the exemplar (dark pixels solid for an image).
    exemplar_seed : seed of a procedural exemplar.
    sigma_allow : a stress limit (None: none): the largest relaxed solid von Mises stress at the
        cells' centroids (units of E0 × strain; each level spans the same domain, so the limit
        means the same on every level) becomes one more GCMMA constraint on every level
        (:mod:`designs.stress.constraint`); needs the settings' filter ``"none"``.
    stress_method, pnorm_p, ks_rho, stress_relaxation, relaxation_q, relaxation_eps,
        normalization_alpha : the aggregate, the relaxation and the adaptive normalization, as
        in the compliance problem (:class:`designs.compliance.Problem`).
    """

    name: str = "custom"
    shape: Annotated[list[PositiveInt], Field(min_length=2, max_length=2)] = field(
        default_factory=lambda: [160, 80]
    )
    supports: list[Support] = field(default_factory=list)
    loads: list[Load] = field(default_factory=list)
    passive: list[Region] = field(default_factory=list)
    symmetry: list[Literal["x", "y"]] = field(default_factory=list)
    self_weight: NonNegativeFloat = 0.0
    volfrac: Fraction = 0.35
    vmin: Annotated[float, Field(ge=0, lt=1)] = 0.0
    E0: PositiveFloat = 1.0
    E_min: NonNegativeFloat = 1e-9
    nu: PoissonRatio = 0.3
    penal: Annotated[float, Field(ge=1, le=10)] = 3.0
    pedersen_mu: Annotated[float, Field(gt=0, le=1)] = 0.25
    rmin: PositiveFloat = 1.5
    exemplar: Annotated[str, Field(min_length=1)] = "cells"
    exemplar_size: Annotated[int, Field(ge=4, le=8192)] = 200
    exemplar_feature: Annotated[float, Field(gt=1)] = 20.0
    exemplar_invert: bool = False
    exemplar_seed: Seed = 0
    sigma_allow: SigmaAllow = None
    stress_method: StressMethod = "pnorm"
    pnorm_p: PnormP = 8.0
    ks_rho: KsRho = 50.0
    stress_relaxation: StressRelaxation = "qp"
    relaxation_q: RelaxationQ = 0.5
    relaxation_eps: RelaxationEps = 0.2
    normalization_alpha: NormalizationAlpha = 0.5

    @property
    def nelx(self) -> int:
        return self.shape[0]

    @property
    def nely(self) -> int:
        return self.shape[1]

    def check(self) -> None:
        """The rules between fields (each field's own range is in its type)."""
        if min(self.shape) < 2:
            raise TorchFEMError(f"shape needs at least 2 cells per axis, got {self.shape}")
        if not self.supports:
            raise TorchFEMError(
                "the problem has no supports: fix at least one region ([[supports]] box = ...)"
            )
        if not self.loads and self.self_weight == 0:
            raise TorchFEMError("the problem has no loads: add loads or a self_weight")
        if self.vmin >= self.volfrac:
            raise TorchFEMError(
                f"vmin ({self.vmin}) must not exceed (nor equal) volfrac ({self.volfrac})"
            )
        if self.self_weight > 0 and not self.loads and self.vmin <= 0:
            raise TorchFEMError(
                "a self-weight problem without external loads needs vmin > 0 (the empty shape "
                "is otherwise optimal, Martínez et al. 2015 §5.1)"
            )
        if len(set(self.symmetry)) != len(self.symmetry):
            raise TorchFEMError(f"symmetry lists an axis twice: {self.symmetry}")
        if self.E_min >= self.E0:
            raise TorchFEMError(f"need E_min < E0, got {self.E_min}, {self.E0}")

    def to_dict(self) -> dict:
        """Plain dict with the keys of the TOML file (None entries dropped, and the stress keys
        at their defaults while ``sigma_allow`` is unset)."""
        return drop_idle_stress_keys(super().to_dict())

    @classmethod
    def from_toml(cls, path) -> Problem:
        """Read a problem from a TOML file (``[[supports]]``, ``[[loads]]``, ``[[passive]]``
        tables and top-level keys; ``base = "bridge"`` starts from a built-in problem, which
        ``shape`` resizes; an exemplar image path is relative to the file)."""
        path = Path(path)
        data = load_toml(path)
        data = resolve_file(data, "exemplar", path, keep=PROCEDURAL)
        from .problems import builtin

        return problem_from_base(cls, data, path, builtin, shape_sizes(path, ("nelx", "nely")))


# iteration caps of the paper's three levels, coarsest first (§4), and of the C_opt runs
PAPER_ITERATIONS = (40, 20, 10)
PAPER_COPT_ITERATIONS = (100, 50, 25)


def _per_level(given, paper, levels):
    """``given``, or the paper's caps of the coarsest ``levels`` levels (the last repeated)."""
    if given is not None:
        return list(given)
    return [paper[min(k, len(paper) - 1)] for k in range(levels)]


#: PatchMatch rounds: a handful converge (the paper uses one per iteration); the cap keeps a typo
#: from running for hours
Passes = Annotated[int, Field(ge=1, le=100)]


@dataclass(frozen=True)
class Settings(Config):
    """How a structure-and-appearance problem is solved (defaults: the paper's method).

    Attributes
    ----------
    alpha : compliance relaxation: C_max = alpha · C_opt (>= 1).
    delta : neighbourhood half-size δ (N = 2δ + 1 = 15).
    r : exponent of the appearance energy (> 1).
    eps : regularization ε of the energy's derivative.
    lambda_occ : weight of the occurrence term of the matching.
    levels : resolution levels (grid and exemplar halve per level).
    iterations : iteration caps per level, coarsest first (default 40, 20, 10).
    tol : stop a level when ‖∇A‖ / ‖A‖ < tol.
    copt_iterations : MMA iteration caps per level of the C_opt runs (default 100, 50, 25).
    copt_tol : stop a C_opt run when the largest density change is <= copt_tol.
    match_passes : PatchMatch rounds per iteration.
    first_match_passes : PatchMatch rounds on a level's first iteration (which also propagates
        with jumps 8, 4, 2, 1).
    move : GCMMA move limit.
    move_copt : MMA move limit of the C_opt runs.
    max_inner : GCMMA inner-iteration cap.
    raa_memory : GCMMA starts each step's curvatures at no less than this fraction of the
        previous step's (Svanberg 2002; 0: from the gradients alone), see torchfem.optim.GCMMA.
    filter : "none" or "sensitivity" (Sigmund's filter on the compliance gradient in the
        appearance phase, as the paper; C_opt always filters, except under self-weight).
    feasibility_iterations : extra iterations at the finest level while C > C_max (1 + 1e-3) or
        a volume bound is violated by more than 0.1 % (0 disables).
    margin : GCMMA's constraint is C <= (1 − margin) C_max, so the final design keeps C <= C_max.
    weighted_sum : None (the constrained form), or λ to minimize A/|A| + λ C/C_opt (eq. 1) under
        the volume bounds only (the baseline of Fig. 5; alpha is then unused).
    seed : seed of the random initial matches and of PatchMatch's random search.
    backend : linear solver (see torchfem.linalg).
    checkpoint_every : save OUT/checkpoint.pt every this many iterations (0: only when stopped
        by SIGINT/SIGTERM, and at the end); needs an output directory.
    progress : show a progress bar on stderr.
    plot : write panel.png (planes.png for interleaved planes) into the output directory.
    cut : write the laser-cut outlines (shape.svg and shape.dxf; plank_a/b.svg).
    cell_size_mm : edge of one cell in the cut files, in mm.
    max_memory : refuse a problem whose estimated peak memory exceeds this (bytes, or a size
        such as "8GB"); default: the memory this machine has available.
    """

    alpha: float = 1.2
    delta: PositiveInt = 7
    r: float = 1.2
    eps: PositiveFloat = 1e-4
    lambda_occ: NonNegativeFloat = 20.0
    levels: Annotated[int, Field(ge=1, le=8)] = 3
    iterations: list[IterationsOrZero] | None = None
    tol: NonNegativeFloat = 1e-3
    copt_iterations: list[Iterations] | None = None
    copt_tol: NonNegativeFloat = 0.01
    match_passes: Passes = 1
    first_match_passes: Passes = 3
    move: Fraction = 0.3
    move_copt: Fraction = 0.2
    max_inner: Iterations = 10
    raa_memory: UnitInterval = 0.0
    filter: Literal["none", "sensitivity"] = "none"
    feasibility_iterations: IterationsOrZero = 20
    margin: Annotated[float, Field(ge=0, lt=0.5)] = 1e-3
    weighted_sum: NonNegativeFloat | None = None
    seed: Seed = 0
    backend: str = "auto"
    checkpoint_every: NonNegativeInt = 10
    progress: bool = True
    plot: bool = True
    cut: bool = True
    cell_size_mm: PositiveFloat = 1.0
    max_memory: ByteSize | None = None

    @property
    def caps(self) -> list[int]:
        """The appearance iteration cap of every level, coarsest first."""
        return _per_level(self.iterations, PAPER_ITERATIONS, self.levels)

    @property
    def copt_caps(self) -> list[int]:
        """The C_opt (MMA) iteration cap of every level, coarsest first."""
        return _per_level(self.copt_iterations, PAPER_COPT_ITERATIONS, self.levels)

    def check(self) -> None:
        from torchfem.linalg import backend_names

        if not self.alpha >= 1:
            raise TorchFEMError(f"alpha must be >= 1 (C_max = alpha * C_opt), got {self.alpha}")
        if not self.r > 1:
            raise TorchFEMError(f"r must be > 1 for a differentiable energy, got {self.r}")
        if len(self.caps) != self.levels or len(self.copt_caps) != self.levels:
            raise TorchFEMError(
                f"iterations and copt_iterations need {self.levels} counts (one per level), "
                f"got {self.caps} and {self.copt_caps}"
            )
        names = ["auto", *backend_names()]  # whether it loads here is checked when it runs
        if self.backend not in names:
            raise TorchFEMError(f"backend = {self.backend!r}: choose one of {', '.join(names)}")
