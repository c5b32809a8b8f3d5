"""What a material-design run produced: :class:`MaterialResult`, its summary and its result
directory (``docs/results.md``)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..result import Result
from .metrics import Quantization
from .problem import Problem
from .settings import Settings


@dataclass(frozen=True)
class MaterialResult:
    """Outcome of :func:`~designs.material.run`.

    Attributes
    ----------
    problem, settings : what was solved, and how.
    E : (n_cells,) Young's modulus per element in Pa.
    u : (n_cases, n_nodes, 3) displacements under each load case.
    eps_u : ε_u per load case, eq. (15); ``eps_u_max`` the overall (max) value.
    eps_E : ε_E, eq. (16), when the problem has a ground truth, else None.
    quantization : distinct values and regions (and palette snap).
    iterations : ADMM iterations (L0) or L-BFGS-B iterations (L2).
    evaluations : fidelity evaluations (each a forward and an adjoint multi-rhs solve, by a new
        factorization or by CG on an earlier one), resumed runs included.
    factorizations : numeric factorizations of the direct path (0 when it is off).
    converged : the residual tolerances (L0) or L-BFGS-B's own test (L2) were met.
    history : per-iteration lists (``objective``, ``fidelity``, ``primal``, ``dual``, …) and the
        one-entry lists ``fidelity_admm``, ``fidelity_refit``, ``regions_merged``, ``mu_sum``,
        ``r_p_sum``.
    time_s : wall-clock seconds (resumed runs included).
    cg_iterations : preconditioned CG iterations of the direct path's factorization reuse
        (each one solve with an existing factor); ``cg_solves`` the systems CG solved.
    resumed_from : the checkpoint's iteration when the run resumed, else None.
    path, files : the result directory and the files written there, when ``out`` was given.
    """

    problem: Problem
    settings: Settings
    E: torch.Tensor
    u: torch.Tensor
    eps_u: tuple[float, ...]
    eps_E: float | None
    quantization: Quantization
    iterations: int
    evaluations: int
    factorizations: int
    converged: bool
    history: dict = field(repr=False)
    time_s: float = 0.0
    cg_iterations: int = 0
    cg_solves: int = 0
    resumed_from: int | None = None
    path: Path | None = None
    files: dict = field(default_factory=dict)

    @property
    def eps_u_max(self) -> float:
        return max(self.eps_u)

    @property
    def n_regions(self) -> int:
        return self.quantization.n_regions

    def summary(self) -> dict:
        """Scalars for reports and ``--json`` (``mu_sum``, ``r_p_sum``: the weights of the
        summed objective, eq. 8, after :meth:`Problem.weight_scale`)."""
        q = self.quantization
        out = {
            "problem": self.problem.name,
            "regularization": self.problem.regularization,
            "n_cells": self.problem.mesh.n_cells,
            "eps_u": self.eps_u_max,
            "eps_u_cases": list(self.eps_u),
            "eps_E": self.eps_E,
            "n_regions": q.n_regions,
            "n_values": q.n_values,
            "iterations": self.iterations,
            "evaluations": self.evaluations,
            "factorizations": self.factorizations,
            "cg_iterations": self.cg_iterations,
            "cg_solves": self.cg_solves,
            "converged": self.converged,
            "time_s": self.time_s,
            "mu_sum": self.history.get("mu_sum", [None])[0],
            "r_p_sum": self.history.get("r_p_sum", [None])[0],
        }
        if q.eps_u_snapped is not None:
            out["eps_u_snapped"] = max(q.eps_u_snapped)
        return out

    def to_result(self) -> Result:
        """The result directory's record (format version 1): ``density`` is 1 on the mesh's
        cells of the problem's grid (a mesh read from a file: a one-cell bounding box), the
        mesh itself in ``nodes``/``cells`` and the fields ``youngs_modulus`` …"""
        from .output import grid_form

        p = self.problem
        density, cell_size, origin, to_grid = grid_form(p)
        E = self.E.detach().cpu().numpy()
        q = self.quantization
        fields = {
            "nodes": p.mesh.nodes.cpu().numpy(),
            "cells": p.mesh.cells.cpu().numpy().astype(np.int64),
            "youngs_modulus": E,
            "region": q.labels.astype(np.int64),
            "displacement": self.u.detach().cpu().numpy(),
        }
        desc = {
            "nodes": "hexahedral mesh vertices (n_nodes, 3)",
            "cells": "hexahedra (n_cells, 8), VTK order, meshio type 'hexahedron'",
            "youngs_modulus": "Young's modulus per mesh cell in Pa (n_cells,)",
            "region": "material region per mesh cell (n_cells,)",
            "displacement": "displacements per load case (n_cases, n_nodes, 3)",
        }
        anchors = None
        if to_grid is not None:
            fields["youngs_modulus_grid"] = to_grid(E)
            desc["youngs_modulus_grid"] = "Young's modulus in Pa on the grid (0 outside the mesh)"
            touched = torch.zeros(p.mesh.n_nodes, dtype=torch.bool)
            touched[p.fixed.cpu()] = True
            for lc in p.load_cases:
                touched[lc.force_vertices.cpu()] = True
            anchors = to_grid(touched[p.mesh.cells.cpu()].any(1).numpy(), False)
        if p.E_true is not None:
            fields["youngs_modulus_true"] = p.E_true.cpu().numpy()
            desc["youngs_modulus_true"] = "ground-truth Young's modulus per mesh cell in Pa"
        if q.E_snapped is not None:
            fields["youngs_modulus_snapped"] = q.E_snapped.cpu().numpy()
            desc["youngs_modulus_snapped"] = "moduli snapped to the palette, Pa"
        settings = dataclasses.asdict(self.settings)
        settings["palette"] = None if self.settings.palette is None else list(self.settings.palette)
        settings["resumed_from"] = self.resumed_from
        return Result(
            design="material",
            density=density,
            cell_size=cell_size,
            origin=origin,
            problem=p.to_dict(),
            settings=settings,
            summary={k: v for k, v in self.summary().items() if k != "time_s"},
            history=self.history,
            timings={"total_s": self.time_s},
            anchors=anchors,
            fields=fields,
            field_descriptions=desc,
            length_unit=p.length_unit,
        )

    def outputs(self) -> dict:
        """The files beside result.npz/json, by name: ``material.vtu`` (with ``settings.vtu``)
        and ``region_<k>.stl`` per region (with ``settings.stl``)."""
        from .output import write_region_stl, write_vtu

        files = {}
        if self.settings.vtu:
            files["material.vtu"] = lambda path: write_vtu(path, self)
        if self.settings.stl:
            for k in range(self.n_regions):
                files[f"region_{k}.stl"] = lambda path, k=k: write_region_stl(path, self, k)
        return files
