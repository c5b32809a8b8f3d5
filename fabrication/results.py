"""Reading result directories (format version 1, see ``docs/results.md``).

The writer lives in ``designs``; this reader only knows the documented format, so either side can
change alone as long as both follow the page.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from torchfem.errors import TorchFEMError

FORMAT_VERSIONS = (1,)
MASKS = ("anchors", "passive_solid", "passive_void")


@dataclass(frozen=True)
class ResultData:
    """The arrays and metadata of one result directory.

    Attributes
    ----------
    path : the result directory.
    density : ``grid_shape`` float64 in [0, 1], indexed ``[ix, iy(, iz)]``.
    cell_size : (dim,) cell edge lengths in ``length_unit``.
    origin : (dim,) coordinates of the grid's first node.
    anchors : ``grid_shape`` bool, cells a fabricated piece must keep (all False if absent).
    passive_solid, passive_void : ``grid_shape`` bool or None.
    nodes, cells : optional unstructured mesh, (n, dim) float64 and (m, k) int64.
    metadata : the parsed ``result.json``.
    arrays : every array of ``result.npz`` by key (design-specific fields included).
    """

    path: Path
    density: np.ndarray
    cell_size: np.ndarray
    origin: np.ndarray
    anchors: np.ndarray
    passive_solid: np.ndarray | None
    passive_void: np.ndarray | None
    nodes: np.ndarray | None
    cells: np.ndarray | None
    metadata: dict
    arrays: dict = field(repr=False)

    @property
    def grid_shape(self) -> tuple[int, ...]:
        return tuple(self.density.shape)

    @property
    def dim(self) -> int:
        return self.density.ndim

    @property
    def length_unit(self) -> str:
        return str(self.metadata.get("length_unit", "model"))

    @property
    def design(self) -> str:
        return str(self.metadata.get("design", "unknown"))


def read_result(path) -> ResultData:
    """Read and validate a result directory.

    Parameters
    ----------
    path : a directory holding ``result.json`` and ``result.npz``.

    Returns
    -------
    ResultData

    Raises
    ------
    TorchFEMError
        For a missing directory or file, unreadable JSON or npz, an unknown ``format_version``, or
        arrays whose shapes or values disagree with the format.
    """
    path = Path(path)
    if not path.is_dir():
        raise TorchFEMError(f"result directory {str(path)!r} does not exist")
    jpath, npath = path / "result.json", path / "result.npz"
    for p in (jpath, npath):
        if not p.is_file():
            raise TorchFEMError(f"{str(path)!r} is not a result directory: {p.name} is missing")
    meta = _metadata(jpath)
    arrays = _arrays(npath)
    density = _numbers(arrays, "density", np.float64, npath)
    grid_shape = tuple(int(n) for n in _numbers(arrays, "grid_shape", np.int64, npath).ravel())
    dim = len(grid_shape)
    if dim not in (2, 3) or density.shape != grid_shape or min(grid_shape) < 1:
        raise TorchFEMError(
            f"corrupt {str(npath)!r}: density has shape {density.shape}, grid_shape is {grid_shape}"
        )
    if not np.all(np.isfinite(density)) or density.min() < 0 or density.max() > 1:
        raise TorchFEMError(f"corrupt {str(npath)!r}: density must be finite and in [0, 1]")
    cell_size = _vector(arrays, "cell_size", dim, npath)
    origin = _vector(arrays, "origin", dim, npath)
    if np.any(cell_size <= 0):
        raise TorchFEMError(f"corrupt {str(npath)!r}: cell_size must be positive, got {cell_size}")
    masks = {key: _mask(arrays, key, grid_shape, npath) for key in MASKS}
    nodes = None if "nodes" not in arrays else _numbers(arrays, "nodes", np.float64, npath)
    cells = None if "cells" not in arrays else _numbers(arrays, "cells", np.int64, npath)
    if (nodes is None) != (cells is None):
        raise TorchFEMError(f"corrupt {str(npath)!r}: nodes and cells must come together")
    return ResultData(
        path=path,
        density=density,
        cell_size=cell_size,
        origin=origin,
        anchors=masks["anchors"] if masks["anchors"] is not None else np.zeros(grid_shape, bool),
        passive_solid=masks["passive_solid"],
        passive_void=masks["passive_void"],
        nodes=nodes,
        cells=cells,
        metadata=meta,
        arrays=arrays,
    )


def _metadata(jpath: Path) -> dict:
    """``result.json`` as a dict, checked for its ``format_version``."""
    try:
        meta = json.loads(jpath.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise TorchFEMError(f"corrupt {str(jpath)!r}: {exc}") from None
    if not isinstance(meta, dict):
        raise TorchFEMError(f"corrupt {str(jpath)!r}: expected a JSON object")
    version = meta.get("format_version")
    if isinstance(version, bool) or version not in FORMAT_VERSIONS:  # True == 1 in Python
        raise TorchFEMError(
            f"{str(jpath)!r} has format_version {version!r}; this reader knows {FORMAT_VERSIONS}"
        )
    return meta


def _arrays(npath: Path) -> dict:
    """Every array of ``result.npz`` (no pickles), the required ones checked for presence."""
    try:
        with np.load(npath, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise TorchFEMError(f"corrupt {str(npath)!r}: {exc}") from None
    for key in ("density", "grid_shape", "cell_size", "origin"):
        if key not in arrays:
            raise TorchFEMError(f"corrupt {str(npath)!r}: required array {key!r} is missing")
    return arrays


def _mask(arrays, key, grid_shape, npath) -> np.ndarray | None:
    """The optional per-cell bool mask ``key``, or None when the result has none."""
    if key not in arrays:
        return None
    m = _numbers(arrays, key, np.int64, npath)
    if m.shape != grid_shape:
        raise TorchFEMError(
            f"corrupt {str(npath)!r}: {key} has shape {m.shape}, expected {grid_shape}"
        )
    return m.astype(bool)


def _numbers(arrays, key, dtype, npath) -> np.ndarray:
    """``arrays[key]`` as a ``dtype`` array, or the error naming the array that is not numbers."""
    value = np.asarray(arrays[key])
    whole = value.dtype.kind != "f" or bool(np.all(np.isfinite(value) & (value == np.round(value))))
    if value.dtype.kind not in "biuf" or (dtype == np.int64 and not whole):
        raise TorchFEMError(
            f"corrupt {str(npath)!r}: {key} must be {np.dtype(dtype).name} numbers, got "
            f"{value.dtype}"
        )
    return value.astype(dtype)


def _vector(arrays, key, dim, npath) -> np.ndarray:
    v = _numbers(arrays, key, np.float64, npath).ravel()
    if v.shape != (dim,) or not np.all(np.isfinite(v)):
        raise TorchFEMError(f"corrupt {str(npath)!r}: {key} must be {dim} finite numbers, got {v}")
    return v
