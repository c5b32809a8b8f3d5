"""torchfem: differentiable finite elements in PyTorch.

The physics layer of the toolkit: meshes, elements, materials, sparse assembly, differentiable
solves and eigen-solves, and the quantities designs are built from.
"""

from . import (
    elements,
    filters,
    interpolation,
    linalg,
    materials,
    mesh_tools,
    optim,
    quantities,
    recovery,
)
from .assembly import Assembler
from .elasticity import Elasticity, Solution
from .error_estimate import ErrorEstimate, energy_error, recovered_stress
from .errors import ConvergenceError, TorchFEMError, UnderConstrainedError
from .materials import Anisotropic, Cubic, Isotropic, Orthotropic
from .mesh import Grid, Mesh
from .modal import Modal, Modes
from .quantities import ks, mass_properties, p_norm, surface_mass_properties, von_mises


def _version() -> str:
    """The installed distribution's version; in a source tree without metadata, the version in
    its pyproject.toml (one place to change it either way)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("torchfem-design")
    except PackageNotFoundError:
        import tomllib
        from pathlib import Path

        pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
        try:
            return tomllib.loads(pyproject.read_text())["project"]["version"]
        except (OSError, KeyError, tomllib.TOMLDecodeError):
            return "0+unknown"


__version__ = _version()

__all__ = [
    "Anisotropic",
    "Assembler",
    "ConvergenceError",
    "Cubic",
    "Elasticity",
    "ErrorEstimate",
    "Grid",
    "Isotropic",
    "Mesh",
    "Modal",
    "Modes",
    "Orthotropic",
    "Solution",
    "TorchFEMError",
    "UnderConstrainedError",
    "elements",
    "energy_error",
    "filters",
    "interpolation",
    "ks",
    "linalg",
    "mass_properties",
    "optim",
    "materials",
    "mesh_tools",
    "p_norm",
    "quantities",
    "recovered_stress",
    "recovery",
    "surface_mass_properties",
    "von_mises",
]
