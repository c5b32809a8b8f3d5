"""Mass-property design of hollowed shapes (Musialski et al. 2016, §6.2): stand, float, spin,
with the offset-surface model and the subspace projection optimizer.

``run(problem, settings, *, out=, resume=, callback=, device=) -> MassResult``; a
:class:`Problem` names its objective and its closed surface (a file, a built-in shape or a
trimesh), also from TOML with :meth:`Problem.from_toml`.
"""

from .problem import OBJECTIVES, Problem, Settings
from .properties import MassProperties, support_margin, support_polygon
from .result import MassResult
from .run import run
from .shapes import egg, leaning_shape, top
from .shell import OffsetShell, load_surface

__all__ = [
    "OBJECTIVES",
    "MassProperties",
    "MassResult",
    "OffsetShell",
    "Problem",
    "Settings",
    "egg",
    "leaning_shape",
    "load_surface",
    "run",
    "support_margin",
    "support_polygon",
    "top",
]
