"""The material-design problem: a hex mesh, supports, load cases with observed displacements, bounds
on Young's modulus and the regularization (Li & Zheng 2022, eq. 8), built in code or from TOML.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from torchfem import Grid, Mesh
from torchfem.errors import TorchFEMError

REGULARIZATIONS = ("l0", "l2")
WEIGHTINGS = ("mean", "sum")


@dataclass(frozen=True)
class LoadCase:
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

    force_vertices: torch.Tensor
    forces: torch.Tensor
    target_vertices: torch.Tensor
    targets: torch.Tensor | None = None


@dataclass(frozen=True)
class Problem:
    """Find per-element Young's moduli E in [E_min, E_max] so that S u(E) matches the targets.

    Attributes
    ----------
    mesh : an all-hexahedron :class:`~torchfem.Mesh` or 3D :class:`~torchfem.Grid` (model units,
        e.g. m).
    fixed : (f,) long, clamped vertices (all three components).
    load_cases : the force–displacement pairs; all are solved as right-hand sides of one
        factorization.
    nu : Poisson's ratio, the same for every element.
    E_min, E_max : bounds on Young's modulus in Pa, ``0 < E_min < E_max``.
    regularization : ``"l0"`` (ADMM, paper §3.3) or ``"l2"`` (Σ (E_i − E_j)², Xu et al.).
    mu : regularization weight μ (on the scaled variable E/E_ref, see below).
    r_p : ADMM penalty r_p (L0 only). The ratio μ/r_p sets the hard threshold
        (E_i − E_j)² > 2μ/r_p and with it the sparsity (paper Figs. 5–6).
    weights : how μ and r_p are read. ``"mean"`` (default): per observed displacement component
        and per adjacent pair, i.e. they weigh the *mean* of the pair terms against the *mean*
        squared (u_ref-scaled) misfit, so that the same values hold on coarse and fine meshes
        of one shape; the optimizer multiplies both by n_obs / n_pairs (:meth:`weight_scale`).
        ``"sum"``: the paper's sums as they stand (eq. 8 with the u_ref-scaled fidelity).
    E_ref : scale of the optimization variable x = E/E_ref in Pa; default E_max/10, so the bounds
        read as in the paper (0 ≤ x ≤ 10).
    E_init : uniform initial modulus in Pa; default: the best uniform fit of the targets.
    E_true : optional (n_cells,) ground truth in Pa, for ε_E and for synthetic targets.
    grid : the :class:`~torchfem.Grid` the mesh was cut from, if any, and ``grid_cells`` (n_cells,)
        the index of each mesh cell in it (result directories store the grid form then).
    name : a label for reports.
    length_unit : unit of the node coordinates (``"m"``, ``"mm"`` or ``"model"``).
    """

    mesh: Mesh
    fixed: torch.Tensor
    load_cases: tuple[LoadCase, ...]
    nu: float = 0.3
    E_min: float = 1e5
    E_max: float = 1e8
    regularization: str = "l0"
    mu: float = 2e-6
    r_p: float = 2e-4
    weights: str = "mean"
    E_ref: float | None = None
    E_init: float | None = None
    E_true: torch.Tensor | None = None
    grid: Grid | None = field(default=None, repr=False)
    grid_cells: torch.Tensor | None = field(default=None, repr=False)
    name: str = "material"
    length_unit: str = "model"

    def __post_init__(self):
        validate(self)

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

    def with_synthetic_targets(self, E_true=None, backend: str = "auto") -> Problem:
        """A copy whose targets are the displacements of a forward solve with ``E_true`` (Pa,
        (n_cells,); default ``self.E_true``) at each case's target vertices."""
        from .fidelity import Fidelity

        E = self.E_true if E_true is None else torch.as_tensor(E_true, dtype=torch.float64)
        if E is None:
            raise TorchFEMError("synthetic targets need a ground-truth E (E_true)")
        fid = Fidelity(self, backend=backend, need_targets=False)
        u = fid.displacements(E.to(self.mesh.dtype) / self.e_ref)
        cases = tuple(
            replace(lc, targets=u[k, lc.target_vertices].detach().clone())
            for k, lc in enumerate(self.load_cases)
        )
        return replace(self, load_cases=cases, E_true=E)

    def to_dict(self) -> dict:
        """The problem as plain data (the keys of its TOML file, arrays as lists)."""

        def lst(t):
            return None if t is None else t.detach().cpu().tolist()

        return {
            "name": self.name,
            "mesh": {"n_nodes": self.mesh.n_nodes, "n_cells": self.mesh.n_cells},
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


# ---------------------------------------------------------------------------- validation
def _check_vertices(name: str, v: torch.Tensor, n_nodes: int) -> None:
    if v.dim() != 1 or len(v) == 0:
        raise TorchFEMError(f"{name} must be a non-empty list of vertex indices")
    lo, hi = int(v.min()), int(v.max())
    if lo < 0 or hi >= n_nodes:
        bad = lo if lo < 0 else hi
        raise TorchFEMError(
            f"{name}: vertex index {bad} out of range; valid indices are 0..{n_nodes - 1}"
        )


def validate(p: Problem) -> None:
    """Raise :class:`TorchFEMError` naming the first bad value of ``p``."""
    mesh = p.mesh
    if mesh.cell_type != "hexahedron":
        raise TorchFEMError(
            f"material design needs an all-hexahedron mesh, got {mesh.cell_type!r} cells"
        )
    if not (np.isfinite(p.E_min) and np.isfinite(p.E_max)) or p.E_min <= 0:
        raise TorchFEMError(f"E_min must be a positive finite modulus, got {p.E_min}")
    if p.E_min >= p.E_max:
        raise TorchFEMError(f"E_min must be below E_max, got E_min={p.E_min} >= E_max={p.E_max}")
    if not (-1.0 < p.nu < 0.5):
        raise TorchFEMError(f"Poisson's ratio must be in (-1, 0.5), got {p.nu}")
    if p.regularization not in REGULARIZATIONS:
        raise TorchFEMError(
            f"regularization must be one of {REGULARIZATIONS}, got {p.regularization!r}"
        )
    if p.weights not in WEIGHTINGS:
        raise TorchFEMError(f"weights must be one of {WEIGHTINGS}, got {p.weights!r}")
    if not (p.mu >= 0 and np.isfinite(p.mu)):
        raise TorchFEMError(f"mu must be a finite weight >= 0, got {p.mu}")
    if p.regularization == "l0" and not (p.r_p > 0 and np.isfinite(p.r_p)):
        raise TorchFEMError(f"r_p must be a finite penalty > 0, got {p.r_p}")
    if p.E_ref is not None and not p.E_ref > 0:
        raise TorchFEMError(f"E_ref must be positive, got {p.E_ref}")
    if p.E_init is not None and not (p.E_min <= p.E_init <= p.E_max):
        raise TorchFEMError(f"E_init={p.E_init} is outside [E_min, E_max]=[{p.E_min}, {p.E_max}]")
    if p.fixed is None or len(p.fixed) == 0:
        raise TorchFEMError(
            "no fixed vertices: the structure would float freely; give the clamped vertices"
        )
    _check_vertices("fixed", p.fixed, mesh.n_nodes)
    if len(p.load_cases) == 0:
        raise TorchFEMError("give at least one load case (forces and target displacements)")
    for k, lc in enumerate(p.load_cases):
        where = f"load case {k}"
        _check_vertices(f"{where}: target_vertices", lc.target_vertices, mesh.n_nodes)
        if len(lc.force_vertices) == 0 or not bool((lc.forces != 0).any()):
            raise TorchFEMError(
                f"{where}: targets without forces; every load case needs a non-zero force "
                "(observed vertices without load belong to a case that has one)"
            )
        _check_vertices(f"{where}: force_vertices", lc.force_vertices, mesh.n_nodes)
        if lc.forces.shape != (len(lc.force_vertices), 3):
            raise TorchFEMError(
                f"{where}: forces must have shape ({len(lc.force_vertices)}, 3), "
                f"got {tuple(lc.forces.shape)}"
            )
        if lc.targets is not None and lc.targets.shape != (len(lc.target_vertices), 3):
            raise TorchFEMError(
                f"{where}: targets must have shape ({len(lc.target_vertices)}, 3), "
                f"got {tuple(lc.targets.shape)}"
            )
        if lc.targets is not None and not torch.isfinite(lc.targets).all():
            raise TorchFEMError(f"{where}: targets contain NaN or inf")
    if p.E_true is not None and p.E_true.shape != (mesh.n_cells,):
        raise TorchFEMError(
            f"E_true must have shape ({mesh.n_cells},), got {tuple(p.E_true.shape)}"
        )


# ---------------------------------------------------------------------------- TOML
def _vertices(mesh: Mesh, spec, name: str) -> torch.Tensor:
    """Vertex indices from a list of ints or a table ``{box = [[lo], [hi]]}``."""
    if isinstance(spec, dict):
        if "box" not in spec:
            raise TorchFEMError(f"{name}: give a list of vertex indices or {{box = [lo, hi]}}")
        lo, hi = spec["box"]
        sel = mesh.select_nodes(box=(lo, hi))
        if len(sel) == 0:
            raise TorchFEMError(f"{name}: the box {spec['box']} contains no vertices")
        return sel
    try:
        v = torch.as_tensor(np.asarray(spec, dtype=np.int64).reshape(-1))
    except (TypeError, ValueError):
        raise TorchFEMError(f"{name}: expected vertex indices, got {spec!r}") from None
    return v


def _array(spec, base: Path, name: str) -> torch.Tensor:
    """A float array inline or from a .npy file path."""
    if isinstance(spec, str):
        path = (base / spec).resolve()
        if not path.exists():
            raise FileNotFoundError(f"{name}: no such file {path}")
        return torch.as_tensor(np.load(path, allow_pickle=False), dtype=torch.float64)
    try:
        return torch.as_tensor(np.asarray(spec, dtype=np.float64))
    except (TypeError, ValueError):
        raise TorchFEMError(f"{name}: expected numbers, got {spec!r}") from None


def load_problem(path, **overrides) -> Problem:
    """Build a :class:`Problem` from a TOML file (format in ``docs/material.md``).

    Load cases without ``targets`` get them from a forward solve with ``[ground_truth] E``.
    Keyword ``overrides`` replace problem fields (e.g. ``mu=``).
    """
    from torchfem.io import read_mesh

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such problem file: {path}")
    try:
        cfg = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise TorchFEMError(f"cannot parse {path}: {exc}") from None
    base = path.parent
    return problem_from_dict(cfg, base=base, read_mesh=read_mesh, **overrides)


def problem_from_dict(cfg: dict, *, base=Path("."), read_mesh=None, **overrides) -> Problem:
    """Build a :class:`Problem` from the parsed TOML tables (see :func:`load_problem`)."""
    base = Path(base)
    mspec = cfg.get("mesh")
    if not isinstance(mspec, dict) or not ({"file", "grid"} & set(mspec)):
        raise TorchFEMError("[mesh] needs file = 'path' (meshio) or grid = {shape = [nx, ny, nz]}")
    grid = None
    if "file" in mspec:
        if read_mesh is None:
            from torchfem.io import read_mesh
        mesh = read_mesh(base / mspec["file"])
    else:
        g = mspec["grid"]
        shape = g.get("shape")
        if shape is None or len(shape) != 3:
            raise TorchFEMError(f"[mesh] grid.shape must be 3 cell counts, got {shape!r}")
        mesh = grid = Grid(shape, g.get("cell_size", 1.0), g.get("origin"))
    mat = cfg.get("material", {})
    reg = cfg.get("regularization", {})
    fixed_spec = cfg.get("fixed", {}).get("vertices", cfg.get("fixed", {}))
    fixed = _vertices(mesh, fixed_spec, "fixed") if fixed_spec not in ({}, None) else None
    if fixed is None or len(fixed) == 0:
        raise TorchFEMError(
            "no fixed vertices: the structure would float freely; give [fixed] vertices"
        )
    cases = []
    for k, lc in enumerate(cfg.get("load_cases", [])):
        where = f"load_cases[{k}]"
        fv = _vertices(mesh, lc.get("force_vertices", []), f"{where}.force_vertices")
        if "forces" in lc:
            f = _array(lc["forces"], base, f"{where}.forces").reshape(-1, 3)
        elif "force" in lc:
            f = _array(lc["force"], base, f"{where}.force").reshape(1, 3).expand(len(fv), 3)
        else:
            f = torch.zeros(len(fv), 3)
        tv = _vertices(mesh, lc.get("target_vertices", []), f"{where}.target_vertices")
        t = (
            _array(lc["targets"], base, f"{where}.targets").reshape(-1, 3)
            if "targets" in lc
            else None
        )
        cases.append(LoadCase(fv, f.clone(), tv, t))
    E_true = None
    if "ground_truth" in cfg and "E" in cfg["ground_truth"]:
        E_true = _array(cfg["ground_truth"]["E"], base, "ground_truth.E").reshape(-1)
    fields = dict(
        mesh=mesh,
        fixed=fixed,
        load_cases=tuple(cases),
        nu=float(mat.get("nu", 0.3)),
        E_min=float(mat.get("E_min", 1e5)),
        E_max=float(mat.get("E_max", 1e8)),
        E_ref=mat.get("E_ref"),
        E_init=mat.get("E_init"),
        regularization=str(reg.get("type", "l0")).lower(),
        mu=float(reg.get("mu", Problem.mu)),
        r_p=float(reg.get("r_p", Problem.r_p)),
        weights=str(reg.get("weights", Problem.weights)).lower(),
        E_true=E_true,
        grid=grid,
        grid_cells=None if grid is None else torch.arange(mesh.n_cells),
        name=str(cfg.get("name", "material")),
        length_unit=str(mspec.get("unit", "model")),
    )
    fields.update(overrides)
    problem = Problem(**fields)
    if any(lc.targets is None for lc in problem.load_cases):
        if problem.E_true is None:
            raise TorchFEMError(
                "load cases without targets need [ground_truth] E to synthesize them"
            )
        problem = problem.with_synthetic_targets()
    return problem
