"""Shape optimization of natural frequencies (Musialski et al. 2016, §6.1): metallophone bars
cut from plate, tuned by their thickness, with the subspace projection optimizer."""

from .bar import ExtrudedBar, Modes
from .harmonics import SoftClamp, cotangent_laplacian, manifold_harmonics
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
    "ExtrudedBar",
    "FrequencyProblem",
    "FrequencyProperties",
    "FrequencyResult",
    "Modes",
    "SoftClamp",
    "build_bar",
    "cotangent_laplacian",
    "fish",
    "frequency_properties",
    "manifold_harmonics",
    "plot_spectrum",
    "read_outline",
    "rectangle",
    "rectangle_mesh",
    "run",
    "star",
    "strike_amplitudes",
    "synthesize",
    "triangulate",
    "write_outputs",
    "write_wav",
]
