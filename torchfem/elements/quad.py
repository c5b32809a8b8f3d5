"""Bilinear quadrilateral (Q4) and two-node line element (for edge tractions)."""

import numpy as np

from .base import Element
from .quadrature import gauss_box, gauss_line


class Line2(Element):
    """Two-node line on [-1, 1]; used as the edge of a Q4."""

    cell_type = "line"
    dim = 1
    ref_nodes = np.array([[-1.0], [1.0]])
    stiffness_degree = 1
    mass_degree = 2

    def shape(self, xi):
        x = xi[:, 0]
        return np.stack([(1 - x) / 2, (1 + x) / 2], axis=1)

    def shape_grad(self, xi):
        return np.tile(np.array([[-0.5], [0.5]]), (len(xi), 1, 1))

    def rule(self, degree):
        return gauss_line(max(1, (degree + 2) // 2))


class Quad4(Element):
    """Bilinear quadrilateral on [-1, 1]², nodes counter-clockwise from (-1, -1)."""

    cell_type = "quad"
    dim = 2
    ref_nodes = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    faces = ((0, 1), (1, 2), (2, 3), (3, 0))
    stiffness_degree = 2  # 2x2 Gauss: full integration
    mass_degree = 4

    def shape(self, xi):
        s = self.ref_nodes
        return 0.25 * (1 + xi[:, None, 0] * s[None, :, 0]) * (1 + xi[:, None, 1] * s[None, :, 1])

    def shape_grad(self, xi):
        s = self.ref_nodes
        dx = 0.25 * s[None, :, 0] * (1 + xi[:, None, 1] * s[None, :, 1])
        dy = 0.25 * s[None, :, 1] * (1 + xi[:, None, 0] * s[None, :, 0])
        return np.stack([dx, dy], axis=-1)

    def rule(self, degree):
        return gauss_box(max(1, (degree + 2) // 2), 2)

    def face_element(self, face):
        return Line2()
