"""Quadrature rules on reference cells, as (points, weights) in float64 numpy arrays.

Points are (n_q, dim) in the reference cell's own coordinates; weights sum to the reference volume.
"""

from functools import cache
from itertools import product

import numpy as np


@cache
def gauss_line(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Legendre rule on [-1, 1], exact for polynomials of degree 2n - 1."""
    x, w = np.polynomial.legendre.leggauss(n)
    return x[:, None], w


@cache
def gauss_box(n: int, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Tensor-product Gauss rule on [-1, 1]^dim with n points per direction."""
    x, w = np.polynomial.legendre.leggauss(n)
    pts = np.array(list(product(x, repeat=dim)))[:, ::-1]  # first coordinate fastest
    wts = np.prod(np.array(list(product(w, repeat=dim))), axis=1)
    return pts.copy(), wts


@cache
def triangle(degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Rule on the unit triangle {x, y >= 0, x + y <= 1} exact to ``degree``: 1 point (degree 1),
    3 points (2), Dunavant's 6 points (3 and 4), else the collapsed Gauss rule with
    ``(degree // 2 + 1)²`` points. Weights sum to 1/2."""
    if degree <= 1:
        return np.array([[1 / 3, 1 / 3]]), np.array([0.5])
    if degree == 2:
        p = np.array([[1 / 6, 1 / 6], [2 / 3, 1 / 6], [1 / 6, 2 / 3]])
        return p, np.full(3, 1 / 6)
    if degree <= 4:
        return _dunavant4()
    return _collapsed_simplex(degree, 2)


def _dunavant4() -> tuple[np.ndarray, np.ndarray]:
    """Dunavant (1985, IJNME 21) degree-4 rule: two orbits of three points, positive weights."""
    a, wa = 0.44594849091596488632, 0.22338158967801146570  # orbit (1 - 2a, a, a)
    b, wb = 0.09157621350977074346, 0.10995174365532186764
    pts, wts = [], []
    for c, w in ((a, wa), (b, wb)):
        bary = [(1 - 2 * c, c, c), (c, 1 - 2 * c, c), (c, c, 1 - 2 * c)]
        pts += [(l1, l2) for _, l1, l2 in bary]
        wts += [w / 2] * 3
    return np.array(pts), np.array(wts)


@cache
def tetrahedron(degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Rule on the unit tetrahedron exact to ``degree``. Weights sum to 1/6."""
    if degree <= 1:
        return np.array([[0.25, 0.25, 0.25]]), np.array([1 / 6])
    if degree == 2:
        a, b = 0.5854101966249685, 0.1381966011250105
        p = np.array([[b, b, b], [a, b, b], [b, a, b], [b, b, a]])
        return p, np.full(4, 1 / 24)
    return _collapsed_simplex(degree, 3)


def _collapsed_simplex(degree: int, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Stroud conical product rule (Gauss–Jacobi through the Duffy map), exact to ``degree``."""
    from scipy.special import roots_jacobi

    n = degree // 2 + 1
    rules = []
    for k in range(dim):
        # weight (1 - t)^(dim - 1 - k) on [0, 1] from Gauss-Jacobi on [-1, 1]
        x, w = roots_jacobi(n, dim - 1 - k, 0)
        rules.append(((x + 1) / 2, w / 2 ** (dim - k)))
    pts, wts = [], []
    for idx in product(range(n), repeat=dim):
        t = [rules[k][0][i] for k, i in enumerate(idx)]
        w = np.prod([rules[k][1][i] for k, i in enumerate(idx)])
        # Duffy map from the cube [0,1]^dim to the simplex
        x, scale = [], 1.0
        for k in range(dim):
            x.append(t[k] * scale)
            scale *= 1 - t[k]
        pts.append(x)
        wts.append(w)
    return np.array(pts), np.array(wts)


@cache
def wedge(degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Triangle rule times Gauss line rule on the reference wedge (unit triangle × [-1, 1]),
    exact for polynomials of degree ≤ ``degree`` in (x, y) times degree ≤ ``degree`` in z."""
    tp, tw = triangle(degree)
    lp, lw = gauss_line(degree // 2 + 1)
    pts = np.array([[a, b, z] for z in lp[:, 0] for a, b in tp])
    wts = np.array([wa * wz for wz in lw for wa in tw])
    return pts, wts
