"""The stress problem description: a dataclass that round-trips through TOML.

Regions (loads, supports, passive cells, cells outside the domain) are the boxes or masks of
the compliance problem (:mod:`designs.compliance.problem`), in model coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

from pydantic import ByteSize, Field

from torchfem.errors import TorchFEMError

from ..compliance.problem import Load, Region, Support, check_regions, resolve_masks
from ..config import (
    Config,
    Fraction,
    Iterations,
    NonNegativeFloat,
    NonNegativeInt,
    PoissonRatio,
    PositiveFloat,
    PositiveInt,
    UnitInterval,
    load_toml,
    problem_from_base,
    size_keys,
)


@dataclass
class Problem(Config):
    """A stress-based topology optimization problem on a structured grid.

    Three formulations share the fields (``formulation``):

    * ``"volume"``: the least volume whose stress stays under ``sigma_allow`` everywhere
      (PolyStress, Giraldo-Londoño & Paulino 2021), with local constraints;
    * ``"stress"``: the least maximum stress at the volume ``volfrac``, by bisection on the
      limit of the volume formulation (:mod:`designs.stress.minmax`; ``sigma_allow`` is the
      first guess);
    * ``"compliance"``: the least compliance at ``volfrac`` with the stress under
      ``sigma_allow``.

    The stress of a cell is its solid von Mises stress at the centroid, times the relaxation
    η(x) (``relaxation``), over ``sigma_allow``; ``method`` hands it to the optimizer as one
    constraint per cell in an augmented Lagrangian (``"local-al"``) or as one aggregate
    (``"pnorm"``, ``"ks"``) rescaled towards the true maximum each iteration (Le et al. 2010).
    An aggregate cannot stand alone beside the volume: a uniform field's relaxed stress does not
    depend on its density, so void meets it (PolyStress's vanishing constraint per cell, whose
    cubic term grows without bound as a stressed cell empties, does not have this flaw).

    Attributes
    ----------
    name : label of the problem.
    shape : cells per axis (2 or 3 ints).
    cell_size : cell edge length (model units; the built-ins use mm).
    outside : list of :class:`~designs.compliance.problem.Region` boxes or masks of cells that
        are not part of the domain (the cut-out of an L-bracket): void, outside the filter and
        the volume.
    passive : list of :class:`~designs.compliance.problem.Region` (value 1 = solid, 0 = void).
    loads : list of :class:`~designs.compliance.problem.Load` (one load case).
    supports : list of :class:`~designs.compliance.problem.Support`.
    E0 : Young's modulus of the solid (MPa for the built-ins).
    E_min : Young's modulus of void, as a fraction of E0.
    nu : Poisson's ratio.
    thickness : out-of-plane thickness of a 2D problem.
    penal : SIMP exponent p of the stiffness E0 (E_min + (1 − E_min) ρ^p).
    rmin : density filter radius (model units).
    filter_exponent : q of the filter weights (1 − d / rmin)^q (PolyStress: 3).
    beta_start, beta_max, beta_step : the threshold projection's β starts at beta_start and grows
        by beta_step every ``beta_every`` steps up to beta_max (PolyStress: 1, 10, 1, 5).
    beta_every : steps between β increments.
    eta : the projection's threshold.
    start : the initial density of every design cell (PolyStress: 0.5); the ``"compliance"``
        formulation starts at ``volfrac``.
    formulation : ``"volume"``, ``"stress"`` or ``"compliance"`` (see above).
    method : ``"local-al"``, ``"pnorm"`` or ``"ks"``.
    sigma_allow : the stress limit σ_lim (MPa for the built-ins).
    volfrac : the volume of the ``"stress"`` and ``"compliance"`` formulations.
    bisection_runs : the ``"stress"`` formulation's cap on volume runs.
    tol_volume : the ``"stress"`` formulation stops at a run whose volume is within this of
        volfrac.
    relaxation : η(x): ``"stiffness"`` (the stiffness law E(ρ)/E0, PolyStress), ``"qp"``
        (ρ^q, Bruggi 2008) or ``"epsilon"`` (Cheng & Guo 1997).
    relaxation_q, relaxation_eps : q of ``"qp"``, ε of ``"epsilon"``.
    pnorm_p : the p-norm's exponent.
    ks_rho : the KS aggregate's ρ.
    normalization_alpha : damping α of the adaptive normalization (1: none).
    mu0, mu_max, al_alpha : the augmented Lagrangian's penalty: start, cap, growth per step.
    mma_per_step : MMA iterations per step (per multiplier update of ``"local-al"``).
    move : MMA move limit (density change per iteration).
    max_steps : cap on the steps (each of ``mma_per_step`` iterations).
    tol : converged when the mean density change is <= tol …
    tol_stress : … and the largest relaxed stress ratio is <= 1 + tol_stress, with β at
        beta_max.
    threshold : density level of the thresholded design and of the smooth outline checked by
        fresh solves at the end.
    corrections : when, with β at beta_max, the smooth outline's stress exceeds σ_lim (1 +
        tol_threshold), lower the limits of the cells where it does by their excess (see
        :meth:`~designs.stress.StressModel.correct`) and continue for ``correction_steps``
        steps, at most this many times (0, the default: report the excess only; see
        docs/stress.md for what a correction costs).
    correction_steps : steps after each correction.
    tol_threshold : the thresholded design's (the outline's) allowed excess over σ_lim.
    """

    name: str = "custom"
    shape: Annotated[list[PositiveInt], Field(min_length=2, max_length=3)] = field(
        default_factory=lambda: [100, 100]
    )
    cell_size: PositiveFloat = 1.0
    outside: list[Region] = field(default_factory=list)
    passive: list[Region] = field(default_factory=list)
    loads: list[Load] = field(default_factory=list)
    supports: list[Support] = field(default_factory=list)
    E0: PositiveFloat = 70e3
    E_min: Annotated[float, Field(gt=0, lt=1)] = 1e-8
    nu: PoissonRatio = 0.25
    thickness: PositiveFloat = 1.0
    penal: Annotated[float, Field(ge=1, le=10)] = 3.5
    rmin: PositiveFloat = 5.0
    filter_exponent: Annotated[float, Field(gt=0, le=10)] = 3.0
    beta_start: Annotated[float, Field(gt=0, le=1000)] = 1.0
    beta_max: Annotated[float, Field(gt=0, le=1000)] = 10.0
    beta_step: NonNegativeFloat = 1.0
    beta_every: PositiveInt = 5
    eta: Annotated[float, Field(gt=0, lt=1)] = 0.5
    start: Annotated[float, Field(gt=0, le=1)] = 0.5
    formulation: Literal["volume", "stress", "compliance"] = "volume"
    method: Literal["local-al", "pnorm", "ks"] = "local-al"
    sigma_allow: PositiveFloat = 100.0
    volfrac: Fraction = 0.4
    bisection_runs: Annotated[int, Field(ge=1, le=30)] = 8
    tol_volume: Annotated[float, Field(gt=0, lt=1)] = 0.005
    relaxation: Literal["stiffness", "qp", "epsilon"] = "stiffness"
    relaxation_q: Annotated[float, Field(gt=0, le=1)] = 0.5
    relaxation_eps: Annotated[float, Field(gt=0, lt=1)] = 0.2
    pnorm_p: Annotated[float, Field(ge=1, le=64)] = 8.0
    ks_rho: Annotated[float, Field(gt=0, le=1000)] = 50.0
    normalization_alpha: Annotated[float, Field(gt=0, le=1)] = 0.5
    mu0: PositiveFloat = 10.0
    mu_max: PositiveFloat = 1e4
    al_alpha: Annotated[float, Field(ge=1, le=10)] = 1.1
    mma_per_step: Annotated[int, Field(ge=1, le=100)] = 5
    move: Fraction = 0.15
    max_steps: Iterations = 150
    tol: NonNegativeFloat = 0.002
    tol_stress: NonNegativeFloat = 0.003
    threshold: UnitInterval = 0.5
    corrections: Annotated[int, Field(ge=0, le=20)] = 0
    correction_steps: Annotated[int, Field(ge=1, le=1000)] = 10
    tol_threshold: NonNegativeFloat = 0.01

    @property
    def dim(self) -> int:
        return len(self.shape)

    def check(self) -> None:
        """The rules between fields (each field's own range is in its type)."""
        checks = [
            (self.beta_start <= self.beta_max, "need beta_start <= beta_max"),
            (self.mu0 <= self.mu_max, f"need mu0 <= mu_max, got {self.mu0}, {self.mu_max}"),
            (
                not (self.formulation != "compliance" and self.method != "local-al"),
                f"method {self.method!r} needs formulation 'compliance': beside the volume alone "
                "an aggregated relaxed stress is met by void; use method 'local-al'",
            ),
            (bool(self.supports), "the problem has no supports"),
            (bool(self.loads), "the problem has no loads"),
            (
                all(ld.case == 0 for ld in self.loads),
                "stress problems have one load case (case = 0)",
            ),
        ]
        for ok, message in checks:
            if not ok:
                raise TorchFEMError(message)
        regions = {"loads": self.loads, "supports": self.supports, "passive": self.passive}
        check_regions(self.dim, {**regions, "outside": self.outside})

    @classmethod
    def from_toml(cls, path) -> Problem:
        """Read a problem from a TOML file (``[[loads]]``, ``[[supports]]``, ``[[passive]]``,
        ``[[outside]]`` tables and top-level scalars; ``base = "lbracket"`` starts from a
        built-in problem, ``nelx = N`` sizing it)."""
        path = Path(path)
        data = load_toml(path)
        resolve_masks(data, path, ("loads", "supports", "passive", "outside"))
        from .problems import builtin

        return problem_from_base(cls, data, path, builtin, size_keys("nelx", "nelz"))


@dataclass(frozen=True)
class Settings(Config):
    """How a stress problem is solved and what the run writes.

    Attributes
    ----------
    backend : linear solver: ``"auto"``, or one of ``torchfem.linalg.backend_names()``.
    checkpoint_every : save OUT/checkpoint.pt after each step whose MMA iteration count is a
        multiple of this (0: only when stopped by SIGINT/SIGTERM, and at the end); needs an
        output directory.
    progress : show a progress bar on stderr.
    plot : write design.png and stress.png into the output directory.
    max_memory : refuse a problem whose estimated peak memory exceeds this (bytes, or a size
        such as ``"8GB"``); default: the memory this machine has available.
    """

    backend: str = "auto"
    checkpoint_every: NonNegativeInt = 10
    progress: bool = True
    plot: bool = True
    max_memory: ByteSize | None = None

    def check(self) -> None:
        from torchfem.linalg import backend_names

        names = ["auto", *backend_names()]
        if self.backend not in names:
            raise TorchFEMError(f"backend = {self.backend!r}: choose one of {', '.join(names)}")
