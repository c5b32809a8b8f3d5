"""Writing a material-design run: the result directory (``docs/results.md``), the material map as
.vtu for ParaView, and optionally one STL per material region for multi-material printing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from torchfem.errors import TorchFEMError

from ..result import Result as DesignResult
from ..result import write_result as _write_dir
from .optimize import Result, settings_dict


def _grid_form(result: Result):
    """(density, cell_size, origin, to_grid) for the result directory: the problem's grid with
    density 1 on the mesh's cells, or for a mesh not cut from a grid a one-cell bounding box
    (the mesh itself is then in the ``nodes`` / ``cells`` arrays)."""
    p = result.problem
    if p.grid is not None and p.grid_cells is not None:
        g = p.grid
        dens = np.zeros(g.n_cells)
        idx = p.grid_cells.cpu().numpy()
        dens[idx] = 1.0

        def to_grid(values, fill=0.0):
            out = np.full(g.n_cells, fill, dtype=np.asarray(values).dtype)
            out[idx] = values
            return out.reshape(g.shape)

        return dens.reshape(g.shape), g.cell_size, g.origin, to_grid
    nodes = p.mesh.nodes.cpu().numpy()
    lo, hi = nodes.min(0), nodes.max(0)
    return np.ones((1, 1, 1)), tuple(np.maximum(hi - lo, 1e-12)), tuple(lo), None


def middle_slice(problem, field) -> np.ndarray:
    """A per-cell field (n_cells,) on the middle y-slice of the problem's grid, NaN outside the
    mesh, as (z, x) for ``imshow(..., origin="lower")``."""
    if problem.grid is None or problem.grid_cells is None:
        raise TorchFEMError("middle_slice needs a problem cut from a grid (problem.grid)")
    values = np.full(problem.grid.n_cells, np.nan)
    values[problem.grid_cells.cpu().numpy()] = np.asarray(field, dtype=float)
    g = values.reshape(problem.grid.shape)
    return g[:, g.shape[1] // 2, :].T


def design_result(result: Result) -> DesignResult:
    """The run as a :class:`designs.result.Result` (format version 1)."""
    p = result.problem
    density, cell_size, origin, to_grid = _grid_form(result)
    E = result.E.detach().cpu().numpy()
    q = result.quantization
    fields = {
        "nodes": p.mesh.nodes.cpu().numpy(),
        "cells": p.mesh.cells.cpu().numpy().astype(np.int64),
        "youngs_modulus": E,
        "region": q.labels.astype(np.int64),
        "displacement": result.u.detach().cpu().numpy(),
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
    return DesignResult(
        design="material",
        density=density,
        cell_size=cell_size,
        origin=origin,
        problem=p.to_dict(),
        settings=settings_dict(result.settings),
        summary=result.summary(),
        history=result.history,
        timings={"total_s": result.time_s},
        anchors=anchors,
        fields=fields,
        field_descriptions=desc,
        length_unit=result.problem.length_unit,
    )


def write_vtu(path, result: Result) -> Path:
    """The material map as .vtu: cell data ``E`` (Pa), ``region``, ``E_true``; point data
    ``u_<case>`` (displacements)."""
    from torchfem.io import write_mesh

    p = result.problem
    cell = {"E": result.E, "region": result.quantization.labels}
    if p.E_true is not None:
        cell["E_true"] = p.E_true
    point = {f"u_{k}": result.u[k] for k in range(len(result.u))}
    return write_mesh(path, p.mesh, point_data=point, cell_data=cell)


def region_surface(mesh, cells: np.ndarray):
    """The closed boundary of the hexahedra ``cells`` (indices) as a triangle mesh: the cell faces
    that no other selected cell shares, each quad split in two. Adjacent regions share these
    faces exactly, so the parts of a multi-material print tile without gaps or overlaps.

    Returns
    -------
    trimesh.Trimesh in the mesh's length unit.
    """
    import trimesh

    local = np.asarray(mesh.element.faces)  # outward-oriented quads, (6, 4)
    quads = mesh.cells.cpu().numpy()[cells][:, local].reshape(-1, 4)
    key = np.sort(quads, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    quads = quads[counts[inverse.reshape(-1)] == 1]
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    surf = trimesh.Trimesh(mesh.nodes.cpu().numpy(), tris, process=True)
    surf.remove_unreferenced_vertices()
    return surf


def write_region_stls(folder, result: Result) -> list[Path]:
    """One binary STL per material region, ``region_<k>.stl``, in millimetres when the problem's
    length unit is m or cm (model units otherwise), through fabrication's STL exporter."""
    from fabrication import export

    p = result.problem
    labels = result.quantization.labels
    scale = {"m": 1000.0, "cm": 10.0}.get(p.length_unit, 1.0)
    folder = Path(folder)
    out = []
    for k in range(int(labels.max()) + 1):
        surf = region_surface(p.mesh, np.flatnonzero(labels == k))
        surf.apply_scale(scale)
        out.append(folder / f"region_{k}.stl")
        export(surf, out[-1])
    return out


def write_result(path, result: Result, *, vtu: bool = True, stl: bool = False) -> Path:
    """Write the result directory for ``result``: ``result.npz`` + ``result.json`` (format 1),
    ``material.vtu`` and, with ``stl=True``, ``region_<k>.stl`` per region (mm)."""
    path = _write_dir(path, design_result(result))
    if vtu:
        write_vtu(path / "material.vtu", result)
    if stl:
        write_region_stls(path, result)
    return path
