"""Triangles (T3, T6), the 8-node serendipity quadrilateral (Q8) and the 3-node line (L3).

They are the faces of the solid elements, used for consistent traction loads (a T4's faces are
T3, a T10's T6, a W15's T6 and Q8; the Q4 of :mod:`.quad` is the H8's face), and they also work
as 2D plane elements in their own right (same ``dim = 2`` convention as :class:`~.quad.Quad4`).
Node orders are VTK/meshio's: corners counter-clockwise, then mid-edge nodes in edge order.
"""

import numpy as np

from .base import Element
from .quadrature import gauss_box, gauss_line, triangle
from .simplex import (
    TRIANGLE_DL,
    TRIANGLE_EDGES,
    linear_grad,
    quadratic_grad,
    quadratic_shape,
    triangle_barycentric,
    with_midpoints,
)


class Line3(Element):
    """Quadratic line on [-1, 1]: end nodes, then the middle node (VTK_QUADRATIC_EDGE)."""

    cell_type = "line3"
    dim = 1
    ref_nodes = np.array([[-1.0], [1.0], [0.0]])
    stiffness_degree = 2
    mass_degree = 4

    def shape(self, xi):
        x = np.asarray(xi, dtype=float)[:, 0]
        return np.stack([x * (x - 1) / 2, x * (x + 1) / 2, 1 - x**2], axis=1)

    def shape_grad(self, xi):
        x = np.asarray(xi, dtype=float)[:, 0]
        return np.stack([x - 0.5, x + 0.5, -2 * x], axis=1)[:, :, None]

    def rule(self, degree):
        return gauss_line(max(1, (degree + 2) // 2))


class Tri3(Element):
    """Linear triangle on the unit triangle (0,0), (1,0), (0,1): the T4 and W6 face, and the
    constant-strain plane element."""

    cell_type = "triangle"
    dim = 2
    ref_nodes = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    faces = TRIANGLE_EDGES
    stiffness_degree = 0
    mass_degree = 2

    def shape(self, xi):
        return triangle_barycentric(xi)

    def shape_grad(self, xi):
        return linear_grad(TRIANGLE_DL, len(xi))

    def rule(self, degree):
        return triangle(max(1, degree))

    def face_element(self, face):
        from .quad import Line2

        return Line2()


class Tri6(Element):
    """Quadratic triangle: corners, then mid-edge nodes of (0,1), (1,2), (2,0); the T10 and W15
    face, and the linear-strain plane element."""

    cell_type = "triangle6"
    dim = 2
    ref_nodes = with_midpoints(Tri3.ref_nodes, TRIANGLE_EDGES)
    faces = ((0, 1, 3), (1, 2, 4), (2, 0, 5))
    stiffness_degree = 2
    mass_degree = 4

    def shape(self, xi):
        return quadratic_shape(triangle_barycentric(xi), TRIANGLE_EDGES)

    def shape_grad(self, xi):
        return quadratic_grad(triangle_barycentric(xi), TRIANGLE_DL, TRIANGLE_EDGES)

    def rule(self, degree):
        return triangle(max(1, degree))

    def face_element(self, face):
        return Line3()


class Quad8(Element):
    """Serendipity quadrilateral on [-1, 1]²: Q4 corners, then mid-edge nodes of (0,1), (1,2),
    (2,3), (3,0); the W15's quadrilateral face, and a plane element (3×3 Gauss)."""

    cell_type = "quad8"
    dim = 2
    ref_nodes = np.array(
        [[-1.0, -1], [1, -1], [1, 1], [-1, 1], [0, -1], [1, 0], [0, 1], [-1, 0]], dtype=float
    )
    faces = ((0, 1, 4), (1, 2, 5), (2, 3, 6), (3, 0, 7))
    stiffness_degree = 4  # per-variable degree of Bᵀ C B on parallelograms
    mass_degree = 4

    def shape(self, xi):
        xi = np.asarray(xi, dtype=float)
        x, y = xi[:, 0, None], xi[:, 1, None]
        s = self.ref_nodes
        a, b = x * s[None, :4, 0], y * s[None, :4, 1]
        corners = 0.25 * (1 + a) * (1 + b) * (a + b - 1)
        sx, sy = s[4:, 0][None], s[4:, 1][None]  # mid nodes: one of the two is zero
        mids = np.where(sx == 0, 0.5 * (1 - x**2) * (1 + y * sy), 0.5 * (1 + x * sx) * (1 - y**2))
        return np.concatenate([corners, mids], axis=1)

    def shape_grad(self, xi):
        xi = np.asarray(xi, dtype=float)
        x, y = xi[:, 0, None], xi[:, 1, None]
        s = self.ref_nodes
        si, ti = s[None, :4, 0], s[None, :4, 1]
        a, b = x * si, y * ti
        cx = 0.25 * si * (1 + b) * (2 * a + b)
        cy = 0.25 * ti * (1 + a) * (a + 2 * b)
        sx, sy = s[4:, 0][None], s[4:, 1][None]
        mx = np.where(sx == 0, -x * (1 + y * sy), 0.5 * sx * (1 - y**2))
        my = np.where(sx == 0, 0.5 * sy * (1 - x**2), -y * (1 + x * sx))
        return np.stack(
            [np.concatenate([cx, mx], axis=1), np.concatenate([cy, my], axis=1)], axis=-1
        )

    def rule(self, degree):
        return gauss_box(max(1, (degree + 2) // 2), 2)

    def face_element(self, face):
        return Line3()
