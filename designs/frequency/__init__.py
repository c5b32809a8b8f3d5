"""Shape optimization of natural frequencies (Musialski et al. 2016, §6.1): metallophone bars
cut from plate, tuned by their thickness or a deformation cage, and bells tuned by their wall
(the offset-surface model), with the subspace projection optimizer.

``run(problem, settings, *, out=, resume=, callback=, device=) -> FrequencyResult``; a
:class:`Problem` is a plate (``shape`` ``"bar"``, ``"fish"``, ``"star"`` or an outline file) or the
bell (``shape="bell"``), also from TOML with :meth:`Problem.from_toml`.
"""

from .bar import ExtrudedBar, Modes
from .bell import OffsetSolid, bell_surface, rim_amplitudes
from .cage import CageBar, make_cage, mean_value_coordinates
from .model import build_model
from .outline import fish, read_outline, rectangle, rectangle_mesh, star, triangulate
from .problem import ALUMINIUM, BRONZE, Problem, Settings
from .properties import FrequencyProperties, frequency_properties
from .result import FrequencyResult
from .run import run
from .sound import strike_amplitudes, synthesize, write_wav

__all__ = [
    "ALUMINIUM",
    "BRONZE",
    "CageBar",
    "ExtrudedBar",
    "FrequencyProperties",
    "FrequencyResult",
    "Modes",
    "OffsetSolid",
    "Problem",
    "Settings",
    "bell_surface",
    "build_model",
    "fish",
    "frequency_properties",
    "make_cage",
    "mean_value_coordinates",
    "read_outline",
    "rectangle",
    "rectangle_mesh",
    "rim_amplitudes",
    "run",
    "star",
    "strike_amplitudes",
    "synthesize",
    "triangulate",
    "write_wav",
]
