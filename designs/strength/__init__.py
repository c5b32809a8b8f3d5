"""Strength of thin-walled solids (Musialski et al. 2016, §6.3): the least mass of a hollowed
closed surface whose von Mises stress stays below yield, J₂ ≤ (1 − ε) κ² at every node of every
element, under one load case, on the offset-surface model with the subspace projection
optimizer.

``run(problem, settings, *, out=, resume=, callback=, device=) -> StrengthResult``; a
:class:`Problem` names its closed surface (a file, a built-in shape or a trimesh), its load and
its support, also from TOML with :meth:`Problem.from_toml`.
"""

from .model import StrengthModel, StrengthProperties
from .problem import SHAPE_NAMES, Problem, Settings
from .result import StrengthResult, stress_picture
from .run import build, run, thicken_to_valid, uniform_valid_wall
from .shapes import egg, revolved, tube

__all__ = [
    "SHAPE_NAMES",
    "Problem",
    "Settings",
    "StrengthModel",
    "StrengthProperties",
    "StrengthResult",
    "build",
    "egg",
    "revolved",
    "run",
    "stress_picture",
    "thicken_to_valid",
    "tube",
    "uniform_valid_wall",
]
