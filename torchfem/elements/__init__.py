"""Element families, batched over cells.

:func:`element_for` maps a meshio cell type name to its element; :mod:`.isotropic` holds the
isotropic fast paths (stiffness and modal energies from shape gradients, no B matrices).
"""

from .base import Element
from .hexa import Hexa8
from .isotropic import bilinear_energies, isotropic_stiffness, modal_energies
from .quad import Line2, Quad4
from .surface import Line3, Quad8, Tri3, Tri6
from .tetra import Tetra4, Tetra10
from .wedge import Wedge6, Wedge15

_REGISTRY: dict[str, type[Element]] = {}


def register(cls: type[Element]) -> type[Element]:
    """Make an element class available to :func:`element_for` under its ``cell_type``."""
    _REGISTRY[cls.cell_type] = cls
    return cls


#: the cell type of a quadratic cell type's corners (the same reference cell)
CORNER_TYPES = {"quad8": "quad", "triangle6": "triangle", "tetra10": "tetra", "wedge15": "wedge"}

for _cls in (Line2, Line3, Quad4, Quad8, Tri3, Tri6, Hexa8, Tetra4, Tetra10, Wedge6, Wedge15):
    register(_cls)


def element_for(cell_type: str) -> Element:
    """The element for a meshio cell type name (``"quad"``, ``"hexahedron"``, ``"tetra"`` …)."""
    from ..errors import TorchFEMError

    try:
        return _REGISTRY[cell_type]()
    except KeyError:
        raise TorchFEMError(
            f"unsupported cell type {cell_type!r}; supported: {sorted(_REGISTRY)}"
        ) from None


def cell_type_for(dim: int, nodes_per_cell: int) -> str:
    """Infer the cell type from the space dimension and the number of nodes per cell."""
    from ..errors import TorchFEMError

    for cls in _REGISTRY.values():
        if cls.dim == dim and len(cls.ref_nodes) == nodes_per_cell:
            return cls.cell_type
    raise TorchFEMError(
        f"no {dim}D element with {nodes_per_cell} nodes; pass cell_type explicitly "
        f"(supported: {sorted(_REGISTRY)})"
    )


__all__ = [
    "CORNER_TYPES",
    "Element",
    "Hexa8",
    "Line2",
    "Line3",
    "Quad4",
    "Quad8",
    "Tetra10",
    "Tetra4",
    "Tri3",
    "Tri6",
    "Wedge15",
    "Wedge6",
    "bilinear_energies",
    "cell_type_for",
    "element_for",
    "isotropic_stiffness",
    "modal_energies",
    "register",
]
