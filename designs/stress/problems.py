"""Built-in stress problems: the L-bracket of PolyStress and an L-shape with KS aggregation.

Both are the unit-square L (the square minus its upper-right corner) on a grid of ``nelx`` cells
per side; in 3D ``nelz`` cells of the same size through the depth, the load spread over it.
Keyword arguments override any problem field (``sigma_allow=80``, ``method="pnorm"`` …).
"""

from __future__ import annotations

from torchfem.errors import TorchFEMError

from ..compliance.problem import Load, Region, Support
from .problem import Problem

__all__ = ["BUILTINS", "builtin", "lbracket", "lshape"]


def _box(lo, hi, depth):
    return [[*lo, 0.0], [*hi, depth]] if depth is not None else [list(lo), list(hi)]


def _l_domain(nelx: int, nelz: int | None, side: float, arm: float, load_from: float, total):
    """Shape, cell size, cut-out, clamp (the top edge of the vertical arm) and the load (on the
    right end of the horizontal arm, nodes with y >= load_from, at least its top node) of an L
    of ``side`` with arms ``arm`` wide, rounded to whole cells."""
    if nelx < 5:
        raise TorchFEMError(f"nelx must be at least 5 for an L, got {nelx}")
    h = side / nelx
    arm = round(arm / h) * h  # on grid lines, so the cut-out is whole cells
    depth = None if nelz is None else nelz * h
    eps = 1e-6 * h
    force = [0.0, -total] if nelz is None else [0.0, -total, 0.0]
    low = min(load_from, arm) - eps
    return dict(
        shape=[nelx, nelx] if nelz is None else [nelx, nelx, nelz],
        cell_size=h,
        outside=[Region(box=_box([arm + eps, arm + eps], [side, side], depth), value=0.0)],
        supports=[Support(box=_box([0.0, side], [arm + eps, side], depth))],
        loads=[Load(force=force, box=_box([side, low], [side, arm + eps], depth), total=True)],
    )


def lbracket(nelx: int = 100, nelz: int | None = None, **overrides) -> Problem:
    """The L-bracket of PolyStress (Giraldo-Londoño & Paulino 2021): the unit square minus
    [0.4, 1]², the top edge clamped, a total load P = 2 downward spread over the right edge's
    nodes with y > 0.34, E = 70 GPa (70e3 MPa), ν = 0.25, σ_lim = 100 MPa, filter radius 0.05
    (exponent 3), SIMP p = 3.5, threshold projection β from 1 to 10, local constraints by an
    augmented Lagrangian with 5 MMA iterations per step. ``nelx = 280`` gives their 50,176
    elements, 560 their 200,704."""
    problem = dict(
        name="lbracket",
        **_l_domain(nelx, nelz, 1.0, 0.4, 0.34, 2.0),
        rmin=0.05,
        sigma_allow=100.0,
    )
    return Problem(**{**problem, **overrides})


def lshape(nelx: int = 100, nelz: int | None = None, **overrides) -> Problem:
    """An L-shape after Yang et al. (2018): 100 × 100 mm minus the upper-right 60 × 60 mm,
    σ_lim = 70 MPa. The load (200 N, PolyStress's scaled to the larger part), the material
    (PolyStress's) and the method (local constraints; Yang et al. aggregate by KS) are ours:
    their paper's are not at hand, so the volume is not theirs to compare."""
    problem = dict(
        name="lshape",
        **_l_domain(nelx, nelz, 100.0, 40.0, 34.0, 200.0),
        rmin=5.0,
        sigma_allow=70.0,
    )
    return Problem(**{**problem, **overrides})


BUILTINS = {"lbracket": lbracket, "lshape": lshape}


def builtin(name: str, **kwargs) -> Problem:
    """The built-in problem ``name`` (``"lbracket"``, ``"lshape"``)."""
    try:
        make = BUILTINS[name]
    except KeyError:
        raise TorchFEMError(f"unknown problem {name!r}; built-in: {sorted(BUILTINS)}") from None
    return make(**kwargs)
