"""torchfem: differentiable finite elements in PyTorch.

The physics layer of the toolkit: meshes, elements, materials, sparse assembly, differentiable
solves and eigen-solves, and the quantities designs are built from.
"""

from . import elements, filters, interpolation, linalg, materials, mesh_tools, optim, quantities
from .assembly import Assembler
from .elasticity import Elasticity, Solution
from .errors import ConvergenceError, TorchFEMError, UnderConstrainedError
from .materials import Anisotropic, Cubic, Isotropic, Orthotropic
from .mesh import Grid, Mesh
from .modal import Modal, Modes
from .quantities import ks, mass_properties, p_norm, surface_mass_properties, von_mises

__version__ = "0.1.0"

__all__ = [
    "Anisotropic",
    "Assembler",
    "ConvergenceError",
    "Cubic",
    "Elasticity",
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
    "surface_mass_properties",
    "von_mises",
]
