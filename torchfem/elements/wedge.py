"""Linear (W6) and quadratic serendipity (W15) wedges, or triangular prisms, in VTK/meshio order.

The reference cell is the unit triangle {ξ, η ≥ 0, ξ + η ≤ 1} times ζ ∈ [-1, 1]. Nodes 0, 1, 2 form
the bottom triangle (ζ = -1), counter-clockwise seen from the top; nodes 3, 4, 5 lie above them.
Wedges model thin walls between two surfaces: the triangles follow the surfaces and ζ runs
through the thickness.
"""

import numpy as np

from .base import Element
from .quadrature import wedge
from .simplex import TRIANGLE_DL, TRIANGLE_EDGES, triangle_barycentric


def _split(xi: np.ndarray):
    """The triangle's barycentric coordinates (q, 3) and ζ (q,) at points ``xi`` (q, 3)."""
    xi = np.asarray(xi, dtype=float)
    return triangle_barycentric(xi), xi[:, 2]


def _grad(d_xy: np.ndarray, d_z: np.ndarray) -> np.ndarray:
    """Assemble (q, a, 3) gradients from ∂N/∂(ξ, η) (q, a, 2) and ∂N/∂ζ (q, a)."""
    return np.concatenate([d_xy, d_z[..., None]], axis=-1)


class Wedge6(Element):
    """Linear wedge: triangle shape functions times linear functions of ζ."""

    cell_type = "wedge"
    dim = 3
    ref_nodes = np.array(
        [[0.0, 0, -1], [1, 0, -1], [0, 1, -1], [0, 0, 1], [1, 0, 1], [0, 1, 1]], dtype=float
    )
    # outward normals by right-hand rule: two triangles, then three quadrilaterals
    faces = ((0, 2, 1), (3, 4, 5), (0, 1, 4, 3), (1, 2, 5, 4), (2, 0, 3, 5))
    stiffness_degree = 2  # per-variable degree of Bᵀ C B on right prisms
    mass_degree = 2

    def shape(self, xi):
        L, z = _split(xi)
        return np.concatenate([L * (1 - z[:, None]) / 2, L * (1 + z[:, None]) / 2], axis=1)

    def shape_grad(self, xi):
        L, z = _split(xi)
        lo, hi = (1 - z)[:, None, None] / 2, (1 + z)[:, None, None] / 2
        d_xy = np.concatenate([lo * TRIANGLE_DL[None], hi * TRIANGLE_DL[None]], axis=1)
        d_z = np.concatenate([-L / 2, L / 2], axis=1)
        return _grad(d_xy, d_z)

    def rule(self, degree):
        return wedge(max(1, degree))

    def face_element(self, face):
        from .quad import Quad4
        from .surface import Tri3

        return Tri3() if len(face) == 3 else Quad4()


class Wedge15(Element):
    """Quadratic serendipity wedge (VTK_QUADRATIC_WEDGE, meshio ``wedge15``): corners 0–5, then
    mid-edge nodes of the bottom triangle (0,1), (1,2), (2,0), of the top triangle (3,4), (4,5),
    (5,3), and of the vertical edges (0,3), (1,4), (2,5)."""

    cell_type = "wedge15"
    dim = 3
    ref_nodes = np.concatenate(
        [
            Wedge6.ref_nodes,
            [(Wedge6.ref_nodes[i] + Wedge6.ref_nodes[j]) / 2 for i, j in TRIANGLE_EDGES],
            [(Wedge6.ref_nodes[i + 3] + Wedge6.ref_nodes[j + 3]) / 2 for i, j in TRIANGLE_EDGES],
            [(Wedge6.ref_nodes[i] + Wedge6.ref_nodes[i + 3]) / 2 for i in range(3)],
        ]
    )
    faces = (
        (0, 2, 1, 8, 7, 6),
        (3, 4, 5, 9, 10, 11),
        (0, 1, 4, 3, 6, 13, 9, 12),
        (1, 2, 5, 4, 7, 14, 10, 13),
        (2, 0, 3, 5, 8, 12, 11, 14),
    )
    stiffness_degree = 4  # per-variable degree of Bᵀ C B on right prisms
    mass_degree = 4

    def shape(self, xi):
        L, z = _split(xi)
        b = 1 - z**2
        out = []
        for s in (1 - z, 1 + z):  # bottom, then top corners
            out.append(0.5 * L * ((2 * L - 1) * s[:, None] - b[:, None]))
        for s in (1 - z, 1 + z):  # bottom, then top triangle edges
            out.append(np.stack([2 * L[:, i] * L[:, j] * s for i, j in TRIANGLE_EDGES], axis=1))
        out.append(L * b[:, None])  # vertical edges
        return np.concatenate(out, axis=1)

    def shape_grad(self, xi):
        L, z = _split(xi)
        b = (1 - z**2)[:, None]
        d_xy, d_z = [], []
        for sign in (-1.0, 1.0):  # corners
            s = (1 + sign * z)[:, None]
            dNdL = 0.5 * ((4 * L - 1) * s - b)
            d_xy.append(dNdL[:, :, None] * TRIANGLE_DL[None])
            d_z.append(0.5 * L * ((2 * L - 1) * sign + 2 * z[:, None]))
        for sign in (-1.0, 1.0):  # triangle edges
            s = (1 + sign * z)[:, None]
            d_xy.append(
                np.stack(
                    [
                        2 * s * (L[:, i, None] * TRIANGLE_DL[j] + L[:, j, None] * TRIANGLE_DL[i])
                        for i, j in TRIANGLE_EDGES
                    ],
                    axis=1,
                )
            )
            d_z.append(np.stack([2 * sign * L[:, i] * L[:, j] for i, j in TRIANGLE_EDGES], axis=1))
        d_xy.append(b[:, :, None] * TRIANGLE_DL[None])  # vertical edges
        d_z.append(-2 * z[:, None] * L)
        return _grad(np.concatenate(d_xy, axis=1), np.concatenate(d_z, axis=1))

    def rule(self, degree):
        return wedge(max(1, degree))

    def face_element(self, face):
        from .surface import Quad8, Tri6

        return Tri6() if len(face) == 6 else Quad8()
