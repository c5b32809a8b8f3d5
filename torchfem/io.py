"""Reading and writing meshes through meshio (.vtu, .msh, .inp, .mesh, … by file suffix)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import torch

from .errors import TorchFEMError
from .mesh import Mesh


def read_mesh(path, cell_type: str | None = None) -> Mesh:
    """Read the volume cells of one type from any meshio format.

    Lower-dimensional cells (boundary faces, edges, vertices) are ignored. With several volume
    cell types in the file, name the one to use with ``cell_type``. Unused nodes (e.g. geometry
    points of a .msh) are an error; call ``read_mesh(...).without_unused_nodes()`` knowingly via
    :func:`read_mesh_compact`.
    """
    import meshio

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such mesh file: {path}")
    try:
        m = meshio.read(path)
    except Exception as exc:  # meshio raises many types for unreadable files
        raise TorchFEMError(f"cannot read mesh {path}: {exc}") from None
    dim = 3 if (m.points.shape[1] == 3 and np.ptp(m.points[:, 2]) > 0) else 2
    volume = {
        "quad": 2,
        "triangle": 2,
        "hexahedron": 3,
        "tetra": 3,
        "tetra10": 3,
        "wedge": 3,
        "wedge15": 3,
        "hexahedron20": 3,
        "quad8": 2,
        "triangle6": 2,
    }
    blocks = [b for b in m.cells if volume.get(b.type) == dim]
    if cell_type is not None:
        blocks = [b for b in blocks if b.type == cell_type]
    types = sorted({b.type for b in blocks})
    if not types:
        raise TorchFEMError(f"{path} has no {cell_type or f'{dim}D volume'} cells")
    if len(types) > 1:
        raise TorchFEMError(f"{path} mixes cell types {types}; pass cell_type=")
    cells = np.concatenate([b.data for b in blocks])
    nodes = m.points[:, :dim]
    return Mesh(torch.as_tensor(nodes, dtype=torch.float64), torch.as_tensor(cells), types[0])


def read_mesh_compact(path, cell_type: str | None = None) -> tuple[Mesh, torch.Tensor]:
    """Like :func:`read_mesh` but drops unused nodes; returns the mesh and, for each new node,
    its index in the file (the renumbering is explicit)."""
    import meshio

    m = meshio.read(path)
    dim = 3 if (m.points.shape[1] == 3 and np.ptp(m.points[:, 2]) > 0) else 2
    block = [b for b in m.cells if cell_type is None or b.type == cell_type][-1]
    used = np.unique(block.data)
    remap = -np.ones(len(m.points), dtype=np.int64)
    remap[used] = np.arange(len(used))
    mesh = Mesh(
        torch.as_tensor(m.points[used, :dim], dtype=torch.float64),
        torch.as_tensor(remap[block.data]),
        block.type,
    )
    return mesh, torch.as_tensor(used)


def write_mesh(
    path, mesh: Mesh, point_data: dict | None = None, cell_data: dict | None = None
) -> Path:
    """Write ``mesh`` with optional per-node / per-cell fields (tensors or arrays), atomically
    (a temporary file in the same folder, then a rename). Format from the suffix."""
    import meshio

    path = Path(path)
    if not path.parent.exists():
        raise FileNotFoundError(f"folder does not exist: {path.parent}")

    def arr(v):
        return v.detach().cpu().numpy() if isinstance(v, torch.Tensor) else np.asarray(v)

    out = meshio.Mesh(
        arr(mesh.nodes),
        [(mesh.cell_type, arr(mesh.cells))],
        point_data={k: arr(v) for k, v in (point_data or {}).items()},
        cell_data={k: [arr(v)] for k, v in (cell_data or {}).items()},
    )
    fd, tmp = tempfile.mkstemp(suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        meshio.write(tmp, out)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path
