"""Lagrange shape functions on a simplex (triangle, tetrahedron) in barycentric coordinates.

With L (q, d + 1) the barycentric coordinates at q points and ``dL`` (d + 1, d) their constant
derivatives ∂L_k/∂ξ, the linear element has N = L and the quadratic one N = L_k (2 L_k − 1) at
the corners and 4 L_i L_j at the mid-edge nodes, in the order of ``edges``.
"""

import numpy as np

#: ∂L_k/∂(ξ, η) of the unit triangle's barycentric coordinates, (3, 2)
TRIANGLE_DL = np.array([[-1.0, -1.0], [1.0, 0.0], [0.0, 1.0]])
#: the unit triangle's edges, counter-clockwise from node 0
TRIANGLE_EDGES = ((0, 1), (1, 2), (2, 0))


def triangle_barycentric(xi) -> np.ndarray:
    """(1 − ξ − η, ξ, η) at points ``xi`` (q, ≥ 2) of the unit triangle, (q, 3)."""
    xi = np.asarray(xi, dtype=float)
    return np.stack([1 - xi[:, 0] - xi[:, 1], xi[:, 0], xi[:, 1]], axis=1)


def with_midpoints(corners: np.ndarray, edges) -> np.ndarray:
    """Reference nodes of the quadratic element: ``corners``, then the midpoint of each edge."""
    return np.concatenate([corners, [(corners[i] + corners[j]) / 2 for i, j in edges]])


def linear_grad(dL: np.ndarray, q: int) -> np.ndarray:
    """∂N/∂ξ of the linear element at q points, (q, d + 1, d): the same everywhere."""
    return np.broadcast_to(dL, (q, *dL.shape)).copy()


def quadratic_shape(L: np.ndarray, edges) -> np.ndarray:
    """N of the quadratic element, (q, d + 1 + n_edges): corners, then mid-edge nodes."""
    corners = L * (2 * L - 1)
    mids = np.stack([4 * L[:, i] * L[:, j] for i, j in edges], axis=1)
    return np.concatenate([corners, mids], axis=1)


def quadratic_grad(L: np.ndarray, dL: np.ndarray, edges) -> np.ndarray:
    """∂N/∂ξ of the quadratic element, (q, d + 1 + n_edges, d)."""
    corners = (4 * L - 1)[:, :, None] * dL[None]
    mids = np.stack([4 * (L[:, i, None] * dL[j] + L[:, j, None] * dL[i]) for i, j in edges], axis=1)
    return np.concatenate([corners, mids], axis=1)
