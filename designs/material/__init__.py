"""Material design from force–displacement pairs with L0 or L2 regularization (Li & Zheng 2022).

Given a hexahedral mesh, fixed vertices, load cases and the displacements wanted at selected
vertices, find per-element Young's moduli within bounds so that the simulated displacements match.
"""

from .adjacency import distinct_values, face_adjacency, regions
from .fidelity import Fidelity
from .metrics import Quantization, displacement_errors, modulus_error, quantize
from .optimize import Result, Settings, hard_threshold, run
from .output import middle_slice, write_result
from .problem import LoadCase, Problem, load_problem, problem_from_dict
from .problems import bar_ground_truth, bar_problem, figure_mask, figure_problem

__all__ = [
    "Fidelity",
    "LoadCase",
    "Problem",
    "Quantization",
    "Result",
    "Settings",
    "bar_ground_truth",
    "bar_problem",
    "displacement_errors",
    "distinct_values",
    "face_adjacency",
    "figure_mask",
    "figure_problem",
    "hard_threshold",
    "load_problem",
    "middle_slice",
    "modulus_error",
    "problem_from_dict",
    "quantize",
    "regions",
    "run",
    "write_result",
]
