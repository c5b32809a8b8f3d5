"""The recovered-stress error estimate (paper 004 §8) on a refinement sequence of the opener.

    .venv/bin/python benchmarks/shapeedit_error.py

For each edge length: T10 cells, the global estimate η (eq. 30) by the paper's L2 projection
times its 1.5 correction and by SPR, the largest per-cell η, and the peak vertex von Mises
stress. Writes docs/images/shapeedit_error.png (per-cell η on the surface of the finest mesh)
and benchmarks/results/shapeedit_error.json.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]


def surface_cells(mesh):
    """Boundary triangles (corner nodes) and the cell each one belongs to."""
    corners = mesh.cells[:, :4].numpy()
    local = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])  # outward, as Tetra4.faces
    faces = corners[:, local].reshape(-1, 3)
    owner = np.repeat(np.arange(len(corners)), 4)
    key = np.sort(faces, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    outer = counts[inverse.reshape(-1)] == 1
    return faces[outer], owner[outer]


def picture(path, mesh, cell_eta, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    faces, owner = surface_cells(mesh)
    v = mesh.nodes.numpy()
    values = np.maximum(cell_eta[owner], 1e-3)
    norm = LogNorm(1e-2, max(1.0, values.max()))
    fig = plt.figure(figsize=(10, 5))
    ax = fig.add_axes((0.0, 0.0, 0.82, 0.92), projection="3d")
    ax.add_collection3d(Poly3DCollection(v[faces], facecolors=plt.cm.magma(norm(values)), lw=0))
    lo, hi = v.min(0), v.max(0)
    ax.set_xlim(lo[0], hi[0]), ax.set_ylim(lo[1], hi[1]), ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(hi - lo, zoom=1.0)
    ax.set_axis_off()
    ax.view_init(elev=35, azim=-60)
    ax.set_title(title)
    fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap="magma"), ax=ax, shrink=0.7,
                 label="per-cell relative error η_e")  # fmt: skip
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def main():
    torch.set_num_threads(2)
    from designs.shapeedit import ShapeEditor, builtin
    from torchfem import Elasticity
    from torchfem.error_estimate import energy_error
    from torchfem.solution import Solution

    rows = []
    for h in (0.004, 0.003, 0.002, 0.0014):
        setup = builtin("opener", edge_length=h)
        editor = ShapeEditor(setup.model, setup.domains)
        a = editor.analyse()
        mesh = setup.model.mesh
        model = Elasticity(mesh, setup.model.material)
        sol = Solution(a.displacements[None], torch.zeros_like(a.displacements)[None], model,
                       None, None, None, None)  # fmt: skip
        proj = energy_error(sol, correction=1.5)
        spr = energy_error(sol, method="patch")
        eta = proj.cell_eta.reshape(-1).numpy()
        rows.append({
            "edge_length_mm": 1e3 * h,
            "cells": mesh.n_cells,
            "eta_projection_x1.5": float(proj.eta.reshape(-1)[0]),
            "eta_spr": float(spr.eta.reshape(-1)[0]),
            "max_cell_eta": float(eta.max()),
            "max_von_mises_mpa": a.max_von_mises / 1e6,
        })  # fmt: skip
        print(rows[-1], flush=True)
    title = f"opener, {mesh.n_cells} T10 cells: η = {100 * rows[-1]['eta_projection_x1.5']:.1f} %"
    picture(ROOT / "docs" / "images" / "shapeedit_error.png", mesh, eta, title)
    out = ROOT / "benchmarks" / "results" / "shapeedit_error.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(rows, indent=1))
    print("| edge (mm) | T10 cells | η projection ×1.5 | η SPR | max cell η | σ_vm max (MPa) |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(f"| {r['edge_length_mm']:.1f} | {r['cells']} | {100 * r['eta_projection_x1.5']:.2f} % "
              f"| {100 * r['eta_spr']:.2f} % | {100 * r['max_cell_eta']:.0f} % "
              f"| {r['max_von_mises_mpa']:.1f} |")  # fmt: skip


if __name__ == "__main__":
    main()
