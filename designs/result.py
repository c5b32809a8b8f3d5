"""Result directories (format version 1, ``docs/results.md``): the one way a design run is
written.

Every design's result has ``to_result()``, the directory's record (a :class:`Result`), and
``outputs()``, the files beside it; :func:`save` writes both, ``result.npz`` and ``result.json``
atomically (temporary file in the same folder, then rename). A run with ``out`` ends with
:func:`finish`, which saves and sets the result's ``path`` and ``files``.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import platform
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from torchfem.io import write_atomic

FORMAT_VERSION = 1

__all__ = [
    "FORMAT_VERSION",
    "Result",
    "finish",
    "json_safe",
    "output_dir",
    "save",
    "versions",
    "write_atomic",
    "write_result",
]


def versions() -> dict:
    """Versions of the packages that produced a result."""
    import torch

    import torchfem

    return {
        "torchfem": torchfem.__version__,
        "torch": torch.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


@dataclass(frozen=True)
class Result:
    """What a design run produced.

    Attributes
    ----------
    design : the design method, e.g. ``"compliance"``.
    density : ``grid_shape`` float64 in [0, 1], indexed ``[ix, iy(, iz)]``.
    cell_size, origin : (dim,) cell edge lengths and first node coordinates (model units).
    problem : the problem as a dict (the keys of its TOML file).
    settings : optimizer and solver settings.
    summary : final scalars (``compliance``, ``volume_fraction``, ``iterations`` …).
    history : per-iteration lists (``objective``, ``volume_fraction``, ``change`` …).
    timings : seconds (``total_s`` and splits).
    seed : random seed or None.
    anchors : ``grid_shape`` bool, cells touching a support or a load.
    passive_solid, passive_void : ``grid_shape`` bool or None.
    fields : extra arrays by key, described in ``field_descriptions``.
    length_unit : unit of ``cell_size`` (``"model"`` when dimensionless).
    path : the directory it was written to, if any.
    """

    design: str
    density: np.ndarray
    cell_size: tuple
    origin: tuple
    problem: dict
    settings: dict
    summary: dict
    history: dict
    timings: dict
    seed: int | None = None
    anchors: np.ndarray | None = None
    passive_solid: np.ndarray | None = None
    passive_void: np.ndarray | None = None
    fields: dict = field(default_factory=dict)
    field_descriptions: dict = field(default_factory=dict)
    length_unit: str = "model"
    path: Path | None = None

    @property
    def grid_shape(self) -> tuple[int, ...]:
        return tuple(self.density.shape)


def json_safe(value):
    """JSON-safe copy: numpy/torch scalars and arrays to lists, paths to strings, non-finite
    floats to None (JSON has no NaN)."""
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_result(path, result: Result) -> Path:
    """Write ``result`` as a result directory (``result.npz`` + ``result.json``, version 1)."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    density = np.clip(np.asarray(result.density, dtype=np.float64), 0.0, 1.0)
    shape = density.shape
    dim = len(shape)
    arrays = {
        "density": density,
        "grid_shape": np.asarray(shape, dtype=np.int64),
        "cell_size": np.broadcast_to(np.asarray(result.cell_size, dtype=np.float64), (dim,)),
        "origin": np.broadcast_to(np.asarray(result.origin, dtype=np.float64), (dim,)),
        "anchors": (
            np.zeros(shape, bool) if result.anchors is None else np.asarray(result.anchors, bool)
        ),
    }
    descriptions = {
        "density": "design density per cell in [0, 1], indexed [ix, iy(, iz)]",
        "grid_shape": "cells per axis",
        "cell_size": "cell edge lengths",
        "origin": "coordinates of the first node",
        "anchors": "cells touching a support or a load",
    }
    for key, desc in (("passive_solid", "cells fixed solid"), ("passive_void", "cells fixed void")):
        value = getattr(result, key)
        if value is not None:
            arrays[key] = np.asarray(value, bool)
            descriptions[key] = desc
    for key, value in result.fields.items():
        arrays[key] = np.asarray(value)
        descriptions[key] = result.field_descriptions.get(key, key)
    for key in ("anchors", "passive_solid", "passive_void"):
        if key in arrays and arrays[key].shape != shape:
            raise ValueError(f"{key} has shape {arrays[key].shape}, density has {shape}")
    buf = io.BytesIO()
    np.savez(buf, **{k: np.ascontiguousarray(v) for k, v in arrays.items()})
    meta = {
        "format_version": FORMAT_VERSION,
        "design": result.design,
        "problem": result.problem,
        "settings": result.settings,
        "summary": result.summary,
        "history": result.history,
        "timings": result.timings,
        "versions": versions(),
        "seed": result.seed,
        "fields": descriptions,
        "length_unit": result.length_unit,
    }
    text = json.dumps(json_safe(meta), indent=2, allow_nan=False)
    # npz first: a reader that finds result.json always finds the arrays it describes
    write_atomic(path / "result.npz", buf.getvalue())
    write_atomic(path / "result.json", text.encode("utf-8"))
    return path


def output_dir(out) -> Path | None:
    """``out`` as a directory that exists (created if needed), or None for None; a clear error
    when the path is a file."""
    if out is None:
        return None
    out = Path(out)
    if out.exists() and not out.is_dir():
        from torchfem.errors import TorchFEMError

        raise TorchFEMError(f"output path {str(out)!r} exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    return out


def save(result, out) -> dict[str, Path]:
    """Write a design's result directory: ``result.npz`` and ``result.json`` from
    ``result.to_result()``, then each file of ``result.outputs()`` (a mapping of file name to a
    function that writes that file to the path it is given). Returns the paths by name."""
    out = Path(out)
    record = result.to_result()
    write_result(out, record)
    files = {"result.npz": out / "result.npz", "result.json": out / "result.json"}
    outputs = result.outputs() if hasattr(result, "outputs") else {}
    for name, write in outputs.items():
        write(out / name)
        files[name] = out / name
    return files


def finish(result, out):
    """The run's last step: ``result`` as it is without ``out``, else written to the result
    directory ``out`` (:func:`save`) and returned with its ``path`` and ``files`` set."""
    if out is None:
        return result
    files = save(result, out)
    return dataclasses.replace(result, path=Path(out), files=files)
