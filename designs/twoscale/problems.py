"""Built-in two-scale problems: the cantilever of Zhu et al. (2017) Fig. 8 and the beam of Fig. 10
that bends into an S under tension.

Both live on a grid of unit macro cells (x right, y up); keyword arguments override any problem
field (``gamut="analytic"``, ``volfrac=0.4`` …).
"""

from __future__ import annotations

import math

from torchfem.errors import TorchFEMError

from ..compliance.problem import Load, Support
from .problem import Problem, Target

__all__ = ["BUILTINS", "beam_s", "builtin", "cantilever"]


def _point(x: float, y: float) -> list[list[float]]:
    return [[x, y], [x, y]]


def _size(name: str, value: int, least: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        raise TorchFEMError(f"{name} must be an integer >= {least}, got {value!r}")
    return value


def cantilever(nelx: int = 64, nely: int = 32, **overrides) -> Problem:
    """Fig. 8: the left side clamped, a downward distributed force on the bottom side that grows
    linearly from 0 at the clamp to its largest at the free end, discretized as one nodal force
    per bottom node (∝ its x), unit total; minimum compliance at half the mass."""
    nelx, nely = _size("nelx", nelx, 2), _size("nely", nely, 1)
    weights = [i / nelx for i in range(1, nelx + 1)]
    total = sum(weights)
    loads = [
        Load(force=[0.0, -w / total], box=_point(float(i), 0.0))
        for i, w in zip(range(1, nelx + 1), weights, strict=True)
    ]
    problem = dict(
        name="cantilever",
        shape=[nelx, nely],
        loads=loads,
        supports=[Support(box=[[0.0, 0.0], [0.0, float(nely)]], dofs="xy")],
        volfrac=0.5,
        rmin=1.5,
    )
    return Problem(**{**problem, **overrides})


def s_curve(xi: float) -> float:
    """The S of the beam's target deflection at ``xi = x / L`` in [0, 1]: up over the first
    half, down over the second, zero with zero slope at the clamp, peak ±1."""
    peak = 0.7698003589195009  # max of sin(2πξ) sin(πξ), at ξ = arccos(1/√3) / π
    return math.sin(2 * math.pi * xi) * math.sin(math.pi * xi) / peak


def beam_s(nelx: int = 64, nely: int = 16, amplitude: float = 1.0, **overrides) -> Problem:
    """Fig. 10: a beam clamped at its left side and pulled along +x at its right side (a total
    force that stretches a solid beam by 1 % of its length L) whose top and bottom edges should
    deflect into an S, ``u_y = amplitude · 0.01 L · s_curve(x / L)`` (``amplitude`` times the
    solid beam's stretch), the targets on the y displacement of the boundary nodes only (the
    paper: vertices of the boundary cells, against overfitting), with the paper's mass term at
    half the mass and a small compliance term, solved by GCMMA."""
    nelx, nely = _size("nelx", nelx, 4), _size("nely", nely, 2)
    if not (isinstance(amplitude, int | float) and 0 < amplitude <= 10):
        raise TorchFEMError(f"amplitude must lie in (0, 10], got {amplitude!r}")
    strain = 0.01
    force = strain * nely  # E0 = 1: a solid beam stretches by strain · L
    lift = amplitude * strain * nelx
    targets = [
        Target(displacement=[0.0, lift * s_curve(i / nelx)], box=_point(float(i), y), dofs="y")
        for y in (0.0, float(nely))
        for i in range(1, nelx + 1)
    ]
    problem = dict(
        name="beam-s",
        shape=[nelx, nely],
        loads=[Load(force=[force, 0.0], box=[[float(nelx), 0.0], [float(nelx), nely]], total=True)],
        supports=[Support(box=[[0.0, 0.0], [0.0, float(nely)]], dofs="xy")],
        targets=targets,
        objective="target",
        volfrac=None,
        mass_target=0.5,
        mass_weight=1.0,
        compliance_weight=1e-3,
        rmin=1.5,
        optimizer="gcmma",
        move=0.1,
        tol=1e-4,  # GCMMA's conservative steps are small while the error still falls
        max_steps=12,
    )
    return Problem(**{**problem, **overrides})


BUILTINS = {"cantilever": cantilever, "beam-s": beam_s}


def builtin(name: str, **kwargs) -> Problem:
    """The built-in problem ``name`` (``"cantilever"``, ``"beam-s"``)."""
    try:
        make = BUILTINS[name]
    except KeyError:
        raise TorchFEMError(f"unknown problem {name!r}; built-in: {sorted(BUILTINS)}") from None
    return make(**kwargs)
