"""The material problem's TOML file, table by table, through the one validation layer.

Each table is a :class:`~designs.config.Config` dataclass, so every key is checked for its type
and range, and an unknown key is an error naming the valid ones::

    name = "part"
    [mesh]
    file = "part.vtu"                 # or grid = { shape = [nx, ny, nz], cell_size, origin }
    unit = "m"
    [material]
    nu = 0.3
    E_min = 1e5
    E_max = 1e8                       # E_ref, E_init optional
    [regularization]
    type = "l0"                       # mu, r_p, weights = "mean" | "sum"
    mu = "discrepancy"                # or a number; "discrepancy" needs the noise level:
    noise = 0.01                      # σ / max|ū| of the targets (default: [targets] noise)
    tau = 1.05                        # misfit = tau * noise
    [fixed]
    vertices = { box = [[0, 0, 0], [0, 1, 1]] }     # or a list of vertex indices
    [[load_cases]]
    force_vertices = [17, 18]
    force = [0.0, 0.0, -1.0]          # per vertex; or forces = [[...], ...] or "forces.npy"
    target_vertices = [17, 18, 30]
    targets = "targets.npy"           # (c, 3); omitted: synthesized from [ground_truth]
    [ground_truth]
    E = "E.npy"                       # per-cell Pa, or a list
    [targets]                         # targets made from [ground_truth] E (optional)
    source = "fine"                   # "model": this mesh, for cases without targets;
    refine = 2                        # "fine": every hex split 2x2x2, for every case
    noise = 0.01                      # Gaussian, σ = noise * max|ū| per case, seeded
    seed = 0

:func:`problem_from_dict` turns the checked tables into a :class:`~.problem.Problem` (whose own
checks see the mesh: vertex ranges, shapes).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import torch
from pydantic import Field

from torchfem import Grid
from torchfem.errors import TorchFEMError

from ..config import (
    Config,
    NonNegativeFloat,
    NonNegativeInt,
    PoissonRatio,
    PositiveFloat,
    PositiveInt,
    load_toml,
)
from .problem import LoadCase, Problem

__all__ = ["load_problem", "problem_from_dict"]

#: Largest grid (cells) a problem file may ask for: every evaluation factorizes K, and far below
#: this the factor no longer fits one machine.
MAX_GRID_CELLS = 2_000_000

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
#: A box ``[[lo x, y, z], [hi x, y, z]]`` in model coordinates.
Box = Annotated[list[Vec3], Field(min_length=2, max_length=2)]
#: Displacements or forces, one row (x, y, z) per vertex, inline; or a ``.npy`` file.
Rows = list[Vec3] | str


@dataclass
class BoxSelection(Config):
    """The vertices inside ``box`` (inclusive up to round-off)."""

    box: Box


Vertices = list[NonNegativeInt] | BoxSelection


@dataclass
class GridTable(Config):
    """A structured grid of hexahedra: ``shape`` cells per axis, edge ``cell_size``, first node
    at ``origin``."""

    shape: Annotated[list[PositiveInt], Field(min_length=3, max_length=3)]
    cell_size: PositiveFloat | Annotated[list[PositiveFloat], Field(min_length=3, max_length=3)] = (
        1.0
    )
    origin: Vec3 | None = None

    def check(self):
        n = int(np.prod(self.shape, dtype=np.float64))
        if n > MAX_GRID_CELLS:
            raise TorchFEMError(
                f"shape = {self.shape}: {n} cells, more than the {MAX_GRID_CELLS} that "
                "material design can factorize"
            )


@dataclass
class MeshTable(Config):
    """``file`` (any format meshio reads, all hexahedra) or ``grid``; ``unit`` of the
    coordinates."""

    file: str | None = None
    grid: GridTable | None = None
    unit: Literal["m", "cm", "mm", "model"] = "model"

    def check(self):
        if (self.file is None) == (self.grid is None):
            raise TorchFEMError(
                "[mesh] needs file = 'path' (meshio) or grid = {shape = [nx, ny, nz]}, not both"
                if self.file is not None
                else "[mesh] needs file = 'path' (meshio) or grid = {shape = [nx, ny, nz]}"
            )


@dataclass
class MaterialTable(Config):
    nu: PoissonRatio = 0.3
    E_min: PositiveFloat = Problem.E_min
    E_max: PositiveFloat = Problem.E_max
    E_ref: PositiveFloat | None = None
    E_init: PositiveFloat | None = None


@dataclass
class RegularizationTable(Config):
    """``mu`` a number or ``"discrepancy"`` (Problem.mu_rule); ``noise`` the targets' noise
    level and ``tau`` the discrepancy principle's factor."""

    type: Literal["l0", "l2"] = "l0"
    mu: NonNegativeFloat = Problem.mu  # "discrepancy" is taken out before validation
    r_p: PositiveFloat = Problem.r_p
    weights: Literal["mean", "sum"] = "mean"
    noise: NonNegativeFloat | None = None
    tau: Annotated[float, Field(ge=1, le=3)] = Problem.tau


