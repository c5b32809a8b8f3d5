"""Imports of optional heavy dependencies, failing with an install hint."""

from __future__ import annotations

import contextlib
import importlib
import os
import sys

from torchfem.errors import TorchFEMError

_HINTS = {
    "cadquery": "pip install 'torchfem-design[cad]'",
    "pyvista": "pip install 'torchfem-design[render]'",
    "matplotlib": "pip install 'torchfem-design[fab]'",
}


def require(module: str):
    """Import ``module`` or raise :class:`TorchFEMError` saying how to install it."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        hint = _HINTS.get(module, f"pip install {module}")
        raise TorchFEMError(f"this output needs {module}, which is not installed ({hint})") from exc


@contextlib.contextmanager
def headless_vtk():
    """Inside the block, VTK render windows use EGL when there is no X display to connect to.

    VTK would find EGL itself after a failed X connection, but warns on stderr on the way. The
    variable it reads when it creates a window is set for the block only, and only where no
    display and no choice of the user's exist.
    """
    key = "VTK_DEFAULT_OPENGL_WINDOW"
    if not sys.platform.startswith("linux") or os.environ.get("DISPLAY") or key in os.environ:
        yield
        return
    os.environ[key] = "vtkEGLRenderWindow"
    try:
        yield
    finally:
        os.environ.pop(key, None)
