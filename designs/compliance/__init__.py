"""Minimum-compliance topology optimization (SIMP, filters, OC / MMA / GCMMA).

``run(problem, settings) -> ComplianceResult``; built-in problems ``mbb``, ``cantilever``,
``lbracket``, ``bridge`` (2D, and 3D with ``nelz``); problems load from TOML with
:meth:`Problem.from_toml`. ``minimize(domain, x, opt, ...)`` runs the same iterations on any
:class:`designs.domain.DesignDomain`.
"""

from .model import ComplianceModel
from .problem import Load, Problem, Region, Settings, Support
from .problems import BUILTINS, bridge, builtin, cantilever, lbracket, mbb
from .run import ComplianceResult, convergence_png, design_png, minimize, run

__all__ = [
    "BUILTINS",
    "ComplianceModel",
    "ComplianceResult",
    "Load",
    "Problem",
    "Region",
    "Settings",
    "Support",
    "bridge",
    "builtin",
    "cantilever",
    "lbracket",
    "mbb",
    "minimize",
    "convergence_png",
    "design_png",
    "run",
]