@dataclass
class TargetsTable(Config):
    """Targets made from ``[ground_truth] E``: by this mesh (``source = "model"``, for load
    cases without targets) or by the mesh refined ``refine`` times per axis (``"fine"``, for
    every case: data the fitting model did not make), plus Gaussian ``noise`` (relative to each
    case's largest displacement) drawn with ``seed``."""

    source: Literal["model", "fine"] = "model"
    refine: Annotated[int, Field(ge=1, le=4)] = 2
    noise: NonNegativeFloat = 0.0
    seed: NonNegativeInt = 0


@dataclass
class FixedTable(Config):
    """Clamped vertices: ``vertices`` (indices or ``{box = ...}``) or ``box``."""

    vertices: Vertices | None = None
    box: Box | None = None

    def check(self):
        if self.vertices is not None and self.box is not None:
            raise TorchFEMError("[fixed] takes vertices or box, not both")


@dataclass
class LoadCaseTable(Config):
    """One force–displacement pair: a force per loaded vertex (``force``, the same for each, or
    ``forces``, one row each) and the wanted displacements of the observed vertices."""

    force_vertices: Vertices | None = None
    force: Vec3 | None = None
    forces: Rows | None = None
    target_vertices: Vertices | None = None
    targets: Rows | None = None

    def check(self):
        if self.force is not None and self.forces is not None:
            raise TorchFEMError("a load case takes force or forces, not both")
        for key in ("force_vertices", "target_vertices"):
            if getattr(self, key) is None:
                raise TorchFEMError(f"{key} is missing")


@dataclass
class GroundTruthTable(Config):
    E: list[PositiveFloat] | str | None = None


@dataclass
class ProblemFile(Config):
    """The top level of a problem file."""

    mesh: MeshTable | None = None
    fixed: FixedTable = field(default_factory=FixedTable)
    load_cases: list[LoadCaseTable] = field(default_factory=list)
    name: str = "material"
    material: MaterialTable = field(default_factory=MaterialTable)
    regularization: RegularizationTable = field(default_factory=RegularizationTable)
    ground_truth: GroundTruthTable = field(default_factory=GroundTruthTable)
    targets: TargetsTable = field(default_factory=TargetsTable)

    def check(self):
        if self.mesh is None:
            raise TorchFEMError(
                "[mesh] is missing: give file = 'path' (meshio) or grid = {shape = [nx, ny, nz]}"
            )


# ---------------------------------------------------------------------------- building
def load_problem(path, **overrides) -> Problem:
    """Build a :class:`~.problem.Problem` from a TOML file (format in ``docs/material.md``).

    Load cases without ``targets`` get them from a forward solve with ``[ground_truth] E``.
    Keyword ``overrides`` replace problem fields (e.g. ``mu=``).
    """
    path = Path(path)
    return problem_from_dict(load_toml(path), base=path.parent, source=str(path), **overrides)


def problem_from_dict(cfg: dict, *, base=".", source: str | None = None, **overrides) -> Problem:
    """Build a :class:`~.problem.Problem` from the parsed TOML tables (see :func:`load_problem`);
    files are relative to ``base``, errors start with ``source`` when given."""
    reg = cfg.get("regularization")
    by_discrepancy = isinstance(reg, dict) and reg.get("mu") == "discrepancy"
    if by_discrepancy:
        cfg = {**cfg, "regularization": {k: v for k, v in reg.items() if k != "mu"}}
    spec = ProblemFile.from_dict(cfg, source=source)
    if by_discrepancy:
        overrides = {"mu_rule": "discrepancy", **overrides}
    try:
        return _build(spec, Path(base), overrides)
    except TorchFEMError as exc:
        if source is None:
            raise
        raise type(exc)(f"{source}: {exc}") from None


