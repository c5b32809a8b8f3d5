"""Writers keyed by file suffix, one module per format (the trimesh layout).

Each writer takes the object to write (:class:`~fabrication.CutPaths` for flat parts, a
:class:`trimesh.Trimesh` for printed parts), writes the file atomically and returns what it
measured in it, so the CLI's ``--json`` can report it.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from torchfem.errors import TorchFEMError
from torchfem.io import atomic_paths

_EXPORTERS: dict[str, Callable] = {}


def register_exporter(*suffixes: str):
    """Decorator registering ``func(obj, path, **options) -> dict`` for file suffixes."""

    def deco(func):
        for s in suffixes:
            _EXPORTERS[s.lower()] = func
        return func

    return deco


def exporter_for(path) -> Callable:
    """The writer for ``path``'s suffix."""
    suffix = Path(path).suffix.lower()
    if suffix not in _EXPORTERS:
        raise TorchFEMError(
            f"no writer for {suffix or 'files without a suffix'!r} ({path}); "
            f"known: {', '.join(sorted(_EXPORTERS))}"
        )
    return _EXPORTERS[suffix]


def export(obj, path, **options) -> dict:
    """Write ``obj`` to ``path`` with the writer its suffix names; return the measurements.

    Parameters
    ----------
    obj : CutPaths or trimesh.Trimesh.
    path : output file; its suffix picks the format (``.svg .dxf .step .stp .stl .3mf .vtu
        .png``).
    options : passed to the writer (e.g. ``thickness_mm`` for plates from cut paths).

    Returns
    -------
    dict with ``path``, ``format`` and the writer's measurements.
    """
    writer = exporter_for(path)
    report = writer(obj, Path(path), **options)
    return {"path": str(path), "format": Path(path).suffix.lower().lstrip("."), **report}


def export_files(obj, paths, **options) -> list[dict]:
    """Write ``obj`` to several files, all or none; return each file's measurements.

    Every suffix and folder is checked before anything is written, each file is written to a
    temporary name beside its target, and only when all are complete are they renamed onto the
    targets: a failure in any writer leaves no new file and every old one unchanged.

    Parameters
    ----------
    obj : CutPaths or trimesh.Trimesh.
    paths : output files; each suffix picks the format, as in :func:`export`.
    options : passed to every writer.

    Returns
    -------
    list of :func:`export`'s dicts, in the order of ``paths``.
    """
    paths = [Path(p) for p in paths]
    for p in paths:
        exporter_for(p)
    reports = []
    with atomic_paths(paths) as tmps:
        for path, tmp in zip(paths, tmps, strict=True):
            reports.append({**export(obj, tmp, **options), "path": str(path)})
    return reports


def write_surface(vertices, faces, path, *, mm_per_unit: float = 1.0) -> dict:
    """Write a triangle surface given as arrays (STL, 3MF, STEP, VTU, PNG by suffix), in mm.

    The vertices are written in the order given (no merging or renumbering).

    Parameters
    ----------
    vertices : (n_vertices, 3) float coordinates in model units.
    faces : (n_faces, 3) int vertex indices, counter-clockwise seen from outside.
    path : output file; its suffix picks the writer (see :func:`export`).
    mm_per_unit : millimetres per model unit: 1000 for coordinates in metres, 1 for mm.

    Returns
    -------
    :func:`export`'s dict: for closed surfaces ``watertight``, ``winding_consistent``,
    ``volume`` (mm³), ``triangles``, ``vertices``, ``bodies``, ``broken_faces``.

    Raises
    ------
    TorchFEMError
        For arrays of the wrong shape, non-finite coordinates, indices out of range, no faces, or
        a non-positive ``mm_per_unit``.
    """
    import trimesh

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise TorchFEMError(
            f"a surface needs (n, 3) vertices and (m, 3) faces, got {v.shape} and {f.shape}"
        )
    if len(f) == 0:
        raise TorchFEMError("the surface has no faces: nothing to write")
    if not np.all(np.isfinite(v)):
        raise TorchFEMError("the surface's vertices contain NaN or inf")
    if not np.issubdtype(f.dtype, np.integer) or f.min() < 0 or f.max() >= len(v):
        raise TorchFEMError(
            f"faces must be integer indices into the {len(v)} vertices, got {f.dtype} in "
            f"[{f.min()}, {f.max()}]"
        )
    if not (np.isfinite(mm_per_unit) and mm_per_unit > 0):
        raise TorchFEMError(f"mm_per_unit must be a positive number, got {mm_per_unit}")
    return export(trimesh.Trimesh(v * float(mm_per_unit), f, process=False), path)


def exporters() -> dict[str, Callable]:
    """The registered writers by suffix."""
    return dict(_EXPORTERS)


from . import dxf, mesh_formats, png, step, svg  # noqa: E402,F401  (registration)
