"""Material design from force–displacement pairs with L0 or L2 regularization (Li & Zheng 2022).

Given a hexahedral mesh, fixed vertices, load cases and the displacements wanted at selected
vertices, find per-element Young's moduli within bounds so that the simulated displacements match.

``run(problem, settings, *, out=, resume=, callback=, device=) -> MaterialResult``; built-in
problems ``bar`` and ``figure`` (:func:`builtin`); problems load from TOML with
:meth:`Problem.from_toml`. Targets from an independent solve (a finer mesh, measurement noise):
:meth:`Problem.with_fine_targets`; μ by the discrepancy principle: ``Problem(mu_rule="discrepancy",
noise=...)``.
"""

from .adjacency import distinct_values, face_adjacency, regions
from .admm import hard_threshold
from .fidelity import Fidelity
from .metrics import Quantization, displacement_errors, modulus_error, quantize
from .output import middle_slice
from .problem import LoadCase, Problem
from .problem_file import load_problem, problem_from_dict
from .problems import BUILTINS, bar_ground_truth, bar_problem, builtin, figure_mask, figure_problem
from .result import MaterialResult
from .run import run
from .settings import Settings
from .targets import RefinedMesh, add_noise, fine_targets, refine_hex

__all__ = [
    "BUILTINS",
    "Fidelity",
    "LoadCase",
    "MaterialResult",
    "Problem",
    "Quantization",
    "RefinedMesh",
    "Settings",
    "add_noise",
    "bar_ground_truth",
    "bar_problem",
    "builtin",
    "displacement_errors",
    "distinct_values",
    "face_adjacency",
    "figure_mask",
    "figure_problem",
    "fine_targets",
    "hard_threshold",
    "load_problem",
    "middle_slice",
    "modulus_error",
    "problem_from_dict",
    "quantize",
    "refine_hex",
    "regions",
    "run",
]
