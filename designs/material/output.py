"""The files of a material-design run beside result.npz/json: the material map as .vtu for
ParaView and one STL per material region for multi-material printing; and the grid views of a
per-cell field."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from torchfem.errors import TorchFEMError


def grid_form(problem):
    """(density, cell_size, origin, to_grid) for the result directory: the problem's grid with
    density 1 on the mesh's cells, or for a mesh not cut from a grid a one-cell bounding box
    (the mesh itself is then in the ``nodes`` / ``cells`` arrays) and ``to_grid`` None."""
    p = problem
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


def write_vtu(path, result) -> Path:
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


#: STL files are in millimetres for meshes in these units (printers read mm).
TO_MM = {"m": 1000.0, "cm": 10.0, "mm": 1.0}


def write_region_stl(path, result, region: int) -> Path:
    """Region ``region``'s closed surface as a binary STL at ``path``, in millimetres when the
    problem's length unit is m, cm or mm (model units otherwise), through fabrication's STL
    exporter."""
    from fabrication import export

    p = result.problem
    labels = result.quantization.labels
    surf = region_surface(p.mesh, np.flatnonzero(labels == region))
    surf.apply_scale(TO_MM.get(p.length_unit, 1.0))
    export(surf, path)
    return Path(path)
