"""Structure and appearance optimization by exemplar (Martínez et al. 2015).

Minimize an exemplar-based appearance energy under ``C(x) <= α C_opt`` and volume bounds::

    from designs import appearance
    problem = appearance.builtin("bridge", nelx=96, nely=48, exemplar="sponge")
    result = appearance.run(problem, appearance.Settings(alpha=1.2), out="out/bridge")
    # out/bridge: result.npz, result.json, panel.png, shape.svg, shape.dxf

``run`` also takes the interleaved planes of a table (:class:`PlanesProblem`, §5.3). For a
loop of one's own: :class:`ExemplarIndex`, :func:`random_matches` and :func:`patchmatch` find
the nearest neighbourhoods, :func:`target_patches` and :func:`appearance_energy` give eq. (2)
as a torch function of the densities, and :class:`designs.domain.DesignDomain` the compliance
and volume. The building blocks stay importable from their modules (``energy``, ``matching``,
``exemplars``, ``levels``, ``loop``).
"""

from .energy import appearance_energy, target_patches
from .exemplars import PROCEDURAL, make_exemplar
from .matching import ExemplarIndex, patchmatch, random_matches
from .planes import PlanesProblem
from .problem import Load, Problem, Region, Settings, Support
from .problems import BUILTINS, builtin
from .results import AppearanceResult, PlanesResult
from .run import Reference, compliance_reference, run

__all__ = [
    "BUILTINS",
    "PROCEDURAL",
    "AppearanceResult",
    "ExemplarIndex",
    "Load",
    "PlanesProblem",
    "PlanesResult",
    "Problem",
    "Reference",
    "Region",
    "Settings",
    "Support",
    "appearance_energy",
    "builtin",
    "compliance_reference",
    "make_exemplar",
    "patchmatch",
    "random_matches",
    "run",
    "target_patches",
]
