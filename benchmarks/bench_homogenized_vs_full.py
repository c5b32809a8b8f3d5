"""Homogenized against full resolution (Zhu et al. 2017, Table 1): a bar of identical periodic
cells, simulated once with the homogenized tensor C_H in every macro element and once voxel by
voxel, under stretch, bend and shear.

The bar is 8 × 2 × 2 unit cells by default (n³ voxels each, so 8n × 2n × 2n voxels at full
resolution), clamped at x = 0 (every dof of the face's nodes fixed). At the far end, x = 8:

* **stretch**: a total force F along +x spread as a uniform traction over the end face;
* **bend**: a total force F along −z, likewise (a cantilever);
* **shear**: the end face moved rigidly by δ along −z (every dof of its nodes prescribed, so
  the end cannot rotate: a guided end).

Full resolution: one H8 per voxel on a :class:`~torchfem.Grid`, void voxels as ``void_E``
(same ν), solved by the matrix-free multigrid; the end traction acts on the faces of the solid
end voxels only, with the same total force. Homogenized: :func:`torchfem.homogenization.homogenize`
of the cell with the same ``E``, ``ν``, ``void_E``, then a macro Grid of 8r × 2r × 2r H8 elements
(``refine`` = r per cell and axis) with ``Elasticity.solve(C=...)``; uniform traction on its end
face.

Measures, as the paper's Table 1 (its ratios: mean displacement difference / mean displacement
5–10 %, (E_hom − E_full) / E_hom 9–33 %):

* mean displacement: mean over the full model's solid vertices (nodes of at least one solid
  voxel) of |u_full|;
* mean displacement difference: mean over the same vertices of |u_hom − u_full|, u_hom
  interpolated trilinearly in the macro element that holds the vertex;
* elastic energies ½ uᵀ K u of both models.

    python benchmarks/bench_homogenized_vs_full.py                 # 16³ cells, 128 × 32 × 32
    python benchmarks/bench_homogenized_vs_full.py --n 8 --cell lattice:0.2 --bar 8 4 4
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from torchfem import Elasticity, Grid
from torchfem.homogenization import homogenize
from torchfem.materials import Isotropic

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_homogenization import grid_lattice  # noqa: E402

CASES = ("stretch", "bend", "shear")


@dataclass(frozen=True)
class Comparison:
    """One load case of the bar: displacements and energies of both models."""

    case: str
    mean_displacement: float  # mean |u_full| over the solid vertices
    mean_difference: float  # mean |u_hom − u_full| over the same vertices
    energy_hom: float
    energy_full: float

    @property
    def displacement_ratio(self) -> float:
        """Mean displacement difference over mean displacement (the paper: 5–10 %)."""
        return self.mean_difference / self.mean_displacement

    @property
    def energy_difference(self) -> float:
        """(E_hom − E_full) / E_hom (the paper's Table 1: 9–33 %)."""
        return (self.energy_hom - self.energy_full) / self.energy_hom


def end_face_forces(solid: np.ndarray, total) -> torch.Tensor:
    """Nodal forces (n_nodes, 3) of a uniform traction on the x-max faces of the solid voxels
    of the last layer, of resultant ``total`` (3,); ``solid`` (nx, ny, nz) bool."""
    nx, ny, nz = solid.shape
    face = solid[-1].astype(float)  # (ny, nz) loaded faces
    w = np.zeros((ny + 1, nz + 1))
    for dy in (0, 1):
        for dz in (0, 1):
            w[dy : dy + ny, dz : dz + nz] += face / 4
    w /= w.sum()
    nodes = np.zeros((nx + 1, ny + 1, nz + 1))
    nodes[-1] = w
    return torch.as_tensor(nodes.reshape(-1, 1) * np.asarray(total, dtype=float)[None, :])


def _model(shape, h, material, solid, force, delta) -> Elasticity:
    grid = Grid(shape, cell_size=h)
    L = shape[0] * h
    model = Elasticity(grid, material)
    model.fix(where=lambda x: x[:, 0] < 1e-9 * L)
    if delta is not None:
        model.fix(where=lambda x: x[:, 0] > L * (1 - 1e-9), value=[0.0, 0.0, -delta])
        return model
    model.add_force(nodes=torch.arange(grid.n_nodes), force=end_face_forces(solid, [force, 0, 0]))
    fz = end_face_forces(solid, [0, 0, -force])
    model.add_force(nodes=torch.arange(grid.n_nodes), force=fz, case=1)
    return model


def _energy(model: Elasticity, u: torch.Tensor, scale=None, C=None) -> torch.Tensor:
    """½ uᵀ K u per load case, matrix-free."""
    flat = u.reshape(len(u), -1)
    return 0.5 * (flat * model.apply_stiffness(flat, scale, C=C)).sum(1)


def _interpolate(u: torch.Tensor, shape, h, points: torch.Tensor) -> torch.Tensor:
    """Trilinear interpolation of node values u (n_cases, n_nodes, 3) of a Grid ``shape``
    with cell size ``h`` at ``points`` (p, 3): (n_cases, p, 3)."""
    U = u.reshape(len(u), *(n + 1 for n in shape), 3)
    t = points / h
    i = torch.minimum(t.floor().long(), torch.tensor(shape) - 1).clamp(min=0)
    f = t - i
    out = 0
    for c in range(8):
        o = [(c >> 2) & 1, (c >> 1) & 1, c & 1]
        wgt = torch.ones(len(points), dtype=u.dtype)
        for a in range(3):
            wgt = wgt * (f[:, a] if o[a] else 1 - f[:, a])
        out = out + wgt[None, :, None] * U[:, i[:, 0] + o[0], i[:, 1] + o[1], i[:, 2] + o[2]]
    return out


def solid_nodes(solid: np.ndarray) -> torch.Tensor:
    """Indices of the nodes of at least one solid voxel of ``solid`` (nx, ny, nz)."""
    nx, ny, nz = solid.shape
    mark = np.zeros((nx + 1, ny + 1, nz + 1), dtype=bool)
    for c in range(8):
        o = [(c >> 2) & 1, (c >> 1) & 1, c & 1]
        mark[o[0] : o[0] + nx, o[1] : o[1] + ny, o[2] : o[2] + nz] |= solid
    return torch.as_tensor(np.flatnonzero(mark.reshape(-1)))


@dataclass(frozen=True)
class BarSolution:
    """Displacements (3, n_nodes, 3) of the stretch, bend and shear cases, their energies (3,),
    the Grid and the seconds taken."""

    u: torch.Tensor
    energy: torch.Tensor
    grid: Grid
    seconds: float


def solve_bar(shape, h, material, solid, scale=None, C=None, *, force=1.0, delta=0.1, rtol=1e-8):
    """The three cases on a Grid of ``shape`` cells of size ``h``: per-cell ``scale`` of the
    material (full resolution) or per-cell Voigt ``C`` (homogenized); ``solid`` (shape) bool
    marks the voxels whose end faces carry the traction."""
    t = time.perf_counter()
    us, es = [], []
    for delta_ in (None, delta):
        model = _model(shape, h, material, solid, force, delta_)
        model.solver_options = {"rtol": rtol}
        u = model.solve(scale, C=C).u
        us.append(u)
        es.append(_energy(model, u, scale, C=C))
    return BarSolution(torch.cat(us), torch.cat(es), model.mesh, time.perf_counter() - t)


def full_resolution(cell, bar=(8, 2, 2), *, E=1.0, nu=0.3, void_E=1e-6, **kw) -> BarSolution:
    """The bar voxel by voxel: ``cell`` (n, n, n) solid fractions tiled ``bar`` times, void as
    ``void_E``; the multigrid solves it matrix-free."""
    cell = np.asarray(cell, dtype=float)
    n = cell.shape[0]
    full = np.tile(cell, bar)
    scale = torch.as_tensor(void_E / E + full.reshape(-1) * (1 - void_E / E))
    return solve_bar(full.shape, 1.0 / n, Isotropic(E, nu), full > 0.5, scale, **kw)


def homogenized(C, bar=(8, 2, 2), *, refine=2, E=1.0, nu=0.3, **kw) -> BarSolution:
    """The bar with ``C`` (6, 6) in each of its refine³ H8 per cell."""
    shape = tuple(b * refine for b in bar)
    C_h = torch.as_tensor(C, dtype=torch.float64).expand(int(np.prod(shape)), 6, 6)
    return solve_bar(shape, 1.0 / refine, Isotropic(E, nu), np.ones(shape, bool), C=C_h, **kw)


def compare_solutions(cell, full: BarSolution, hom: BarSolution) -> list[Comparison]:
    """Table 1's measures of ``hom`` against ``full`` over the solid vertices of the full bar."""
    cell = np.asarray(cell)
    reps = [s // c for s, c in zip(full.grid.shape, cell.shape, strict=True)]
    solid = np.tile(cell > 0.5, reps)
    verts = solid_nodes(solid)
    ui = _interpolate(hom.u, hom.grid.shape, hom.grid.cell_size[0], full.grid.nodes[verts])
    uf = full.u[:, verts]
    mean_u = torch.linalg.vector_norm(uf, dim=2).mean(1)
    mean_d = torch.linalg.vector_norm(ui - uf, dim=2).mean(1)
    return [
        Comparison(
            name, float(mean_u[k]), float(mean_d[k]), float(hom.energy[k]), float(full.energy[k])
        )
        for k, name in enumerate(CASES)
    ]


def compare(cell, bar=(8, 2, 2), *, refine=2, E=1.0, nu=0.3, void_E=1e-6, C=None, **kw):
    """Homogenized against full resolution for a bar of ``bar`` cells of ``cell`` (n, n, n)
    solid fractions; ``refine`` macro H8 per cell and axis. Returns
    ``{"cases": [Comparison, ...], "C": C_H, "full": ..., "hom": ...}``."""
    cell = np.asarray(cell, dtype=float)
    if C is None:
        C = homogenize(torch.as_tensor(cell), E=E, nu=nu, void_E=void_E, rtol=1e-10)
    full = full_resolution(cell, bar, E=E, nu=nu, void_E=void_E, **kw)
    hom = homogenized(C, bar, refine=refine, E=E, nu=nu, **kw)
    return {"cases": compare_solutions(cell, full, hom), "C": C, "full": full, "hom": hom}


def print_table(title: str, cases: list[Comparison]) -> None:
    print(f"\n{title}\n")
    print(
        "| case | mean displacement | mean difference | difference / displacement | "
        "E_hom | E_full | (E_hom − E_full) / E_hom |"
    )
    print("|---|---|---|---|---|---|---|")
    for c in cases:
        print(
            f"| {c.case} | {c.mean_displacement:.4e} | {c.mean_difference:.4e} | "
            f"{100 * c.displacement_ratio:.1f} % | {c.energy_hom:.4e} | {c.energy_full:.4e} | "
            f"{100 * c.energy_difference:.1f} % |"
        )


CELLS = {
    "lattice": "grid lattice: three orthogonal struts of radius r through the cell centre",
    "sphere": "solid cube with a centred spherical void of radius r",
}


def make_cell(kind: str, n: int, radius: float) -> np.ndarray:
    if kind == "lattice":
        return grid_lattice(n, radius)
    c = (np.arange(n) + 0.5) / n - 0.5
    X, Y, Z = np.meshgrid(c, c, c, indexing="ij")
    return (X**2 + Y**2 + Z**2 >= radius**2).astype(float)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=16, help="voxels per cell and axis")
    ap.add_argument(
        "--cell",
        nargs="+",
        default=["lattice:0.2", "sphere:0.45"],
        help="KIND:RADIUS cells (lattice, sphere)",
    )
    ap.add_argument("--refine", type=int, nargs="+", default=[1, 2], help="macro H8 per cell")
    ap.add_argument("--bar", type=int, nargs=3, default=(8, 2, 2), help="cells per axis")
    args = ap.parse_args()
    print(f"torch threads: {torch.get_num_threads()}")
    for spec in args.cell:
        kind, radius = spec.split(":")
        cell = make_cell(kind, args.n, float(radius))
        C = homogenize(torch.as_tensor(cell), void_E=1e-6, rtol=1e-10)
        print(
            f"\n## {CELLS[kind]}, r = {radius}, {args.n}³ voxels, density "
            f"{100 * cell.mean():.1f} %\nC11 {float(C[0, 0]):.4f}, C12 {float(C[0, 1]):.4f}, "
            f"C44 {float(C[3, 3]):.4f} (E = 1, ν = 0.3, void E = 1e-6)"
        )
        bar = tuple(args.bar)
        full = full_resolution(cell, bar)
        print(f"full resolution {full.grid.shape}: {full.seconds:.1f} s")
        for r in args.refine:
            hom = homogenized(C, bar, refine=r)
            print_table(
                f"homogenized: {r}³ H8 per cell ({hom.seconds:.1f} s)",
                compare_solutions(cell, full, hom),
            )


if __name__ == "__main__":
    main()
