"""Loading scenarios of structure-and-appearance design (paper 001 §3, §5).

A problem is resolution independent: supports, loads and passive regions are boxes in unit
coordinates of the design domain (``(0, 0)`` bottom left, ``(1, 1)`` top right), so the same
description is discretized at every level of the multi-resolution scheme.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from torchfem.errors import TorchFEMError

__all__ = ["AppearanceProblem", "BUILTIN_PROBLEMS", "builtin_problem"]

Box = tuple[tuple[float, float], tuple[float, float]]


def _box(b, what) -> Box:
    try:
        (x0, y0), (x1, y1) = b
        out = ((float(x0), float(y0)), (float(x1), float(y1)))
    except (TypeError, ValueError):
        raise TorchFEMError(f"{what}: a box is ((x0, y0), (x1, y1)), got {b!r}") from None
    if not all(-1e-12 <= v <= 1 + 1e-12 for p in out for v in p) or x1 < x0 or y1 < y0:
        raise TorchFEMError(f"{what}: box {b!r} must lie in the unit square with x0<=x1, y0<=y1")
    return out


@dataclass(frozen=True)
class AppearanceProblem:
    """A 2D loading scenario and material budget.

    Parameters
    ----------
    nelx, nely : cells of the finest grid along x and y (unit cell size).
    supports : ``(box, dofs)`` pairs: nodes in the box are fixed along ``dofs`` (``"xy"``,
        ``"x"`` or ``"y"``).
    loads : ``(box, (fx, fy))`` pairs: the total force, shared equally by the box's nodes.
    passive_solid, passive_void : boxes; the cells they overlap are fixed to 1 / 0.
    symmetry : ``None`` or ``"x"`` (mirror about the vertical mid-line, Kosaka & Swan 1999).
    self_weight : gravity times density (force per unit area, downwards); 0 for none. With
        self-weight the stiffness follows Pedersen's law (μ = ``mu``).
    vmin, vmax : bounds on the volume fraction of the whole domain.
    E0, E_min, nu, penal, mu : material and interpolation (SIMP p = 3, E_min = 1e-9).
    rmin : radius of the sensitivity filter, in cells of each level.
    name : label for results.
    """

    nelx: int
    nely: int
    supports: tuple = ()
    loads: tuple = ()
    passive_solid: tuple = ()
    passive_void: tuple = ()
    symmetry: str | None = None
    self_weight: float = 0.0
    vmin: float = 0.0
    vmax: float = 0.35
    E0: float = 1.0
    E_min: float = 1e-9
    nu: float = 0.3
    penal: float = 3.0
    mu: float = 0.25
    rmin: float = 1.5
    name: str = "custom"
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        if int(self.nelx) < 2 or int(self.nely) < 2:
            raise TorchFEMError(f"nelx and nely must be >= 2, got {self.nelx}, {self.nely}")
        if not self.supports:
            raise TorchFEMError(
                "the problem has no supports: fix at least one region (supports=[(box, 'xy')])"
            )
        sup = tuple((_box(b, "support"), _dofs(d)) for b, d in self.supports)
        loads = tuple((_box(b, "load"), _force(f)) for b, f in self.loads)
        object.__setattr__(self, "supports", sup)
        object.__setattr__(self, "loads", loads)
        for key in ("passive_solid", "passive_void"):
            object.__setattr__(self, key, tuple(_box(b, key) for b in getattr(self, key)))
        if not loads and self.self_weight == 0:
            raise TorchFEMError("the problem has no loads: add loads or a self_weight")
        if self.symmetry not in (None, "x"):
            raise TorchFEMError(f"symmetry must be None or 'x', got {self.symmetry!r}")
        if not (0 <= self.vmin <= 1 and 0 < self.vmax <= 1):
            raise TorchFEMError(
                f"volume bounds must satisfy 0 <= vmin <= 1 and 0 < vmax <= 1, got "
                f"vmin={self.vmin}, vmax={self.vmax}"
            )
        if self.vmin > self.vmax:
            raise TorchFEMError(f"vmin ({self.vmin}) must not exceed vmax ({self.vmax})")
        if self.self_weight < 0 or not math.isfinite(self.self_weight):
            raise TorchFEMError(f"self_weight must be >= 0, got {self.self_weight}")
        if self.self_weight > 0 and not self.loads and self.vmin <= 0:
            raise TorchFEMError(
                "a self-weight problem without external loads needs vmin > 0 (the empty shape is "
                "otherwise optimal, paper 001 §5.1)"
            )
        if self.rmin <= 0:
            raise TorchFEMError(f"rmin must be positive, got {self.rmin}")

    def with_size(self, nelx: int | None = None, nely: int | None = None, **changes):
        """A copy at another resolution (and with other fields changed)."""
        return replace(self, nelx=nelx or self.nelx, nely=nely or self.nely, **changes)

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("extra")
        return d

    @classmethod
    def from_dict(cls, data: dict) -> AppearanceProblem:
        data = dict(data)
        if "problem" in data and isinstance(data["problem"], str):
            base = builtin_problem(data.pop("problem"))
            return replace(base, **data)
        unknown = set(data) - set(cls.__dataclass_fields__)
        if unknown:
            raise TorchFEMError(f"unknown problem keys {sorted(unknown)}")
        return cls(**data)

    @classmethod
    def from_toml(cls, path) -> AppearanceProblem:
        """Read a problem from a TOML file (the keys of this dataclass; ``problem = "bridge"``
        starts from a built-in scenario)."""
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"problem file not found: {str(p)!r}")
        with p.open("rb") as fh:
            data = tomllib.load(fh)
        return cls.from_dict(data.get("problem", data) if "nelx" not in data else data)


def _dofs(d):
    d = str(d)
    if not d or set(d) - set("xy"):
        raise TorchFEMError(f"support dofs must be 'xy', 'x' or 'y', got {d!r}")
    return d


def _force(f):
    try:
        fx, fy = (float(v) for v in f)
    except (TypeError, ValueError):
        raise TorchFEMError(f"a load force is (fx, fy), got {f!r}") from None
    return (fx, fy)


def _bridge(**kw):
    # paper Fig. 1/3: anchored by its bottom corners, a deck load along the top, a solid deck
    base = dict(
        nelx=160,
        nely=80,
        supports=(
            (((0.0, 0.0), (0.05, 0.0)), "xy"),
            (((0.95, 0.0), (1.0, 0.0)), "xy"),
        ),
        loads=((((0.0, 1.0), (1.0, 1.0)), (0.0, -1.0)),),
        passive_solid=(((0.0, 0.96), (1.0, 1.0)),),
        vmax=0.35,
        name="bridge",
    )
    return {**base, **kw}


BUILTIN_PROBLEMS = {
    "bridge": lambda: AppearanceProblem(**_bridge()),
    "bridge_symmetric": lambda: AppearanceProblem(**_bridge(symmetry="x", name="bridge_symmetric")),
    # paper Fig. 11: fixed on the ground, shelves cantilevered from the sides
    "shelf": lambda: AppearanceProblem(
        nelx=96,
        nely=144,
        supports=((((0.3, 0.0), (0.7, 0.0)), "xy"),),
        loads=(
            (((0.97, 0.33), (1.0, 0.33)), (0.0, -1.0)),
            (((0.97, 0.66), (1.0, 0.66)), (0.0, -1.0)),
            (((0.97, 1.0), (1.0, 1.0)), (0.0, -1.0)),
            (((0.0, 0.5), (0.03, 0.5)), (0.0, -1.0)),
            (((0.0, 1.0), (0.03, 1.0)), (0.0, -1.0)),
        ),
        passive_solid=(
            ((0.94, 0.30), (1.0, 0.36)),
            ((0.94, 0.63), (1.0, 0.69)),
            ((0.94, 0.95), (1.0, 1.0)),
            ((0.0, 0.47), (0.06, 0.53)),
            ((0.0, 0.95), (0.06, 1.0)),
        ),
        vmax=0.35,
        name="shelf",
    ),
    # paper Fig. 12: two feet on the table, a phone leaning on the top-left, a lip at the front
    "phone_stand": lambda: AppearanceProblem(
        nelx=128,
        nely=128,
        supports=(
            (((0.0, 0.0), (0.15, 0.0)), "xy"),
            (((0.85, 0.0), (1.0, 0.0)), "xy"),
        ),
        loads=(
            (((0.0, 1.0), (0.1, 1.0)), (0.45, -0.9)),
            (((0.85, 0.3), (0.95, 0.3)), (0.0, -0.4)),
        ),
        passive_solid=(((0.0, 0.94), (0.12, 1.0)), ((0.84, 0.26), (0.96, 0.32))),
        vmax=0.3,
        name="phone_stand",
    ),
    # paper Fig. 7: self-weight only (no external force), v_min > 0
    "arch_selfweight": lambda: AppearanceProblem(
        nelx=128,
        nely=64,
        supports=(
            (((0.0, 0.0), (0.08, 0.0)), "xy"),
            (((0.92, 0.0), (1.0, 0.0)), "xy"),
        ),
        self_weight=1.0,
        vmin=0.2,
        vmax=1.0,
        name="arch_selfweight",
    ),
}


def builtin_problem(name: str, **changes) -> AppearanceProblem:
    """A built-in scenario (``bridge``, ``bridge_symmetric``, ``shelf``, ``phone_stand``,
    ``arch_selfweight``), optionally with fields changed (e.g. ``nelx=80, nely=40``)."""
    try:
        p = BUILTIN_PROBLEMS[name]()
    except KeyError:
        raise TorchFEMError(
            f"unknown problem {name!r}; choose one of {sorted(BUILTIN_PROBLEMS)}"
        ) from None
    return replace(p, **changes) if changes else p
