"""The material-design problem: a hex mesh, supports, load cases with observed displacements, bounds
on Young's modulus and the regularization (Li & Zheng 2022, eq. 8).

:class:`Problem` and :class:`LoadCase` derive from :class:`designs.config.Config`: the scalar
fields are checked against their declared types when a problem is built (in code, from TOML or
from the command line), the mesh and the index and displacement arrays by :meth:`Problem.check`.
TOML files go through their own tables of the same layer (:mod:`.problem_file`).
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

import numpy as np
import torch
from pydantic import Field

from torchfem.errors import TorchFEMError

from ..config import Config, NonNegativeFloat, PoissonRatio, PositiveFloat

REGULARIZATIONS = ("l0", "l2")
WEIGHTINGS = ("mean", "sum")


def _tensor(value, dtype, name: str) -> torch.Tensor:
    """``value`` as a tensor of ``dtype`` (lists, numpy arrays and tensors), or a clear error."""
    if isinstance(value, torch.Tensor):
        return value if value.dtype == dtype else value.to(dtype)
    try:
        return torch.as_tensor(np.asarray(value, dtype=np.float64)).to(dtype)
    except (TypeError, ValueError):
        raise TorchFEMError(f"{name} = {value!r}: expected numbers") from None


def _indices(value, name: str) -> torch.Tensor:
    t = _tensor(value, torch.float64, name) if not isinstance(value, torch.Tensor) else value
    if t.is_floating_point():
        if not bool((t == t.round()).all()):
            raise TorchFEMError(f"{name}: vertex indices must be whole numbers")
        t = t.long()
    return t.reshape(-1).long()


@dataclass(frozen=True)
class LoadCase(Config):
    """One force–displacement pair.

    Attributes
    ----------
    force_vertices : (k,) long, vertices that carry a force.
    forces : (k, 3) float64, nodal forces in N.
    target_vertices : (c,) long, the observed vertices (the matrix S of eq. 8). They may include
        vertices without force (the paper's extra vertex sets, §4 Fig. 2).
    targets : (c, 3) float64, the wanted displacements ū in model length units, or None until
        :meth:`Problem.with_synthetic_targets` fills them from a forward solve.
    """

    force_vertices: Any
    forces: Any
    target_vertices: Any
    targets: Any = None

    def check(self) -> None:
        """Lists and arrays become tensors (indices long, forces and targets float64); shapes
        against the mesh are checked by :meth:`Problem.check`."""
        set_ = object.__setattr__
        set_(self, "force_vertices", _indices(self.force_vertices, "force_vertices"))
        set_(self, "target_vertices", _indices(self.target_vertices, "target_vertices"))
        forces = _tensor(self.forces, torch.float64, "forces")
        set_(self, "forces", forces if forces.is_floating_point() else forces.double())
        if self.targets is not None:
            targets = _tensor(self.targets, torch.float64, "targets")
            set_(self, "targets", targets if targets.is_floating_point() else targets.double())


@dataclass(frozen=True)
class Problem(Config):
    """Find per-element Young's moduli E in [E_min, E_max] so that S u(E) matches the targets.

    Attributes
    ----------
    mesh : an all-hexahedron Mesh or 3D Grid (model units, e.g. m).
    fixed : (f,) long, clamped vertices (all three components).
    load_cases : the force–displacement pairs (:class:`LoadCase`); all are solved as right-hand
        sides of one factorization.
    nu : Poisson's ratio, the same for every element.
    E_min, E_max : bounds on Young's modulus in Pa, 0 < E_min < E_max.
    regularization : ``"l0"`` (ADMM, paper §3.3) or ``"l2"`` (Σ (E_i − E_j)², Xu et al. 2015).
    mu : regularization weight μ (on the scaled variable E/E_ref, see weights).
    r_p : ADMM penalty r_p (L0 only). The ratio μ/r_p sets the hard threshold
        (E_i − E_j)² > 2μ/r_p and with it the sparsity (paper Figs. 5–6).
    weights : how μ and r_p are read: ``"mean"`` per observed displacement component and per
        adjacent pair (the same values hold on coarse and fine meshes of one shape), ``"sum"``
        the paper's sums as they stand (eq. 8 with the u_ref-scaled fidelity).
    E_ref : scale of the optimization variable x = E/E_ref in Pa (default E_max/10, so the
        bounds read as in the paper, 0 ≤ x ≤ 10).
    mu_rule : how μ is chosen: ``"given"`` (the value of ``mu``) or ``"discrepancy"``
        (Morozov's discrepancy principle: the μ whose fitted data misfit, RMS over the observed
        components and relative to each case's largest target, is ``tau`` times ``noise``; found
        by a search over μ with warm starts, :func:`designs.material.discrepancy.choose_mu`).
    noise : the targets' noise level, σ per displacement component relative to each case's
        largest target displacement (0.01: 1 %), or None when unknown. With a noise level ADMM
        also stops once the data misfit is at the discrepancy level and the regions settle,
        and its r_p adapts by residual balancing (Settings.penalty_growth).
    tau : the discrepancy principle's safety factor τ ≥ 1 (misfit = τ · noise).
    E_init : uniform initial modulus in Pa (default: the best uniform fit of the targets).
    E_true : optional (n_cells,) ground truth in Pa, for ε_E and for synthetic targets.
    grid : the Grid the mesh was cut from, if any, and ``grid_cells`` (n_cells,) the index of
        each mesh cell in it (result directories store the grid form then).
    name : a label for reports.
    length_unit : unit of the node coordinates (``"m"``, ``"cm"``, ``"mm"`` or ``"model"``).
    """

    mesh: Any
    fixed: Any
    load_cases: Any
    nu: PoissonRatio = 0.3
    E_min: PositiveFloat = 1e5
    E_max: PositiveFloat = 1e8
    regularization: Literal["l0", "l2"] = "l0"
    mu: NonNegativeFloat = 2e-6
    r_p: PositiveFloat = 2e-4
    weights: Literal["mean", "sum"] = "mean"
    mu_rule: Literal["given", "discrepancy"] = "given"
    noise: NonNegativeFloat | None = None
    tau: Annotated[float, Field(ge=1, le=3)] = 1.05
    E_ref: PositiveFloat | None = None
    E_init: PositiveFloat | None = None
    E_true: Any = None
    grid: Any = field(default=None, repr=False)
    grid_cells: Any = field(default=None, repr=False)
    name: str = "material"
    length_unit: Literal["m", "cm", "mm", "model"] = "model"

    def check(self) -> None:
        """The rules between fields and the mesh (each scalar's own range is in its type)."""
        _check(self)

    # ------------------------------------------------------------------ derived values
    @property
    def e_ref(self) -> float:
        return float(self.E_ref) if self.E_ref is not None else self.E_max / 10.0

    @property
    def n_cases(self) -> int:
        return len(self.load_cases)

    @property
    def n_observed(self) -> int:
        """Observed displacement components over all load cases, 3 Σ_k c_k."""
        return 3 * sum(len(lc.target_vertices) for lc in self.load_cases)

    def weight_scale(self, n_pairs: int) -> float:
        """The factor from ``mu``, ``r_p`` to the weights of the summed objective (eq. 8):
        n_obs / n_pairs for ``weights="mean"``, 1 for ``"sum"``.

        Minimising mean misfit + (μ/n_pairs) Σ ‖P‖₀ is minimising the summed misfit +
        μ (n_obs/n_pairs) Σ ‖P‖₀. Refining a mesh multiplies the adjacent pairs (∝ h⁻³) faster
        than the observed surface vertices (∝ h⁻²), so fixed summed weights grow relative to the
        data term: relative to its data, the summed weights of the 812-hex figure are 3.5×
        stronger on the 11,848-hex one (docs/material.md)."""
        if self.weights == "sum" or n_pairs == 0:
            return 1.0
        return self.n_observed / n_pairs

    # ------------------------------------------------------------------ copies
    def replace(self, **changes) -> Problem:
        """A copy with some fields changed (checked again)."""
        return dataclasses.replace(self, **changes)

    def to(self, device) -> Problem:
        """The problem with its mesh and arrays on ``device``."""
        device = torch.device(device)
        if self.mesh.device == device:
            return self

        def move(t):
            return None if t is None else t.to(device)

        cases = tuple(
            dataclasses.replace(
                lc,
                force_vertices=move(lc.force_vertices),
                forces=move(lc.forces),
                target_vertices=move(lc.target_vertices),
                targets=move(lc.targets),
            )
            for lc in self.load_cases
        )
        return dataclasses.replace(
            self,
            mesh=self.mesh.to(device),
            fixed=move(self.fixed),
            load_cases=cases,
            E_true=move(self.E_true),
        )

    def with_synthetic_targets(self, E_true=None, backend: str = "auto") -> Problem:
        """A copy whose targets are the displacements of a forward solve with ``E_true`` (Pa,
        (n_cells,); default ``self.E_true``) at each case's target vertices."""
        from .fidelity import Fidelity

        E = self.E_true if E_true is None else torch.as_tensor(E_true, dtype=torch.float64)
        if E is None:
            raise TorchFEMError("synthetic targets need a ground-truth E (E_true)")
        E = E.to(self.mesh.device)
        fid = Fidelity(self, backend=backend, need_targets=False)
        u = fid.displacements(E.to(self.mesh.dtype) / self.e_ref)
        cases = tuple(
            dataclasses.replace(lc, targets=u[k, lc.target_vertices].detach().clone())
            for k, lc in enumerate(self.load_cases)
        )
        return dataclasses.replace(self, load_cases=cases, E_true=E)

    def with_fine_targets(
        self, refine: int = 2, noise: float = 0.0, seed: int = 0, E_true=None
    ) -> Problem:
        """A copy whose targets come from an independent solve: the mesh with every hexahedron
        split ``refine`` × ``refine`` × ``refine`` (ground truth ``E_true`` passed to the
        children), sampled at the observed vertices, plus Gaussian noise of relative level
        ``noise`` seeded by ``seed`` (:func:`designs.material.targets.fine_targets`);
        ``E_true`` (n_cells,) Pa, default ``self.E_true``."""
        from .targets import fine_targets

        return fine_targets(self, refine, noise, seed, E_true)

    def with_noise(self, noise: float, seed: int = 0) -> Problem:
        """A copy with N(0, σ²) added to the targets, σ = ``noise`` × each case's largest
        target displacement (:func:`designs.material.targets.add_noise`)."""
        from .targets import add_noise

        return add_noise(self, noise, seed)

    # ------------------------------------------------------------------ plain data
    @classmethod
    def from_dict(cls, data: dict, *, source: str | None = None, base=".") -> Problem:
        """Build from the tables of a problem TOML file (``[mesh]``, ``[material]``, …; see
        :mod:`.problem_file`), files named there relative to ``base``."""
        from .problem_file import problem_from_dict

        return problem_from_dict(data, base=base, source=source)

    @classmethod
    def from_toml(cls, path, **overrides) -> Problem:
        """Read a problem from a TOML file (format in ``docs/material.md``); ``overrides``
        replace problem fields (e.g. ``mu=``)."""
        from .problem_file import load_problem

        return load_problem(path, **overrides)

    def to_dict(self) -> dict:
        """The problem as plain data (the keys of its TOML file, arrays as lists)."""

        def lst(t):
            return None if t is None else t.detach().cpu().tolist()

        return {
            "name": self.name,
            "mesh": {
                "n_nodes": self.mesh.n_nodes,
                "n_cells": self.mesh.n_cells,
                "unit": self.length_unit,
            },
            "material": {
                "nu": self.nu,
                "E_min": self.E_min,
                "E_max": self.E_max,
                "E_ref": self.e_ref,
                "E_init": self.E_init,
            },
            "regularization": {
                "type": self.regularization,
                "mu": self.mu,
                "r_p": self.r_p,
                "weights": self.weights,
                "mu_rule": self.mu_rule,
                "noise": self.noise,
                "tau": self.tau,
            },
            "fixed": lst(self.fixed),
            "load_cases": [
                {
                    "force_vertices": lst(lc.force_vertices),
                    "forces": lst(lc.forces),
                    "target_vertices": lst(lc.target_vertices),
                    "targets": lst(lc.targets),
                }
                for lc in self.load_cases
            ],
        }

    def digest(self) -> str:
        """SHA-256 of everything that defines the problem's iterates: the plain data of
        :meth:`to_dict` and the mesh's nodes and cells (a checkpoint must match it)."""
        import json

        h = hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode())
        for t in (self.mesh.nodes, self.mesh.cells):
            h.update(t.detach().cpu().contiguous().numpy().tobytes())
        return h.hexdigest()


# ---------------------------------------------------------------------------- checks
def _check_vertices(name: str, v: torch.Tensor, n_nodes: int) -> None:
    if v.dim() != 1 or len(v) == 0:
        raise TorchFEMError(f"{name} must be a non-empty list of vertex indices")
    lo, hi = int(v.min()), int(v.max())
    if lo < 0 or hi >= n_nodes:
        bad = lo if lo < 0 else hi
        raise TorchFEMError(
            f"{name}: vertex index {bad} out of range; valid indices are 0..{n_nodes - 1}"
        )


def _check(p: Problem) -> None:
    """Raise :class:`TorchFEMError` naming the first bad value of ``p``; normalize its arrays
    (indices long, E_true in the mesh's dtype, load cases a tuple)."""
    mesh = p.mesh
    if not all(hasattr(mesh, a) for a in ("cell_type", "nodes", "cells", "n_nodes")):
        raise TorchFEMError(f"mesh must be a torchfem Mesh or Grid, got {type(mesh).__name__}")
    if mesh.cell_type != "hexahedron":
        raise TorchFEMError(
            f"material design needs an all-hexahedron mesh, got {mesh.cell_type!r} cells"
        )
    if p.E_min >= p.E_max:
        raise TorchFEMError(f"E_min must be below E_max, got E_min={p.E_min} >= E_max={p.E_max}")
    if p.mu_rule == "discrepancy" and not p.noise:
        raise TorchFEMError(
            "mu_rule = 'discrepancy' needs the targets' noise level: set noise (0.01 for 1 %)"
        )
    if p.E_init is not None and not (p.E_min <= p.E_init <= p.E_max):
        raise TorchFEMError(f"E_init={p.E_init} is outside [E_min, E_max]=[{p.E_min}, {p.E_max}]")
    set_ = object.__setattr__
    fixed = None if p.fixed is None else _indices(p.fixed, "fixed")
    if fixed is None or len(fixed) == 0:
        raise TorchFEMError(
            "no fixed vertices: the structure would float freely; give the clamped vertices"
        )
    _check_vertices("fixed", fixed, mesh.n_nodes)
    set_(p, "fixed", fixed)
    cases = p.load_cases
    if isinstance(cases, LoadCase):
        cases = (cases,)
    cases = tuple(cases or ())
    if len(cases) == 0:
        raise TorchFEMError("give at least one load case (forces and target displacements)")
    for k, lc in enumerate(cases):
        if not isinstance(lc, LoadCase):
            raise TorchFEMError(f"load case {k} must be a LoadCase, got {type(lc).__name__}")
        _check_case(k, lc, mesh.n_nodes)
    set_(p, "load_cases", cases)
    if p.E_true is not None:
        E = _tensor(p.E_true, mesh.dtype, "E_true")
        if E.shape != (mesh.n_cells,):
            raise TorchFEMError(f"E_true must have shape ({mesh.n_cells},), got {tuple(E.shape)}")
        if not bool(torch.isfinite(E).all()) or not bool((E > 0).all()):
            raise TorchFEMError("E_true must be positive finite moduli")
        set_(p, "E_true", E)


def _check_case(k: int, lc: LoadCase, n_nodes: int) -> None:
    where = f"load case {k}"
    _check_vertices(f"{where}: target_vertices", lc.target_vertices, n_nodes)
    if len(lc.force_vertices) == 0 or not bool((lc.forces != 0).any()):
        raise TorchFEMError(
            f"{where}: targets without forces; every load case needs a non-zero force "
            "(observed vertices without load belong to a case that has one)"
        )
    _check_vertices(f"{where}: force_vertices", lc.force_vertices, n_nodes)
    if lc.forces.shape != (len(lc.force_vertices), 3):
        raise TorchFEMError(
            f"{where}: forces must have shape ({len(lc.force_vertices)}, 3), "
            f"got {tuple(lc.forces.shape)}"
        )
    if not bool(torch.isfinite(lc.forces).all()):
        raise TorchFEMError(f"{where}: forces contain NaN or inf")
    if lc.targets is not None and lc.targets.shape != (len(lc.target_vertices), 3):
        raise TorchFEMError(
            f"{where}: targets must have shape ({len(lc.target_vertices)}, 3), "
            f"got {tuple(lc.targets.shape)}"
        )
    if lc.targets is not None and not torch.isfinite(lc.targets).all():
        raise TorchFEMError(f"{where}: targets contain NaN or inf")
