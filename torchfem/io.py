"""Files: atomic writes, and meshes read and written through meshio (.vtu, .vtk, .msh, .inp, …).

Every file this package and the ones above it (``fabrication``, ``designs``) write goes through
:func:`atomic_path` / :func:`write_atomic`: a temporary file in the target's folder, renamed onto
the target once complete, so a reader sees the old file or the whole new one, never half of it.

Node numbering is kept as in the file (and as in the mesh on writing): node i of the file is node
i of the :class:`~torchfem.Mesh`. Tested round trips: .vtu, legacy .vtk, .msh (gmsh 4.1 and 2.2),
.inp (Abaqus) and .mesh (Medit, linear cells only) for hexahedra, tetrahedra, T10 and wedges.

meshio is used through its public API only. meshio 5.3 cannot build a block of ``wedge15``
cells (its table of cell dimensions lacks the type: nschloe/meshio#1505), so neither its readers
nor its VTU writer handle them; those cells go through VTK's own reader and writer (pyvista), in
.vtu and .vtk files, and other formats refuse them with that reason.
"""

from __future__ import annotations

import contextlib
import functools
import os
import tempfile
import warnings
from pathlib import Path

import numpy as np
import torch

from .errors import TorchFEMError
from .mesh import Mesh

__all__ = [
    "atomic_path",
    "atomic_paths",
    "check_writable",
    "read_mesh",
    "read_mesh_compact",
    "write_atomic",
    "write_mesh",
]

# Cell types torchfem can solve on, by space dimension (meshio names).
_VOLUME_TYPES = {
    3: ("hexahedron", "tetra", "tetra10", "wedge", "wedge15"),
    2: ("quad", "quad8", "triangle", "triangle6"),
}
_VTK_SUFFIXES = (".vtu", ".vtk")  # VTK's own reader knows these (pyvista)
_SUFFIX_FORMATS = {".msh": ("gmsh", "ansys")}  # meshio lists ANSYS first for .msh; gmsh it is
# Formats whose writers drop cell types they do not know (with only a warning).
_FORMAT_CELL_TYPES = {
    "medit": ("triangle", "quad", "tetra", "wedge", "hexahedron"),
    "ansys": ("triangle", "quad", "tetra", "wedge", "hexahedron"),
}
# VTK cell type ids (vtkCellType.h) of the cell types above. Wedges: VTK's node order has the
# bottom triangle (0, 1, 2) facing away from the top, gmsh's, meshio's and ours toward it; the
# orders below swap corners 1 and 2 (and 4 and 5, and the mid-edge nodes with them). Each is its
# own inverse. (meshio swaps for linear wedges only, so its wedge15 VTK files come out inverted.)
_VTK_IDS = {
    "hexahedron": 12,
    "tetra": 10,
    "tetra10": 24,
    "wedge": 13,
    "wedge15": 26,
    "quad": 9,
    "quad8": 23,
    "triangle": 5,
    "triangle6": 22,
}
_VTK_NAMES = {v: k for k, v in _VTK_IDS.items()}
_VTK_ORDER = {
    "wedge": np.array([0, 2, 1, 3, 5, 4]),
    "wedge15": np.array([0, 2, 1, 3, 5, 4, 8, 7, 6, 11, 10, 9, 12, 14, 13]),
}


# --- atomic writes ---------------------------------------------------------------------------


