"""Minimum-compliance topology optimization (SIMP, filters, OC / MMA / GCMMA).

``run(problem) -> Result``; built-in problems ``mbb``, ``cantilever``, ``lbracket``, ``bridge``
(2D, and 3D with ``nelz``); problems load from TOML with :meth:`Problem.from_toml`.
"""

from .model import ComplianceModel
from .problem import Load, Problem, Region, Support
from .problems import BUILTINS, bridge, builtin, cantilever, lbracket, mbb
from .run import plot_convergence, plot_design, run

__all__ = [
    "BUILTINS",
    "ComplianceModel",
    "Load",
    "Problem",
    "Region",
    "Support",
    "bridge",
    "builtin",
    "cantilever",
    "lbracket",
    "mbb",
    "plot_convergence",
    "plot_design",
    "run",
]
