"""Synthetic test fields (cell-centred samples, indexed [ix, iy])."""

import numpy as np


def _centres(nx, ny):
    return np.meshgrid(np.arange(nx) + 0.5, np.arange(ny) + 0.5, indexing="ij")


def disk(n=48, radius=18.0):
    x, y = _centres(n, n)
    return (np.hypot(x - n / 2, y - n / 2) < radius).astype(float)


def annulus(n=48, r_in=9.0, r_out=20.0):
    x, y = _centres(n, n)
    r = np.hypot(x - n / 2, y - n / 2)
    return ((r < r_out) & (r > r_in)).astype(float)


def l_shape(n=40):
    d = np.zeros((n, n))
    d[4:14, 4:36] = 1
    d[4:36, 4:14] = 1
    return d


def checkerboard_holes(n=56, holes=4, size=7, pitch=13):
    d = np.zeros((n, n))
    d[2:-2, 2:-2] = 1
    for i in range(holes):
        for j in range(holes):
            if (i + j) % 2 == 0:
                d[5 + i * pitch : 5 + i * pitch + size, 5 + j * pitch : 5 + j * pitch + size] = 0
            else:  # round holes on the other colour
                x, y = _centres(n, n)
                cx, cy = 5 + i * pitch + size / 2, 5 + j * pitch + size / 2
                d[np.hypot(x - cx, y - cy) < size / 2] = 0
    return d


FIELDS = {"disk": disk, "annulus": annulus, "l_shape": l_shape, "checkerboard": checkerboard_holes}


def sphere(n=28, radius=11.0):
    c = np.arange(n) + 0.5 - n / 2
    x, y, z = np.meshgrid(c, c, c, indexing="ij")
    return (x**2 + y**2 + z**2 < radius**2).astype(float)
