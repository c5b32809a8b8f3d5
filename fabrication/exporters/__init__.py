"""Writers keyed by file suffix, one module per format (the trimesh layout).

Each writer takes the object to write (:class:`~fabrication.laser.CutPaths` for flat parts, a
:class:`trimesh.Trimesh` for printed parts), writes the file atomically and returns what it
measured in it, so the CLI's ``--json`` can report it.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from torchfem.errors import TorchFEMError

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


def exporters() -> dict[str, Callable]:
    """The registered writers by suffix."""
    return dict(_EXPORTERS)


from . import dxf, mesh_formats, png, step, svg  # noqa: E402,F401  (registration)
