"""Built-in scenarios of structure-and-appearance design (Martínez et al. 2015, Figs. 1, 3,
7, 10-12): boxes in unit coordinates, so ``nelx``/``nely`` resize them; keyword arguments
override any problem field (``volfrac=0.3``, ``exemplar="grid"`` …)."""

from __future__ import annotations

from torchfem.errors import TorchFEMError

from .problem import Load, Problem, Region, Support

__all__ = ["BUILTINS", "builtin"]


def _make(shape, nelx, nely, overrides, **problem) -> Problem:
    nx, ny = shape
    return Problem(**{**problem, "shape": [nelx or nx, nely or ny], **overrides})


def _bridge_fields() -> dict:
    return dict(
        supports=[
            Support(box=[[0.0, 0.0], [0.05, 0.0]]),
            Support(box=[[0.95, 0.0], [1.0, 0.0]]),
        ],
        loads=[Load(box=[[0.0, 1.0], [1.0, 1.0]], force=[0.0, -1.0])],
        passive=[Region(box=[[0.0, 0.96], [1.0, 1.0]], value=1.0)],
        volfrac=0.35,
    )


def bridge(nelx: int | None = None, nely: int | None = None, **overrides) -> Problem:
    """Fig. 1/3: anchored by its bottom corners, a deck load along the top, a solid deck."""
    return _make((160, 80), nelx, nely, overrides, name="bridge", **_bridge_fields())


def bridge_symmetric(nelx: int | None = None, nely: int | None = None, **overrides) -> Problem:
    """Fig. 10: the bridge mirrored about its vertical mid-line (half the variables)."""
    fields = dict(name="bridge_symmetric", symmetry=["x"], **_bridge_fields())
    return _make((160, 80), nelx, nely, overrides, **fields)


def shelf(nelx: int | None = None, nely: int | None = None, **overrides) -> Problem:
    """Fig. 11: fixed on the ground, shelves cantilevered from the sides."""
    ends = [
        [[0.97, 0.33], [1.0, 0.33]],
        [[0.97, 0.66], [1.0, 0.66]],
        [[0.97, 1.0], [1.0, 1.0]],
        [[0.0, 0.5], [0.03, 0.5]],
        [[0.0, 1.0], [0.03, 1.0]],
    ]
    plates = [
        [[0.94, 0.30], [1.0, 0.36]],
        [[0.94, 0.63], [1.0, 0.69]],
        [[0.94, 0.95], [1.0, 1.0]],
        [[0.0, 0.47], [0.06, 0.53]],
        [[0.0, 0.95], [0.06, 1.0]],
    ]
    return _make(
        (96, 144), nelx, nely, overrides,
        name="shelf",
        supports=[Support(box=[[0.3, 0.0], [0.7, 0.0]])],
        loads=[Load(box=b, force=[0.0, -1.0]) for b in ends],
        passive=[Region(box=b) for b in plates],
        volfrac=0.35,
    )  # fmt: skip


def phone_stand(nelx: int | None = None, nely: int | None = None, **overrides) -> Problem:
    """Fig. 12: two feet on the table, a phone leaning on the top-left, a lip at the front."""
    return _make(
        (128, 128), nelx, nely, overrides,
        name="phone_stand",
        supports=[
            Support(box=[[0.0, 0.0], [0.15, 0.0]]),
            Support(box=[[0.85, 0.0], [1.0, 0.0]]),
        ],
        loads=[
            Load(box=[[0.0, 1.0], [0.1, 1.0]], force=[0.45, -0.9]),
            Load(box=[[0.85, 0.3], [0.95, 0.3]], force=[0.0, -0.4]),
        ],
        passive=[
            Region(box=[[0.0, 0.94], [0.12, 1.0]]),
            Region(box=[[0.84, 0.26], [0.96, 0.32]]),
        ],
        volfrac=0.3,
    )  # fmt: skip


def arch_selfweight(nelx: int | None = None, nely: int | None = None, **overrides) -> Problem:
    """Fig. 7: self-weight only (no external force), v_min = 20 %, v_max = 100 %."""
    return _make(
        (128, 64), nelx, nely, overrides,
        name="arch_selfweight",
        supports=[
            Support(box=[[0.0, 0.0], [0.08, 0.0]]),
            Support(box=[[0.92, 0.0], [1.0, 0.0]]),
        ],
        self_weight=1.0,
        vmin=0.2,
        volfrac=1.0,
    )  # fmt: skip


BUILTINS = {
    "bridge": bridge,
    "bridge_symmetric": bridge_symmetric,
    "shelf": shelf,
    "phone_stand": phone_stand,
    "arch_selfweight": arch_selfweight,
}


def builtin(name: str, **kwargs) -> Problem:
    """The built-in problem ``name`` (``bridge``, ``bridge_symmetric``, ``shelf``,
    ``phone_stand``, ``arch_selfweight``), sized by ``nelx``/``nely``, other fields changed by
    keyword."""
    try:
        make = BUILTINS[name]
    except KeyError:
        raise TorchFEMError(f"unknown problem {name!r}; built-in: {sorted(BUILTINS)}") from None
    return make(**kwargs)
