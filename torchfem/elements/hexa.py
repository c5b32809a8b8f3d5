"""Trilinear hexahedron (H8) and its bilinear quadrilateral faces."""

import numpy as np

from .base import Element
from .quadrature import gauss_box


class Hexa8(Element):
    """Trilinear hexahedron on [-1, 1]³ in VTK/meshio node order (bottom face, then top face)."""

    cell_type = "hexahedron"
    dim = 3
    ref_nodes = np.array(
        [
            [-1, -1, -1],
            [1, -1, -1],
            [1, 1, -1],
            [-1, 1, -1],
            [-1, -1, 1],
            [1, -1, 1],
            [1, 1, 1],
            [-1, 1, 1],
        ],
        dtype=float,
    )
    # outward normals by right-hand rule
    faces = ((0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (2, 3, 7, 6), (1, 2, 6, 5), (0, 4, 7, 3))
    stiffness_degree = 2
    mass_degree = 4

    def shape(self, xi):
        s = self.ref_nodes
        return 0.125 * np.prod(1 + xi[:, None, :] * s[None, :, :], axis=-1)

    def shape_grad(self, xi):
        s = self.ref_nodes
        f = 1 + xi[:, None, :] * s[None, :, :]  # (q, a, 3)
        g = np.empty_like(f)
        g[..., 0] = s[None, :, 0] * f[..., 1] * f[..., 2]
        g[..., 1] = s[None, :, 1] * f[..., 0] * f[..., 2]
        g[..., 2] = s[None, :, 2] * f[..., 0] * f[..., 1]
        return 0.125 * g

    def rule(self, degree):
        return gauss_box(max(1, (degree + 2) // 2), 3)

    def face_element(self, face):
        from .quad import Quad4

        return Quad4()
