"""Shape optimization of natural frequencies (Musialski et al. 2016, §6.1): metallophone bars
cut from plate, tuned by their thickness or a deformation cage, and bells tuned by their wall
(the offset-surface model), with the subspace projection optimizer."""

from torchfem.harmonics import SoftClamp, cotangent_laplacian, manifold_harmonics

from .bar import ExtrudedBar, Modes
from .bell import BellProblem, OffsetSolid, bell_surface, build_bell, rim_amplitudes, run_bell
from .cage import CageBar, make_cage, mean_value_coordinates
from .outline import fish, read_outline, rectangle, rectangle_mesh, star, triangulate
from .problem import (
    ALUMINIUM,
    FrequencyProblem,
    FrequencyProperties,
    FrequencyResult,
    build_bar,
    frequency_properties,
    run,
)
from .sound import plot_spectrum, strike_amplitudes, synthesize, write_outputs, write_wav

__all__ = [
    "ALUMINIUM",
    "BellProblem",
    "CageBar",
    "ExtrudedBar",
    "FrequencyProblem",
    "FrequencyProperties",
    "FrequencyResult",
    "Modes",
    "OffsetSolid",
    "SoftClamp",
    "bell_surface",
    "build_bar",
    "build_bell",
    "cotangent_laplacian",
    "fish",
    "frequency_properties",
    "make_cage",
    "manifold_harmonics",
    "mean_value_coordinates",
    "plot_spectrum",
    "read_outline",
    "rectangle",
    "rectangle_mesh",
    "rim_amplitudes",
    "run",
    "run_bell",
    "star",
    "strike_amplitudes",
    "synthesize",
    "triangulate",
    "write_outputs",
    "write_wav",
]
