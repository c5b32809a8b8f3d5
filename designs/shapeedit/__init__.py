"""Stress-reducing shape edits on quadratic-tet meshes (paper 004, Xie et al.).

A tet mesh (:func:`torchfem.tetmesh.tetrahedralize` of a closed surface) is cut into
:class:`Domains`; a :class:`ShapeEditor` scales, turns and moves them and gives the vertex von
Mises stress after each edit by updating only the stiffness entries the edit touched
(:class:`torchfem.domain_stiffness.DomainStiffness`); :func:`optimize_scaling` finds the least
scaling that brings the stress under a threshold (SQP, Clarabel); :func:`run_shape_edit` does it all
and writes the edited surface, the mesh with its fields, a picture and a JSON summary.
Built-in set-ups: :func:`builtin` (``"opener"``, ``"bird"``). See docs/shapeedit.md.
"""

from .domains import Domains
from .editor import PLA, PLA_DENSITY, PLA_LIMIT, Analysis, ShapeEditor, vertex_von_mises
from .optimize import ScalingResult, optimize_scaling
from .problems import BUILTINS, Setup, builtin
from .run import ShapeEditResult, run_shape_edit, stress_png
from .shapes import Part, bird, opener

__all__ = [
    "BUILTINS",
    "PLA",
    "PLA_DENSITY",
    "PLA_LIMIT",
    "Analysis",
    "Domains",
    "Part",
    "ScalingResult",
    "Setup",
    "ShapeEditResult",
    "ShapeEditor",
    "bird",
    "builtin",
    "opener",
    "optimize_scaling",
    "run_shape_edit",
    "stress_png",
    "vertex_von_mises",
]
