"""Mass-property design of hollowed shapes (Musialski et al. 2016, §6.2): stand, float, spin,
with the offset-surface model and the subspace projection optimizer."""

from .problem import (
    OBJECTIVES,
    MassProblem,
    MassProperties,
    MassResult,
    egg,
    leaning_shape,
    run,
    support_margin,
    support_polygon,
)
from .shell import OffsetShell, load_surface

__all__ = [
    "OBJECTIVES",
    "MassProblem",
    "MassProperties",
    "MassResult",
    "OffsetShell",
    "egg",
    "leaning_shape",
    "load_surface",
    "run",
    "support_margin",
    "support_polygon",
]
