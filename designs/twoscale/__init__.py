"""Two-scale topology optimization with microstructures (Zhu et al. 2017).

The macro-scale design (§6) optimizes every cell's properties ``p = [ρ, e…]`` under one gamut
constraint ``Φ(p_i) ≤ 0`` per cell, for minimum compliance or target deformations;
the result maps back to the database's microstructures with boundary-mismatch tiling (§7) and
a full-resolution voxel model with one STL per material.

``run(problem, settings) -> TwoScaleResult``; built-in problems ``cantilever`` (Fig. 8) and
``beam-s`` (Fig. 10); problems load from TOML with :meth:`Problem.from_toml`. The functions
of a design are :class:`TwoScaleModel`'s for a loop of one's own. The gamut the design stays
in is :func:`load_gamut` (``"2d-cubic"``: the shipped database's, :class:`GamutSDF`) or an
:class:`AnalyticGamut`; :func:`load_database` gives its microstructures.
"""

from .database import Database, load_database
from .gamut import CONSTANTS_2D, AnalyticGamut, Gamut, stiffness_2d
from .mapping import Microstructures, map_back
from .model import TwoScaleModel, project_to_gamut
from .problem import Problem, Settings, Target
from .problems import BUILTINS, beam_s, builtin, cantilever
from .result import TwoScaleResult, deformed_png, microstructure_png, properties_png
from .run import TwoScaleFunctions, resolve_gamut, run
from .sdf import GamutSDF, load_gamut

__all__ = [
    "BUILTINS",
    "CONSTANTS_2D",
    "AnalyticGamut",
    "Database",
    "Gamut",
    "GamutSDF",
    "Microstructures",
    "Problem",
    "Settings",
    "Target",
    "TwoScaleFunctions",
    "TwoScaleModel",
    "TwoScaleResult",
    "beam_s",
    "builtin",
    "cantilever",
    "deformed_png",
    "load_database",
    "load_gamut",
    "map_back",
    "microstructure_png",
    "project_to_gamut",
    "properties_png",
    "resolve_gamut",
    "run",
    "stiffness_2d",
]
