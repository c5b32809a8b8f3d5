"""Built-in compliance problems: MBB beam, cantilever, L-bracket, bridge (2D, and 3D with nelz).

Each function returns a :class:`~designs.compliance.Problem` on a unit-cell grid (x right, y up,
z out); keyword arguments override any problem field (``volfrac=0.4``, ``optimizer="mma"`` …).
"""

from __future__ import annotations

from torchfem.errors import TorchFEMError

from .problem import Load, Problem, Region, Support

__all__ = ["BUILTINS", "bridge", "builtin", "cantilever", "lbracket", "mbb"]


def _box(lo, hi, nelz):
    """A box over the whole depth in 3D (z from 0 to nelz)."""
    return [[*lo, 0], [*hi, nelz]] if nelz is not None else [list(lo), list(hi)]


def mbb(nelx: int = 60, nely: int = 20, nelz: int | None = None, **overrides) -> Problem:
    """Half MBB beam of top88: the left edge is the symmetry line (x fixed), a roller under the
    bottom-right corner (y fixed), a unit downward load at the top-left corner (in 3D a unit total
    load along that edge, z fixed on the roller line)."""
    dim3 = nelz is not None
    force = [0.0, -1.0, 0.0] if dim3 else [0.0, -1.0]
    problem = dict(
        name="mbb",
        shape=[nelx, nely, nelz] if dim3 else [nelx, nely],
        loads=[Load(force=force, box=_box([0, nely], [0, nely], nelz), total=dim3)],
        supports=[
            Support(box=_box([0, 0], [0, nely], nelz), dofs="x"),
            Support(box=_box([nelx, 0], [nelx, 0], nelz), dofs="yz" if dim3 else "y"),
        ],
    )
    return Problem(**{**problem, **overrides})


def cantilever(nelx: int = 60, nely: int = 20, nelz: int | None = None, **overrides) -> Problem:
    """Cantilever clamped at x = 0 with a downward unit force at the free end's bottom corner
    (top88's example) — in 3D on every node of that edge, as in top3d (Liu & Tovar 2014)."""
    dim3 = nelz is not None
    force = [0.0, -1.0, 0.0] if dim3 else [0.0, -1.0]
    problem = dict(
        name="cantilever",
        shape=[nelx, nely, nelz] if dim3 else [nelx, nely],
        loads=[Load(force=force, box=_box([nelx, 0], [nelx, 0], nelz))],
        supports=[Support(box=_box([0, 0], [0, nely], nelz), dofs="xyz" if dim3 else "xy")],
        volfrac=0.3 if dim3 else 0.5,
        filter="density" if dim3 else "sensitivity",
    )
    return Problem(**{**problem, **overrides})


def lbracket(nelx: int = 60, nely: int = 60, nelz: int | None = None, **overrides) -> Problem:
    """L-bracket: the upper-right corner (x > 0.4 nelx, y > 0.4 nely, rounded to whole cells) is
    passive void, the top
    edge of the vertical arm is clamped, a unit downward load acts at the tip of the horizontal
    arm's upper edge (spread along z in 3D)."""
    dim3 = nelz is not None
    ax, ay = round(0.4 * nelx), round(0.4 * nely)  # on grid lines, so the load hits a node
    force = [0.0, -1.0, 0.0] if dim3 else [0.0, -1.0]
    problem = dict(
        name="lbracket",
        shape=[nelx, nely, nelz] if dim3 else [nelx, nely],
        loads=[Load(force=force, box=_box([nelx, ay], [nelx, ay], nelz), total=True)],
        supports=[Support(box=_box([0, nely], [ax, nely], nelz), dofs="xyz" if dim3 else "xy")],
        passive=[Region(box=_box([ax, ay], [nelx, nely], nelz), value=0.0)],
        volfrac=0.4,
    )
    return Problem(**{**problem, **overrides})


def bridge(nelx: int = 120, nely: int = 40, nelz: int | None = None, **overrides) -> Problem:
    """Bridge: a solid deck (the top row of cells, passive) carries a uniform load of total 1
    downwards; pins under both bottom corners. Symmetric about x = nelx / 2 (set
    ``symmetry=["x"]`` to optimize one half)."""
    dim3 = nelz is not None
    force = [0.0, -1.0, 0.0] if dim3 else [0.0, -1.0]
    dofs = "xyz" if dim3 else "xy"
    problem = dict(
        name="bridge",
        shape=[nelx, nely, nelz] if dim3 else [nelx, nely],
        loads=[Load(force=force, box=_box([0, nely], [nelx, nely], nelz), total=True)],
        supports=[
            Support(box=_box([0, 0], [0, 0], nelz), dofs=dofs),
            Support(box=_box([nelx, 0], [nelx, 0], nelz), dofs=dofs),
        ],
        passive=[Region(box=_box([0, nely - 1], [nelx, nely], nelz), value=1.0)],
        volfrac=0.3,
        filter="density",
    )
    return Problem(**{**problem, **overrides})


BUILTINS = {"mbb": mbb, "cantilever": cantilever, "lbracket": lbracket, "bridge": bridge}


def builtin(name: str, **kwargs) -> Problem:
    """The built-in problem ``name`` (``"mbb"``, ``"cantilever"``, ``"lbracket"``, ``"bridge"``)."""
    try:
        make = BUILTINS[name]
    except KeyError:
        raise TorchFEMError(f"unknown problem {name!r}; built-in: {sorted(BUILTINS)}") from None
    return make(**kwargs)
