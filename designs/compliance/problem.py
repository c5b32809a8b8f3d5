"""The compliance problem description: a dataclass that round-trips through TOML.

Regions (loads, supports, passive and fixed cells) are boxes ``[[lo...], [hi...]]`` in model
coordinates (cells have edge ``cell_size``, the grid starts at the origin, y up) or boolean
masks: a ``.npy`` file or a nested list shaped like the grid's cells (``shape``) or nodes
(``shape + 1``). A support given by a cell mask fixes every node of the masked cells, so a
support can follow a drawn region of the design domain.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import ByteSize, Field

from torchfem.errors import TorchFEMError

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
    check_stress_limit,
    drop_idle_stress_keys,
)

FILTERS = ("sensitivity", "density", "none")
OPTIMIZERS = ("oc", "mma", "gcmma")
INTERPOLATIONS = ("simp", "ramp", "pedersen")
AXES = "xyz"

#: A box ``[[lo...], [hi...]]`` in model coordinates.
Box = Annotated[
    list[Annotated[list[float], Field(min_length=2, max_length=3)]],
    Field(min_length=2, max_length=2),
]


def _one_region(entry, what: str) -> None:
    if (entry.box is None) == (entry.mask is None):
        raise TorchFEMError(f"each of {what} needs exactly one of box or mask")


@dataclass
class Load(Config):
    """Nodal force ``force`` on every node in ``box`` (or ``mask``); with ``total = true`` the
    force is split evenly over the selected nodes. ``case`` numbers the load case."""

    force: list[float]
    box: Box | None = None
    mask: Any = None
    case: NonNegativeInt = 0
    total: bool = False

    def check(self):
        _one_region(self, "loads")


@dataclass
class Support(Config):
    """Clamp the ``dofs`` (e.g. ``"xy"``, ``"y"``; default all) of the nodes in ``box`` or
    ``mask``."""

    box: Box | None = None
    mask: Any = None
    dofs: Annotated[str, Field(pattern="^[xyz]+$")] | None = None

    def check(self):
        _one_region(self, "supports")


@dataclass
class Region(Config):
    """Cells whose centres lie in ``box`` (or in ``mask``), fixed to density ``value``."""

    box: Box | None = None
    mask: Any = None
    value: UnitInterval = 1.0

    def check(self):
        _one_region(self, "passive")


def check_regions(dim: int, groups: dict) -> None:
    """The rules of regions in a ``dim``-D problem, ``groups`` the entries by name (``"loads"``,
    ``"supports"``, ``"passive"`` …): every load force has ``dim`` components, every box
    ``dim`` coordinates per corner, and every support's dofs are axes of the problem (all of
    them when unset, filled in here)."""
    for load in groups.get("loads", []):
        if len(load.force) != dim:
            raise TorchFEMError(f"load force {load.force} must have {dim} components")
    for group, entries in groups.items():
        for entry in entries:
            if entry.box is not None and any(len(c) != dim for c in entry.box):
                raise TorchFEMError(
                    f"a box of {group} needs {dim} coordinates per corner, got {entry.box}"
                )
    for s in groups.get("supports", []):
        if s.dofs is None:
            s.dofs = AXES[:dim]
        if any(a not in AXES[:dim] for a in s.dofs):
            raise TorchFEMError(f"support dofs {s.dofs!r} must be among {AXES[:dim]!r}")


def resolve_masks(data: dict, path: Path, keys) -> None:
    """Make the ``mask`` files of the regions under ``keys`` of a TOML table relative to the
    TOML file ``path`` (in place)."""
    for key in keys:
        for entry in data.get(key, []) if isinstance(data.get(key), list) else []:
            if isinstance(entry, dict) and isinstance(entry.get("mask"), str):
                entry["mask"] = str((path.parent / entry["mask"]).resolve())


@dataclass
class Problem(Config):
    """A minimum-compliance topology optimization problem on a structured grid.

    Attributes
    ----------
    name : label of the problem.
    shape : cells per axis (2 or 3 ints).
    cell_size : cell edge length (model units).
    volfrac : upper volume bound v_max (fraction of the whole domain).
    vmin : lower volume bound (self-weight problems need vmin > 0).
    penal : penalization exponent p of the interpolation law (1 to 10; SIMP uses 3).
    interpolation : stiffness law: ``"simp"``, ``"ramp"`` or ``"pedersen"`` (Pedersen's
        low-density law for self-weight, Martínez et al. 2015 eq. 3).
    E0 : Young's modulus of the solid.
    E_min : Young's modulus of void (keeps K non-singular).
    nu : Poisson's ratio.
    ramp_q : q of the RAMP law.
    pedersen_mu : μ of Pedersen's law.
    rmin : filter radius (model units).
    filter : ``"sensitivity"`` (Sigmund's), ``"density"`` or ``"none"``.
    heaviside : add a Heaviside projection after the density filter, with β doubling every
        ``beta_every`` iterations from 1 up to ``beta_max``.
    beta_max : the projection's final sharpness β.
    beta_every : iterations between doublings of β.
    optimizer : ``"oc"``, ``"mma"`` or ``"gcmma"``.
    move : move limit of a step (density change).
    max_iter : iteration cap.
    tol : stop when the largest density change is <= tol (top88: 0.01).
    loads : list of :class:`Load`.
    supports : list of :class:`Support`.
    case_weights : weight of each load case in the objective (default 1 each).
    passive : list of :class:`Region` (value 1 = solid, 0 = void, anything else fixed there).
    self_weight : gravity g; adds ``−g x_e V_e / k`` along −y on each of a cell's k nodes.
    symmetry : axes (``"x"``, ``"y"``, ``"z"``) of mirror planes through the domain's centre;
        only one half (quarter …) of the cells are design variables (Martínez et al. 2015
        §5.2).
    sigma_allow : a stress limit (None: none): the largest relaxed solid von Mises stress at
        the cells' centroids, over every load case, in units of E0 × strain, becomes one more
        MMA/GCMMA constraint (:mod:`designs.stress.constraint`); needs optimizer ``"mma"`` or
        ``"gcmma"`` and filter ``"density"`` or ``"none"``.
    stress_method : its aggregate, ``"pnorm"`` (exponent ``pnorm_p``) or ``"ks"`` (``ks_rho``),
        rescaled towards the true maximum every iteration (Le et al. 2010; damping
        ``normalization_alpha``, 1: none).
    pnorm_p, ks_rho : the aggregates' parameters.
    stress_relaxation : η(ρ) of the relaxed stress η σ: ``"qp"`` (ρ^q, q = ``relaxation_q``),
        ``"epsilon"`` (ε = ``relaxation_eps``) or ``"stiffness"`` (E(ρ)/E0).
    relaxation_q, relaxation_eps : q of ``"qp"``, ε of ``"epsilon"``.
    normalization_alpha : damping α of the adaptive normalization.
    """

    name: str = "custom"
    shape: Annotated[list[PositiveInt], Field(min_length=2, max_length=3)] = field(
        default_factory=lambda: [60, 20]
    )
    cell_size: PositiveFloat = 1.0
    volfrac: Fraction = 0.5
    vmin: Annotated[float, Field(ge=0, lt=1)] = 0.0
    penal: Annotated[float, Field(ge=1, le=10)] = 3.0
    interpolation: Literal["simp", "ramp", "pedersen"] = "simp"
    E0: PositiveFloat = 1.0
    E_min: NonNegativeFloat = 1e-9
    nu: PoissonRatio = 0.3
    ramp_q: NonNegativeFloat = 8.0
    pedersen_mu: NonNegativeFloat = 0.25
    rmin: PositiveFloat = 1.5
    filter: Literal["sensitivity", "density", "none"] = "sensitivity"
    heaviside: bool = False
    beta_max: Annotated[float, Field(ge=1)] = 32.0
    beta_every: PositiveInt = 40
    optimizer: Literal["oc", "mma", "gcmma"] = "oc"
    move: Fraction = 0.2
    max_iter: Iterations = 200
    tol: NonNegativeFloat = 0.01
    loads: list[Load] = field(default_factory=list)
    supports: list[Support] = field(default_factory=list)
    case_weights: list[NonNegativeFloat] | None = None
    passive: list[Region] = field(default_factory=list)
    self_weight: NonNegativeFloat = 0.0
    symmetry: list[Literal["x", "y", "z"]] = field(default_factory=list)
    sigma_allow: SigmaAllow = None
    stress_method: StressMethod = "pnorm"
    pnorm_p: PnormP = 8.0
    ks_rho: KsRho = 50.0
    stress_relaxation: StressRelaxation = "qp"
    relaxation_q: RelaxationQ = 0.5
    relaxation_eps: RelaxationEps = 0.2
    normalization_alpha: NormalizationAlpha = 0.5

    @property
    def dim(self) -> int:
        return len(self.shape)

    def check(self) -> None:
        """The rules between fields (each field's own range is in its type)."""
        checks = [
            (self.vmin < self.volfrac, f"need vmin < volfrac, got {self.vmin} and {self.volfrac}"),
            (self.E_min < self.E0, f"need E_min < E0, got {self.E_min}, {self.E0}"),
            (
                all(a in AXES[: self.dim] for a in self.symmetry),
                f"symmetry axes must be among {AXES[: self.dim]!r}, got {self.symmetry}",
            ),
            (
                not (self.heaviside and self.filter != "density"),
                "heaviside projection needs filter = 'density'",
            ),
            (
                not (self.optimizer == "oc" and self.vmin > 0),
                "OC handles one volume bound: use optimizer 'mma' or 'gcmma' with vmin > 0",
            ),
            (
                not (self.optimizer == "oc" and self.heaviside),
                "the Heaviside projection makes the volume non-linear in x, which OC's bisection "
                "assumes linear: use optimizer 'mma' or 'gcmma' with it",
            ),
            (
                not (self.optimizer == "gcmma" and self.filter == "sensitivity"),
                "GCMMA needs true gradients (its inner loop tests the approximation against "
                "function values): use filter 'density' or 'none' with it",
            ),
            (bool(self.supports), "the problem has no supports"),
            (bool(self.loads) or self.self_weight > 0, "the problem has no loads"),
        ]
        for ok, message in checks:
            if not ok:
                raise TorchFEMError(message)
        check_stress_limit(self.sigma_allow, optimizer=self.optimizer, filter=self.filter)
        check_regions(self.dim, {"loads": self.loads, "supports": self.supports})
        n_cases = max((ld.case for ld in self.loads), default=0) + 1
        if self.case_weights is not None and len(self.case_weights) != n_cases:
            raise TorchFEMError(
                f"case_weights has {len(self.case_weights)} entries for {n_cases} load cases"
            )

    def to_dict(self) -> dict:
        """Plain dict with the keys of the TOML file (None entries dropped, and the stress keys
        at their defaults while ``sigma_allow`` is unset)."""
        return drop_idle_stress_keys(super().to_dict())

    @classmethod
    def from_toml(cls, path) -> Problem:
        """Read a problem from a TOML file (``[[loads]]``, ``[[supports]]``, ``[[passive]]``
        tables and top-level scalars; a ``base = "mbb"`` key starts from a built-in problem
        sized by ``shape``)."""
        path = Path(path)
        data = load_toml(path)
        resolve_masks(data, path, ("loads", "supports", "passive"))
        from .problems import builtin

        return problem_from_base(cls, data, path, builtin, shape_sizes(path))


@dataclass(frozen=True)
class Settings(Config):
    """How a compliance problem is solved and what the run writes.

    Attributes
    ----------
    backend : linear solver: ``"auto"``, or one of ``torchfem.linalg.backend_names()``
        (``"pardiso"``, ``"splu"``, ``"pcg"``, ``"amg"``, ``"multigrid"``; those that load here:
        ``available_backends()``).
    checkpoint_every : save OUT/checkpoint.pt every this many iterations (0: only when stopped
        by SIGINT/SIGTERM, and at the end); needs an output directory.
    progress : show a progress bar on stderr.
    plot : write convergence.png and design.png into the output directory.
    max_memory : refuse a problem whose estimated peak memory exceeds this (bytes, or a size
        such as ``"8GB"``, ``"512MiB"``); default: the memory this machine has available.
    """

    backend: str = "auto"
    checkpoint_every: NonNegativeInt = 10
    progress: bool = True
    plot: bool = True
    max_memory: ByteSize | None = None

    def check(self) -> None:
        from torchfem.linalg import backend_names

        names = ["auto", *backend_names()]  # whether it loads here is checked when it runs
        if self.backend not in names:
            raise TorchFEMError(f"backend = {self.backend!r}: choose one of {', '.join(names)}")
