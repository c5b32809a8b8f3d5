"""torchfem: differentiable finite elements in PyTorch.

The physics layer of the toolkit: meshes, elements, materials, sparse assembly, differentiable
solves and eigen-solves, and the quantities designs are built from.
"""

from . import elements, linalg, materials, quantities
from .assembly import Assembler
from .elasticity import Elasticity, Solution
from .errors import ConvergenceError, TorchFEMError, UnderConstrainedError
from .materials import Anisotropic, Cubic, Isotropic, Orthotropic
from .mesh import Grid, Mesh
from .quantities import ks, mass_properties, p_norm, von_mises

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
    "Orthotropic",
    "Solution",
    "TorchFEMError",
    "UnderConstrainedError",
    "elements",
    "ks",
    "linalg",
    "mass_properties",
    "materials",
    "p_norm",
    "quantities",
    "von_mises",
]