def _build(spec: ProblemFile, base: Path, overrides: dict) -> Problem:
    grid = None
    if spec.mesh.file is not None:
        from torchfem.io import read_mesh

        mesh = read_mesh(base / spec.mesh.file)
    else:
        g = spec.mesh.grid
        mesh = grid = Grid(tuple(g.shape), g.cell_size, g.origin)
    fixed_spec = spec.fixed.vertices if spec.fixed.box is None else BoxSelection(spec.fixed.box)
    if fixed_spec is None:
        raise TorchFEMError(
            "no fixed vertices: the structure would float freely; give [fixed] vertices"
        )
    fixed = _vertices(mesh, fixed_spec, "fixed")
    cases = []
    for k, lc in enumerate(spec.load_cases):
        where = f"load_cases[{k}]"
        fv = _vertices(mesh, lc.force_vertices, f"{where}.force_vertices")
        if lc.forces is not None:
            f = _rows(lc.forces, base, f"{where}.forces")
        elif lc.force is not None:
            f = torch.tensor(lc.force, dtype=torch.float64).expand(len(fv), 3).clone()
        else:
            f = torch.zeros(len(fv), 3, dtype=torch.float64)
        tv = _vertices(mesh, lc.target_vertices, f"{where}.target_vertices")
        t = None if lc.targets is None else _rows(lc.targets, base, f"{where}.targets")
        cases.append(LoadCase(fv, f, tv, t))
    E_true = spec.ground_truth.E
    if isinstance(E_true, str):
        E_true = _npy(base, E_true, "ground_truth.E").reshape(-1)
    mat, reg = spec.material, spec.regularization
    fields = dict(
        mesh=mesh,
        fixed=fixed,
        load_cases=tuple(cases),
        nu=mat.nu,
        E_min=mat.E_min,
        E_max=mat.E_max,
        E_ref=mat.E_ref,
        E_init=mat.E_init,
        regularization=reg.type,
        mu=reg.mu,
        r_p=reg.r_p,
        weights=reg.weights,
        E_true=None if E_true is None else torch.as_tensor(E_true, dtype=torch.float64),
        grid=grid,
        grid_cells=None if grid is None else torch.arange(mesh.n_cells),
        name=spec.name,
        length_unit=spec.mesh.unit,
    )
    # the rule needs the noise level, known once the targets are made: set it last
    late = {"mu_rule": "given", "tau": reg.tau}
    late.update({k: overrides.pop(k) for k in ("mu_rule", "noise", "tau") if k in overrides})
    fields.update(overrides)
    problem = Problem(**fields)
    tg = spec.targets
    if tg.source == "fine" or any(lc.targets is None for lc in problem.load_cases):
        if problem.E_true is None:
            raise TorchFEMError(
                "[targets] source = 'fine' needs [ground_truth] E"
                if tg.source == "fine"
                else "load cases without targets need [ground_truth] E to synthesize them"
            )
        if tg.source == "fine":
            problem = problem.with_fine_targets(tg.refine)
        else:
            problem = problem.with_synthetic_targets()
    if tg.noise > 0:
        problem = problem.with_noise(tg.noise, tg.seed)
    if reg.noise is not None:
        late.setdefault("noise", reg.noise)
    return problem.replace(**late)


def _vertices(mesh, spec, name: str) -> torch.Tensor:
    """Vertex indices from a checked list or :class:`BoxSelection`."""
    if isinstance(spec, BoxSelection):
        lo, hi = spec.box
        sel = mesh.select_nodes(box=(lo, hi))
        if len(sel) == 0:
            raise TorchFEMError(f"{name}: the box {spec.box} contains no vertices")
        return sel
    return torch.as_tensor(spec, dtype=torch.long).reshape(-1)


def _npy(base: Path, name: str, key: str) -> np.ndarray:
    path = (base / name).resolve()
    if not path.is_file():
        raise FileNotFoundError(f"{key}: no such file {str(path)!r}")
    try:
        data = np.load(path, allow_pickle=False)
        if not isinstance(data, np.ndarray):
            raise ValueError("not a single array")
        return np.asarray(data, dtype=np.float64)
    except (ValueError, OSError, EOFError, TypeError) as exc:
        raise TorchFEMError(
            f"{key}: {str(path)!r} is not a .npy array of numbers ({exc})"
        ) from None


def _rows(spec, base: Path, key: str) -> torch.Tensor:
    """(c, 3) float64 from inline rows or a .npy file."""
    arr = _npy(base, spec, key) if isinstance(spec, str) else np.asarray(spec, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise TorchFEMError(f"{key} must have 3 columns (x, y, z), got shape {arr.shape}")
    return torch.as_tensor(arr)