def check_writable(path) -> Path:
    """Return ``path`` as a :class:`Path` after checking that a file can be written there.

    Raises
    ------
    TorchFEMError
        When the folder is missing, is not a folder, is not writable (read-only mount, immutable
        folder, permissions), or ``path`` is a folder.
    """
    path = Path(path)
    parent = path.parent
    if path.is_dir():
        raise TorchFEMError(f"cannot write {str(path)!r}: it is a directory")
    if parent.exists() and not parent.is_dir():
        raise TorchFEMError(f"cannot write {str(path)!r}: {str(parent)!r} is not a folder")
    if not parent.is_dir():
        raise TorchFEMError(f"cannot write {str(path)!r}: folder {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK):
        raise TorchFEMError(f"cannot write {str(path)!r}: folder {str(parent)!r} is not writable")
    return path


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path`` (same suffix); rename it onto ``path`` on success.

    For libraries that only write to a file name (meshio, cadquery, ezdxf, VTK): they write the
    temporary name, and the rename is atomic on POSIX. On any exception the temporary file is
    removed and ``path`` is left as it was. The file gets the permissions a plain ``open()``
    would give it (``0o666`` less the umask), not ``mkstemp``'s private ``0o600``.

    Raises
    ------
    TorchFEMError
        When the folder cannot take a new file (see :func:`check_writable`).
    """
    with atomic_paths([path]) as (tmp,):
        yield tmp


@contextlib.contextmanager
def atomic_paths(paths):
    """:func:`atomic_path` for several files at once: all are written, or none.

    Yields one temporary path per target (same folder, same suffix). Only when the block ends
    without an exception are they renamed onto the targets; on any exception every temporary
    file is removed and no target changes. Every folder is checked before the block starts.
    """
    targets = [check_writable(p) for p in paths]
    tmps: list[str] = []
    try:
        for path in targets:
            try:
                fd, tmp = tempfile.mkstemp(
                    prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent
                )
            except OSError as exc:  # what os.access cannot foresee: quotas, full disks, ACLs
                raise TorchFEMError(f"cannot write {str(path)!r}: {exc.strerror}") from None
            os.close(fd)
            tmps.append(tmp)
        yield [Path(t) for t in tmps]
        mode = 0o666 & ~_umask()
        for tmp, path in zip(tmps, targets, strict=True):
            os.chmod(tmp, mode)
            os.replace(tmp, path)
    except BaseException:
        for tmp in tmps:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
        raise


def write_atomic(path, data: bytes | str) -> Path:
    """Write ``data`` (bytes, or text as UTF-8) to ``path`` atomically; return the path.

    >>> import tempfile, pathlib
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> write_atomic(folder / "a.txt", "hello").read_text()
    'hello'
    """
    if isinstance(data, str):
        data = data.encode("utf-8")
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# --- reading ---------------------------------------------------------------------------------


def _formats(path: Path) -> tuple[str, ...]:
    """meshio format names for ``path``'s suffix (compound suffixes such as .vol.gz included)."""
    import meshio

    suffixes = [s.lower() for s in path.suffixes]
    if suffixes and suffixes[-1] in _SUFFIX_FORMATS:
        return _SUFFIX_FORMATS[suffixes[-1]]
    for i in range(len(suffixes)):
        found = meshio.extension_to_filetypes.get("".join(suffixes[i:]))
        if found:
            return tuple(found)
    return ()


@functools.cache
def _meshio_knows(cell_type: str) -> bool:
    """Whether this meshio can hold ``cell_type`` cells at all (see the module docstring)."""
    import meshio

    try:
        meshio.CellBlock(cell_type, np.zeros((0, 1), dtype=np.int64))
    except KeyError:
        return False
    return True


def _meshio_read(path: Path, fmt: str):
    """(points, [(cell type, (n, k) array)]) through the reader of meshio format ``fmt``.

    The format's own reader raises on a bad file; ``meshio.read`` would print on stdout and call
    ``sys.exit`` instead.
    """
    import meshio

    module = getattr(meshio, fmt.split("-")[0], None)
    if not hasattr(module, "read"):
        raise TorchFEMError(f"meshio has no reader for {fmt!r}")
    m = module.read(str(path))
    return np.asarray(m.points), [(b.type, np.asarray(b.data)) for b in m.cells]


def _vtk_read(path: Path):
    """(points, [(cell type, (n, k) array)]) through VTK's reader (pyvista)."""
    import pyvista

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # VTK's warnings on odd files; the checks below decide
        grid = pyvista.read(path).cast_to_unstructured_grid()
    blocks = []
    for vtk_id, data in grid.cells_dict.items():
        name = _VTK_NAMES.get(int(vtk_id), f"VTK cell type {int(vtk_id)}")
        data = np.asarray(data, dtype=np.int64)
        blocks.append((name, data[:, _VTK_ORDER[name]] if name in _VTK_ORDER else data))
    return np.asarray(grid.points), blocks


def _describe(exc: Exception) -> str:
    import meshio

    if isinstance(exc, KeyError) and exc.args and str(exc.args[0]) in _VTK_IDS:
        return (
            f"meshio {meshio.__version__} cannot hold {exc.args[0]} cells (nschloe/meshio#1505); "
            "store them as .vtu or .vtk, which are read through VTK"
        )
    return f"{type(exc).__name__}: {exc}"


def _read(path) -> tuple[Path, np.ndarray, list]:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such mesh file: {path}")
    formats = _formats(path)
    if not formats:
        raise TorchFEMError(f"cannot read mesh {path}: unknown mesh file suffix {path.suffix!r}")
    errors = []
    for fmt in formats:
        try:
            return (path, *_meshio_read(path, fmt))
        except Exception as exc:  # meshio's readers raise many types for bad files
            errors.append(_describe(exc))
    error = f"cannot read mesh {path}: {errors[0]}"
    if path.suffix.lower() in _VTK_SUFFIXES:
        # VTK knows what meshio does not: wedge15 cells, the vtktypeint64 arrays of VTK 9 files
        try:
            import pyvista  # noqa: F401
        except ImportError:
            raise TorchFEMError(f"{error} (installing pyvista may help)") from None
        try:
            points, blocks = _vtk_read(path)
            if blocks:
                return path, points, blocks
        except Exception as exc:  # VTK's readers raise many types for bad files
            error += f"; VTK: {type(exc).__name__}: {exc}"
    raise TorchFEMError(error)


def _volume_blocks(path: Path, points, blocks, cell_type: str | None):
    """The points and cells of the mesh to build, and its cell type."""
    present = {kind for kind, _ in blocks}
    dim = 3 if present & set(_VOLUME_TYPES[3]) else 2
    solid = _VOLUME_TYPES[2] + _VOLUME_TYPES[3]
    if cell_type is not None:
        if cell_type not in solid:
            raise TorchFEMError(
                f"cell_type {cell_type!r} is not a solid cell type; use one of {sorted(solid)}"
            )
        dim = 3 if cell_type in _VOLUME_TYPES[3] else 2
    chosen = [(k, d) for k, d in blocks if k in _VOLUME_TYPES[dim]]
    if cell_type is not None:
        chosen = [(k, d) for k, d in chosen if k == cell_type]
    types = sorted({k for k, _ in chosen})
    if not types:
        raise TorchFEMError(
            f"{path} has no {cell_type or 'volume (or 2D plane)'} cells; it has "
            f"{sorted(present) or 'no cells'} (supported: {sorted(solid)})"
        )
    if len(types) > 1:
        raise TorchFEMError(
            f"{path} mixes cell types {types}; torchfem meshes have one cell type: pass "
            "cell_type= to read one of them"
        )
    points = np.asarray(points, dtype=np.float64)  # native byte order (legacy .vtk is big)
    if dim == 2 and points.shape[1] == 3:
        if np.ptp(points[:, 2]) > 1e-12 * max(1.0, float(np.ptp(points))):
            raise TorchFEMError(
                f"{path} has {types[0]} cells in 3D space (a surface mesh); torchfem reads "
                "volume meshes, or 2D plane meshes in the z = const plane"
            )
        points = points[:, :2]
    cells = np.concatenate([np.asarray(d, dtype=np.int64) for _, d in chosen])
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
    path, points, blocks = _read(path)
    points, cells, kind = _volume_blocks(path, points, blocks, cell_type)
    return Mesh(torch.as_tensor(points), torch.as_tensor(cells), kind)


def read_mesh_compact(path, cell_type: str | None = None) -> tuple[Mesh, torch.Tensor]:
    """Like :func:`read_mesh` but drops nodes used by no cell.

    Returns
    -------
    mesh : the mesh on the used nodes, in file order.
    file_index : (n_nodes,) for each node of ``mesh``, its index in the file (the renumbering is
        explicit).
    """
    path, points, blocks = _read(path)
    points, cells, kind = _volume_blocks(path, points, blocks, cell_type)
    used = np.unique(cells)
    remap = np.full(len(points), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    mesh = Mesh(torch.as_tensor(points[used]), torch.as_tensor(remap[cells]), kind)
    return mesh, torch.as_tensor(used)


# --- writing ---------------------------------------------------------------------------------


def _array(v) -> np.ndarray:
    return v.detach().cpu().numpy() if isinstance(v, torch.Tensor) else np.asarray(v)


def _meshio_write(tmp: Path, fmt: str, points, cell_type, cells, point_data, cell_data) -> None:
    import meshio

    cell_data = {k: [v] for k, v in cell_data.items()}
    if fmt.startswith("gmsh"):  # entity tags gmsh needs; without them meshio warns
        ones = np.ones(len(cells), dtype=np.int32)
        cell_data.setdefault("gmsh:physical", [ones])
        cell_data.setdefault("gmsh:geometrical", [ones])
    out = meshio.Mesh(points, [(cell_type, cells)], point_data=point_data, cell_data=cell_data)
    meshio.write(tmp, out, file_format=fmt)


def _vtk_write(tmp: Path, points, cell_type, cells, point_data, cell_data) -> None:
    import pyvista

    vtk_cells = cells[:, _VTK_ORDER[cell_type]] if cell_type in _VTK_ORDER else cells
    layout = np.hstack([np.full((len(cells), 1), cells.shape[1]), vtk_cells]).ravel()
    types = np.full(len(cells), _VTK_IDS[cell_type], dtype=np.uint8)
    grid = pyvista.UnstructuredGrid(layout, types, points)
    for target, data in ((grid.point_data, point_data), (grid.cell_data, cell_data)):
        for key, value in data.items():
            target[key] = value.reshape(len(value), -1) if value.ndim > 2 else value
    grid.save(tmp, binary=True)


def write_mesh(
    path,
    mesh: Mesh,
    point_data: dict | None = None,
    cell_data: dict | None = None,
    file_format: str | None = None,
) -> Path:
    """Write ``mesh`` with optional per-node / per-cell fields, atomically.

    Parameters
    ----------
    path : output file; the format comes from the suffix (``.msh`` is gmsh 4.1).
    mesh : the mesh; its node numbering is written as is.
    point_data, cell_data : ``{name: (n_nodes, …) or (n_cells, …)}`` tensors or arrays.
    file_format : a meshio format name overriding the suffix, e.g. ``"gmsh22"`` for gmsh 2.2.

    Returns
    -------
    The path written.

    Raises
    ------
    TorchFEMError : an unwritable path, an unknown suffix, or a format that cannot store the
        mesh's cell type.
    """
    import meshio

    path = check_writable(path)
    fmt = file_format or next(iter(_formats(path)), None)
    if fmt is None:
        raise TorchFEMError(f"unknown mesh file suffix {path.suffix!r} of {path}")
    kind = mesh.cell_type
    allowed = _FORMAT_CELL_TYPES.get(fmt)
    if allowed is not None and kind not in allowed:
        raise TorchFEMError(
            f"format {fmt!r} cannot store {kind!r} cells (it stores {list(allowed)}); "
            "use .vtu, .msh or .inp"
        )
    through_vtk = not _meshio_knows(kind)
    if through_vtk and (fmt not in ("vtu", "vtk") or path.suffix.lower() != f".{fmt}"):
        raise TorchFEMError(
            f"format {fmt!r} cannot store {kind!r} cells: meshio {meshio.__version__} cannot "
            "hold them (nschloe/meshio#1505); use .vtu or .vtk, which are written through VTK"
        )
    points = _array(mesh.nodes).astype(np.float64)
    if points.shape[1] == 2 and fmt not in ("medit", "abaqus"):
        points = np.c_[points, np.zeros(len(points))]  # VTK and gmsh want 3D points
    cells = _array(mesh.cells).astype(np.int64)
    point_data = {k: _array(v) for k, v in (point_data or {}).items()}
    cell_data = {k: _array(v) for k, v in (cell_data or {}).items()}
    try:
        with atomic_path(path) as tmp:
            if through_vtk:
                _vtk_write(tmp, points, kind, cells, point_data, cell_data)
            else:
                _meshio_write(tmp, fmt, points, kind, cells, point_data, cell_data)
    except (meshio.WriteError, KeyError, ValueError, TypeError) as exc:
        if isinstance(exc, TorchFEMError):
            raise
        raise TorchFEMError(f"cannot write {path} as {fmt}: {exc}") from None
    return path
