"""Linear (T4) and quadratic (T10) tetrahedra in VTK/meshio node order.

The reference cell is the unit tetrahedron with corners (0,0,0), (1,0,0), (0,1,0), (0,0,1); shape
functions are written in barycentric coordinates L = (1 - ξ - η - ζ, ξ, η, ζ).
"""

import numpy as np

from .base import Element
from .quadrature import tetrahedron
from .simplex import linear_grad, quadratic_grad, quadratic_shape, with_midpoints

# ∂L_k/∂ξ_d of the barycentric coordinates, (4, 3)
_DL = np.array([[-1.0, -1.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
# T10 mid-edge nodes 4..9 in VTK order
_EDGES = ((0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3))


def _barycentric(xi: np.ndarray) -> np.ndarray:
    return np.concatenate([1 - xi.sum(1, keepdims=True), xi], axis=1)


class Tetra4(Element):
    """Linear tetrahedron (constant strain), VTK order: node 3 lies on the side of face (0, 1, 2)
    from which that face is seen counter-clockwise."""

    cell_type = "tetra"
    dim = 3
    ref_nodes = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    # outward normals by right-hand rule
    faces = ((0, 2, 1), (0, 1, 3), (1, 2, 3), (0, 3, 2))
    stiffness_degree = 0  # constant B
    mass_degree = 2

    def shape(self, xi):
        return _barycentric(np.asarray(xi, dtype=float))

    def shape_grad(self, xi):
        return linear_grad(_DL, len(xi))

    def rule(self, degree):
        return tetrahedron(max(1, degree))

    def face_element(self, face):
        from .surface import Tri3

        return Tri3()


class Tetra10(Element):
    """Quadratic tetrahedron: the T4 corners, then mid-edge nodes on edges (0,1), (1,2), (0,2),
    (0,3), (1,3), (2,3) (VTK_QUADRATIC_TETRA, meshio ``tetra10``)."""

    cell_type = "tetra10"
    dim = 3
    ref_nodes = with_midpoints(Tetra4.ref_nodes, _EDGES)
    faces = (
        (0, 2, 1, 6, 5, 4),
        (0, 1, 3, 4, 8, 7),
        (1, 2, 3, 5, 9, 8),
        (0, 3, 2, 7, 9, 6),
    )
    # Degree 2 integrates the linear B of straight-edged cells exactly, but a curved cell (mid
    # nodes off their edges) fails the patch test with it (~1e-4): the constant-stress nodal
    # forces need ∫ ∇N_a dV = ∫ cof(J) ∇_ξN_a dξ, a cubic (quadratic cofactors of the linear J
    # times the linear ∇_ξN), hence degree 3 (Stroud's 8 positive-weight points).
    stiffness_degree = 3
    mass_degree = 4

    def shape(self, xi):
        return quadratic_shape(_barycentric(np.asarray(xi, dtype=float)), _EDGES)

    def shape_grad(self, xi):
        return quadratic_grad(_barycentric(np.asarray(xi, dtype=float)), _DL, _EDGES)

    def rule(self, degree):
        return tetrahedron(max(1, degree))

    def face_element(self, face):
        from .surface import Tri6

        return Tri6()
