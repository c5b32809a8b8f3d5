"""Structure and appearance optimization by exemplar (Martínez et al. 2015, paper 001).

Minimize an exemplar-based appearance energy under ``C(x) <= α C_opt`` and volume bounds::

    from designs import appearance
    problem = appearance.builtin_problem("bridge", nelx=96, nely=48)
    result = appearance.run(problem, "cells", appearance.AppearanceSettings(alpha=1.2))
    appearance.save_result(result, "out/bridge")      # result dir, panel.png, shape.svg/.dxf
"""

from .energy import (
    appearance_energy,
    appearance_gradient,
    binary_appearance_energy,
    exemplar_patches,
    match_counts,
    neighbourhood_patches,
    target_patches,
)
from .exemplars import (
    PROCEDURAL,
    downsample_exemplar,
    exemplar_from_image,
    exemplar_to_image,
    load_exemplar,
    make_exemplar,
    procedural_exemplar,
)
from .matching import (
    ExemplarIndex,
    exact_matches,
    occurrence_map,
    patchmatch,
    random_matches,
    upsample_matches,
)
from .model import LevelModel, level_shapes
from .output import panel_png, save_result, to_result
from .planes import (
    PlanesModel,
    PlanesProblem,
    PlanesResult,
    planes_energy,
    planes_png,
    planes_svg,
    run_planes,
)
from .problem import BUILTIN_PROBLEMS, AppearanceProblem, builtin_problem
from .solver import (
    AppearanceResult,
    AppearanceSettings,
    Reference,
    compliance_optimum,
    compliance_reference,
    run,
)

__all__ = [
    "PlanesModel",
    "PlanesProblem",
    "PlanesResult",
    "planes_energy",
    "planes_png",
    "planes_svg",
    "run_planes",
    "BUILTIN_PROBLEMS",
    "PROCEDURAL",
    "AppearanceProblem",
    "AppearanceResult",
    "AppearanceSettings",
    "ExemplarIndex",
    "Reference",
    "LevelModel",
    "appearance_energy",
    "appearance_gradient",
    "binary_appearance_energy",
    "builtin_problem",
    "compliance_optimum",
    "compliance_reference",
    "downsample_exemplar",
    "exemplar_from_image",
    "exemplar_patches",
    "exact_matches",
    "exemplar_to_image",
    "level_shapes",
    "load_exemplar",
    "make_exemplar",
    "match_counts",
    "neighbourhood_patches",
    "occurrence_map",
    "panel_png",
    "patchmatch",
    "procedural_exemplar",
    "random_matches",
    "run",
    "save_result",
    "target_patches",
    "to_result",
    "upsample_matches",
]
