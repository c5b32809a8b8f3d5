"""Reading and writing meshes through meshio (.vtu, .vtk, .msh, .inp, .mesh, … by file suffix).

Node numbering is kept as in the file (and as in the mesh on writing): node i of the file is node
i of the :class:`~torchfem.Mesh`. Tested round trips: .vtu, legacy .vtk, .msh (gmsh 4.1 and 2.2),
.inp (Abaqus) and .mesh (Medit, linear cells only) for hexahedra, tetrahedra, T10 and wedges.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
import torch

from .errors import TorchFEMError
from .mesh import Mesh

# Cell types torchfem can solve on, by space dimension (meshio names).
_VOLUME_TYPES = {
    3: ("hexahedron", "tetra", "tetra10", "wedge", "wedge15"),
    2: ("quad", "quad8", "triangle", "triangle6"),
}
_VTK_SUFFIXES = (".vtk",)  # legacy files, whose parser in meshio is the weaker
_SUFFIX_FORMATS = {".msh": "gmsh"}  # meshio would also guess ANSYS for .msh; gmsh 4.1 it is
# Formats whose writers drop cell types they do not know (with only a warning).
_FORMAT_CELL_TYPES = {
    "medit": ("triangle", "quad", "tetra", "wedge", "hexahedron"),
    "ansys": ("triangle", "quad", "tetra", "wedge", "hexahedron"),
}


def _meshio():
    import meshio
    import meshio._mesh

    # meshio 5.3's table of topological dimensions lacks wedge15, although its VTK, gmsh and
    # Abaqus readers and writers handle the cell type; without the entry every CellBlock fails.
    meshio._mesh.topological_dimension.setdefault("wedge15", 3)
    return meshio


def _read(path) -> tuple[Path, object]:
    meshio = _meshio()
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such mesh file: {path}")
    fmt = _SUFFIX_FORMATS.get(path.suffix.lower())
    error = ""
    for attempt in ([fmt] if fmt else []) + [None]:
        try:
            # meshio prints reader errors on stdout (keep it clean for --json) and calls
            # sys.exit on files no reader accepts: both are turned into one clear error here
            with contextlib.redirect_stdout(sys.stderr):
                return path, meshio.read(path, file_format=attempt)
        except (Exception, SystemExit) as exc:  # meshio raises many types for bad files
            error = error or f"cannot read mesh {path}: {type(exc).__name__}: {exc}"
    if path.suffix.lower() in _VTK_SUFFIXES:
        # VTK's own reader (through pyvista, if installed) knows what meshio's does not, e.g. the
        # vtktypeint64 arrays of legacy files written by VTK 9
        try:
            import pyvista
        except ImportError:
            raise TorchFEMError(f"{error} (installing pyvista may help)") from None
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                grid = pyvista.read(path).cast_to_unstructured_grid()
            if grid.n_cells > 0:
                return path, pyvista.to_meshio(grid)
        except Exception as exc:
            error += f"; pyvista: {type(exc).__name__}: {exc}"
    raise TorchFEMError(error)


def _volume_blocks(path: Path, m, cell_type: str | None):
    """The cell blocks to build the mesh from, and the space dimension."""
    present = {b.type for b in m.cells}
    dim = 3 if present & set(_VOLUME_TYPES[3]) else 2
    if cell_type is not None:
        if cell_type not in _VOLUME_TYPES[2] + _VOLUME_TYPES[3]:
            raise TorchFEMError(
                f"cell_type {cell_type!r} is not a solid cell type; use one of "
                f"{sorted(_VOLUME_TYPES[2] + _VOLUME_TYPES[3])}"
            )
        dim = 3 if cell_type in _VOLUME_TYPES[3] else 2
    blocks = [b for b in m.cells if b.type in _VOLUME_TYPES[dim]]
    if cell_type is not None:
        blocks = [b for b in blocks if b.type == cell_type]
    types = sorted({b.type for b in blocks})
    if not types:
        raise TorchFEMError(
            f"{path} has no {cell_type or 'volume (or 2D plane)'} cells; it has "
            f"{sorted(present) or 'no cells'} (supported: "
            f"{sorted(_VOLUME_TYPES[2] + _VOLUME_TYPES[3])})"
        )
    if len(types) > 1:
        raise TorchFEMError(
            f"{path} mixes cell types {types}; torchfem meshes have one cell type: pass "
            "cell_type= to read one of them"
        )
    points = np.asarray(m.points, dtype=np.float64)  # native byte order (legacy .vtk is big)
    if dim == 2 and points.shape[1] == 3:
        if np.ptp(points[:, 2]) > 1e-12 * max(1.0, float(np.ptp(points))):
            raise TorchFEMError(
                f"{path} has {types[0]} cells in 3D space (a surface mesh); torchfem reads "
                "volume meshes, or 2D plane meshes in the z = const plane"
            )
        points = points[:, :2]
    cells = np.concatenate([np.asarray(b.data, dtype=np.int64) for b in blocks])
    return points, cells, types[0]


def read_mesh(path, cell_type: str | None = None) -> Mesh:
    """Read the solid cells of one type from any meshio format, keeping the file's node numbers.

    Parameters
    ----------
    path : mesh file; the format comes from the suffix.
    cell_type : the meshio cell type to read when the file holds several solid types.

    Returns
    -------
    Mesh of the file's 3D cells (hexahedron, tetra, tetra10, wedge, wedge15), or of its 2D cells
    (quad, quad8, triangle, triangle6) when it has no 3D cells and lies in a z = const plane.
    Lower-dimensional cells (boundary faces, edges, vertices) are ignored.

    Raises
    ------
    FileNotFoundError : no such file.
    TorchFEMError : unreadable file, no or several solid cell types, a surface mesh, or a mesh
        that fails :meth:`Mesh.validate` — e.g. nodes used by no cell (geometry points of a .msh):
        use :func:`read_mesh_compact` to drop them knowingly.
    """
    path, m = _read(path)
    points, cells, kind = _volume_blocks(path, m, cell_type)
    return Mesh(torch.as_tensor(points), torch.as_tensor(cells), kind)


def read_mesh_compact(path, cell_type: str | None = None) -> tuple[Mesh, torch.Tensor]:
    """Like :func:`read_mesh` but drops nodes used by no cell.

    Returns
    -------
    mesh : the mesh on the used nodes, in file order.
    file_index : (n_nodes,) for each node of ``mesh``, its index in the file (the renumbering is
        explicit).
    """
    path, m = _read(path)
    points, cells, kind = _volume_blocks(path, m, cell_type)
    used = np.unique(cells)
    remap = np.full(len(points), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    mesh = Mesh(torch.as_tensor(points[used]), torch.as_tensor(remap[cells]), kind)
    return mesh, torch.as_tensor(used)


def write_mesh(
    path,
    mesh: Mesh,
    point_data: dict | None = None,
    cell_data: dict | None = None,
    file_format: str | None = None,
) -> Path:
    """Write ``mesh`` with optional per-node / per-cell fields, atomically (a temporary file in
    the same folder, then a rename).

    Parameters
    ----------
    path : output file; the format comes from the suffix (``.msh`` is gmsh 4.1).
    mesh : the mesh; its node numbering is written as is.
    point_data, cell_data : ``{name: (n_nodes, …) or (n_cells, …)}`` tensors or arrays.
    file_format : a meshio format name overriding the suffix, e.g. ``"gmsh22"`` for gmsh 2.2.

    Returns
    -------
    The path written.
    """
    meshio = _meshio()
    path = Path(path)
    if not path.parent.exists():
        raise FileNotFoundError(f"folder does not exist: {path.parent}")
    fmt = file_format or _SUFFIX_FORMATS.get(path.suffix.lower())
    if fmt is None:
        from meshio._helpers import _filetypes_from_path

        try:
            fmt = _filetypes_from_path(path)[0]
        except Exception:
            raise TorchFEMError(f"unknown mesh file suffix {path.suffix!r} of {path}") from None
    allowed = _FORMAT_CELL_TYPES.get(fmt)
    if allowed is not None and mesh.cell_type not in allowed:
        raise TorchFEMError(
            f"format {fmt!r} cannot store {mesh.cell_type!r} cells (it stores {list(allowed)}); "
            "use .vtu, .msh or .inp"
        )

    def arr(v):
        return v.detach().cpu().numpy() if isinstance(v, torch.Tensor) else np.asarray(v)

    points = arr(mesh.nodes).astype(np.float64)
    if points.shape[1] == 2 and fmt not in ("medit", "abaqus"):
        points = np.c_[points, np.zeros(len(points))]  # VTK and gmsh want 3D points
    cell_data = {k: [arr(v)] for k, v in (cell_data or {}).items()}
    if fmt.startswith("gmsh"):  # entity tags gmsh needs; without them meshio warns
        ones = np.ones(mesh.n_cells, dtype=np.int32)
        cell_data.setdefault("gmsh:physical", [ones])
        cell_data.setdefault("gmsh:geometrical", [ones])
    out = meshio.Mesh(
        points,
        [(mesh.cell_type, arr(mesh.cells).astype(np.int64))],
        point_data={k: arr(v) for k, v in (point_data or {}).items()},
        cell_data=cell_data,
    )
    fd, tmp = tempfile.mkstemp(suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        with contextlib.redirect_stdout(sys.stderr):
            meshio.write(tmp, out, file_format=fmt)
        os.replace(tmp, path)
    except (KeyError, ValueError, TypeError) as exc:
        raise TorchFEMError(f"cannot write {path} as {fmt}: {exc}") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path
