"""Stress-based topology optimization: the least volume under a stress limit (PolyStress's
local constraints by an augmented Lagrangian), the least maximum stress at a volume (bisection
on that limit), and the least compliance under a stress limit (local constraints, or a p-norm /
KS aggregate with adaptive normalization).

``run(problem, settings) -> StressResult``; built-in problems ``lbracket`` (PolyStress) and
``lshape`` (2D, and 3D with ``nelz``); problems load from TOML with :meth:`Problem.from_toml`.
The functions of a design are :class:`StressModel`'s (a :class:`designs.domain.DesignDomain`)
and :class:`StressFunctions`' for a loop of one's own.
"""

from .constraint import StressConstraint, stress_limit
from .model import StressModel, contour_stress, thresholded_stress
from .problem import Problem, Settings
from .problems import BUILTINS, builtin, lbracket, lshape
from .result import StressResult, design_png, stress_png
from .run import StressFunctions, run

__all__ = [
    "BUILTINS",
    "Problem",
    "Settings",
    "StressConstraint",
    "StressFunctions",
    "StressModel",
    "StressResult",
    "builtin",
    "design_png",
    "lbracket",
    "lshape",
    "run",
    "stress_limit",
    "stress_png",
    "contour_stress",
    "thresholded_stress",
]
