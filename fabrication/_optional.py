"""Imports of optional heavy dependencies, failing with an install hint."""

from __future__ import annotations

import importlib
import os

from torchfem.errors import TorchFEMError

_HINTS = {
    "cadquery": "pip install 'torchfem-design[cad]'",
    "pyvista": "pip install 'torchfem-design[render]'",
    "matplotlib": "pip install 'torchfem-design[fab]'",
}


def require(module: str):
    """Import ``module`` or raise :class:`TorchFEMError` saying how to install it."""
    if module == "pyvista":
        # headless rendering: EGL instead of an X display
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        hint = _HINTS.get(module, f"pip install {module}")
        raise TorchFEMError(f"this output needs {module}, which is not installed ({hint})") from exc
    if module == "pyvista":
        mod.OFF_SCREEN = True
    return mod
