"""The compliance problem description: a dataclass that round-trips through TOML.

Regions (loads, supports, passive and fixed cells) are boxes ``[[lo...], [hi...]]`` in model
coordinates (cells have edge ``cell_size``, the grid starts at the origin, y up) or boolean
masks: a ``.npy`` file or a nested list shaped like the grid's cells (``shape``) or nodes
(``shape + 1``). A support given by a cell mask fixes every node of the masked cells, so a
support can follow a drawn region of the design domain.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from torchfem.errors import TorchFEMError

FILTERS = ("sensitivity", "density", "none")
OPTIMIZERS = ("oc", "mma", "gcmma")
INTERPOLATIONS = ("simp", "ramp", "pedersen")
AXES = "xyz"


@dataclass
class Load:
    """Nodal force ``force`` on every node in ``box`` (or ``mask``); with ``total = true`` the
    force is split evenly over the selected nodes. ``case`` numbers the load case."""

    force: list
    box: list | None = None
    mask: object = None
    case: int = 0
    total: bool = False


@dataclass
class Support:
    """Clamp the ``dofs`` (e.g. ``"xy"``, ``"y"``; default all) of the nodes in ``box`` or
    ``mask``."""

    box: list | None = None
    mask: object = None
    dofs: str | None = None


@dataclass
class Region:
    """Cells whose centres lie in ``box`` (or in ``mask``), fixed to density ``value``."""

    box: list | None = None
    mask: object = None
    value: float = 1.0


@dataclass
class Problem:
    """A minimum-compliance topology optimization problem on a structured grid.

    Attributes
    ----------
    name : label of the problem.
    shape : cells per axis (2 or 3 ints).
    cell_size : cell edge length (model units).
    volfrac : upper volume bound v_max (fraction of the whole domain).
    vmin : lower volume bound (self-weight problems need vmin > 0).
    penal, interpolation, E0, E_min, nu, ramp_q, pedersen_mu : material law
        (``"simp"``, ``"ramp"`` or ``"pedersen"``, paper 001 eq. 3).
    rmin, filter : filter radius (model units) and ``"sensitivity"``, ``"density"`` or ``"none"``.
    heaviside : add a Heaviside projection after the density filter, with β doubling every
        ``beta_every`` iterations from 1 up to ``beta_max``.
    optimizer, move, max_iter, tol : ``"oc"``, ``"mma"`` or ``"gcmma"``; move limit; iteration
        cap; stop when the largest density change is <= ``tol`` (top88: 0.01).
    loads, supports : lists of :class:`Load`, :class:`Support`.
    case_weights : weight of each load case in the objective (default 1 each).
    passive : list of :class:`Region` (value 1 = solid, 0 = void, anything else fixed there).
    self_weight : gravity g; adds ``−g x_e V_e / k`` along −y on each of a cell's k nodes.
    symmetry : axes (``"x"``, ``"y"``, ``"z"``) of mirror planes through the domain's centre;
        only one half (quarter …) of the cells are design variables (paper 001 §5.2).
    """

    name: str = "custom"
    shape: list = field(default_factory=lambda: [60, 20])
    cell_size: float = 1.0
    volfrac: float = 0.5
    vmin: float = 0.0
    penal: float = 3.0
    interpolation: str = "simp"
    E0: float = 1.0
    E_min: float = 1e-9
    nu: float = 0.3
    ramp_q: float = 8.0
    pedersen_mu: float = 0.25
    rmin: float = 1.5
    filter: str = "sensitivity"
    heaviside: bool = False
    beta_max: float = 32.0
    beta_every: int = 40
    optimizer: str = "oc"
    move: float = 0.2
    max_iter: int = 200
    tol: float = 0.01
    loads: list = field(default_factory=list)
    supports: list = field(default_factory=list)
    case_weights: list | None = None
    passive: list = field(default_factory=list)
    self_weight: float = 0.0
    symmetry: list = field(default_factory=list)

    def __post_init__(self):
        self.loads = [v if isinstance(v, Load) else _make(Load, v, "loads") for v in self.loads]
        self.supports = [
            v if isinstance(v, Support) else _make(Support, v, "supports") for v in self.supports
        ]
        self.passive = [
            v if isinstance(v, Region) else _make(Region, v, "passive") for v in self.passive
        ]
        self.shape = [int(n) for n in self.shape]
        self.validate()

    @property
    def dim(self) -> int:
        return len(self.shape)

    def validate(self) -> None:
        """Raise :class:`TorchFEMError` naming the first bad value."""
        if len(self.shape) not in (2, 3) or min(self.shape) < 1:
            raise TorchFEMError(f"shape must be 2 or 3 positive ints, got {self.shape}")
        checks = [
            (0 < self.volfrac <= 1, f"volfrac must be in (0, 1], got {self.volfrac}"),
            (0 <= self.vmin < self.volfrac, f"need 0 <= vmin < volfrac, got vmin={self.vmin}"),
            (self.penal >= 1, f"penal must be >= 1, got {self.penal}"),
            (0 <= self.E_min < self.E0, f"need 0 <= E_min < E0, got {self.E_min}, {self.E0}"),
            (-1 < self.nu < 0.5, f"nu must be in (-1, 0.5), got {self.nu}"),
            (self.rmin > 0 and math.isfinite(self.rmin), f"rmin must be > 0, got {self.rmin}"),
            (self.filter in FILTERS, f"filter must be one of {FILTERS}, got {self.filter!r}"),
            (
                self.optimizer in OPTIMIZERS,
                f"optimizer must be one of {OPTIMIZERS}, got {self.optimizer!r}",
            ),
            (
                self.interpolation in INTERPOLATIONS,
                f"interpolation must be one of {INTERPOLATIONS}, got {self.interpolation!r}",
            ),
            (0 < self.move <= 1, f"move must be in (0, 1], got {self.move}"),
            (self.max_iter >= 1, f"max_iter must be >= 1, got {self.max_iter}"),
            (self.tol >= 0, f"tol must be >= 0, got {self.tol}"),
            (self.cell_size > 0, f"cell_size must be > 0, got {self.cell_size}"),
            (self.self_weight >= 0, f"self_weight must be >= 0, got {self.self_weight}"),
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
        for load in self.loads:
            if len(load.force) != self.dim:
                raise TorchFEMError(f"load force {load.force} must have {self.dim} components")
        for s in self.supports:
            if s.dofs is None:
                s.dofs = AXES[: self.dim]
            if not s.dofs or any(a not in AXES[: self.dim] for a in s.dofs):
                raise TorchFEMError(f"support dofs {s.dofs!r} must be among {AXES[: self.dim]!r}")
        n_cases = max((ld.case for ld in self.loads), default=0) + 1
        if self.case_weights is not None and len(self.case_weights) != n_cases:
            raise TorchFEMError(
                f"case_weights has {len(self.case_weights)} entries for {n_cases} load cases"
            )

    def to_dict(self) -> dict:
        """Plain dict with the keys of the TOML file (None entries dropped)."""
        return _drop_none(dataclasses.asdict(self))

    def replace(self, **changes) -> Problem:
        """A copy with some fields changed (validated again)."""
        return Problem(**{**self.to_dict(), **changes})

    @classmethod
    def from_dict(cls, data: dict) -> Problem:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise TorchFEMError(f"unknown problem keys {unknown}; valid keys: {sorted(known)}")
        return cls(**data)

    @classmethod
    def from_toml(cls, path) -> Problem:
        """Read a problem from a TOML file (``[[loads]]``, ``[[supports]]``, ``[[passive]]``
        tables and top-level scalars; a ``base = "mbb"`` key starts from a built-in problem
        sized by ``shape``)."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"problem file {str(path)!r} does not exist")
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as exc:
            raise TorchFEMError(f"{str(path)!r} is not valid TOML: {exc}") from None
        for entry in (*data.get("loads", []), *data.get("supports", []), *data.get("passive", [])):
            if isinstance(entry.get("mask"), str):  # mask files are relative to the TOML file
                entry["mask"] = str((path.parent / entry["mask"]).resolve())
        base = data.pop("base", None)
        if base is not None:
            from .problems import builtin

            shape = data.pop("shape", None)
            kwargs = (
                {} if shape is None else dict(zip(("nelx", "nely", "nelz"), shape, strict=False))
            )
            return builtin(base, **kwargs).replace(**data)
        return cls.from_dict(data)


def _make(cls, value, key):
    if not isinstance(value, dict):
        raise TorchFEMError(f"each entry of {key} must be a table, got {value!r}")
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(value) - known)
    if unknown:
        raise TorchFEMError(f"unknown keys {unknown} in {key}; valid: {sorted(known)}")
    return cls(**value)


def _drop_none(value):
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_drop_none(v) for v in value]
    return value
