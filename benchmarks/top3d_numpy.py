"""A faithful NumPy/SciPy port of top3d (Liu & Tovar 2014, "An efficient 3D topology
optimization code written in Matlab"): the 3D cantilever, modified SIMP, density filter, OC.

Kept line for line with the MATLAB code; independent of torchfem. Arrays keep MATLAB's layout:
fields are (nely, nelx, nelz) with row 0 at the top (y = nely), flattened in column (Fortran)
order; node and dof numbers are MATLAB's minus one. Two changes: the element matrix ``lk_H8`` is
computed by 2×2×2 Gauss quadrature (exact for the trilinear hexahedron, the same matrix as the
closed form), and SciPy's ``spsolve`` replaces MATLAB's backslash.
"""

from __future__ import annotations

import itertools
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla


def lk_H8(nu: float = 0.3) -> np.ndarray:
    """Stiffness (24, 24) of a unit-cube trilinear hexahedron, E = 1, dofs (x, y, z) per node,
    nodes ordered (−,−,−), (+,−,−), (+,+,−), (−,+,−), then the same at +z."""
    C = np.zeros((6, 6))
    lam, mu = nu / ((1 + nu) * (1 - 2 * nu)), 1 / (2 * (1 + nu))
    C[:3, :3] = lam
    C[np.arange(3), np.arange(3)] += 2 * mu
    C[np.arange(3, 6), np.arange(3, 6)] = mu
    corners = np.array(
        [
            [-1, -1, -1],
            [1, -1, -1],
            [1, 1, -1],
            [-1, 1, -1],
            [-1, -1, 1],
            [1, -1, 1],
            [1, 1, 1],
            [-1, 1, 1],
        ]
    )
    KE = np.zeros((24, 24))
    g = 1 / np.sqrt(3)
    for xi in itertools.product((-g, g), repeat=3):
        # dN/dxi of N_a = prod(1 + c_a xi) / 8; unit cube: dx = dxi / 2
        dN = np.empty((8, 3))
        for d in range(3):
            others = [e for e in range(3) if e != d]
            dN[:, d] = (
                corners[:, d] / 8 * np.prod(1 + corners[:, others] * np.array(xi)[others], axis=1)
            )
        dN *= 2.0
        B = np.zeros((6, 24))
        B[0, 0::3], B[1, 1::3], B[2, 2::3] = dN[:, 0], dN[:, 1], dN[:, 2]
        B[3, 1::3], B[3, 2::3] = dN[:, 2], dN[:, 1]  # yz
        B[4, 0::3], B[4, 2::3] = dN[:, 2], dN[:, 0]  # xz
        B[5, 0::3], B[5, 1::3] = dN[:, 1], dN[:, 0]  # xy
        KE += B.T @ C @ B / 8.0  # weight 1, det J = 1/8
    return KE


def filter_matrix(nelx: int, nely: int, nelz: int, rmin: float):
    """top3d's H and Hs, built with array operations instead of six loops."""
    r = int(np.ceil(rmin)) - 1
    k1, i1, j1 = np.meshgrid(np.arange(nelz), np.arange(nelx), np.arange(nely), indexing="ij")
    rows, cols, vals = [], [], []
    for dk, di, dj in itertools.product(range(-r, r + 1), repeat=3):
        k2, i2, j2 = k1 + dk, i1 + di, j1 + dj
        ok = (i2 >= 0) & (i2 < nelx) & (j2 >= 0) & (j2 < nely) & (k2 >= 0) & (k2 < nelz)
        rows.append((k1 * nelx * nely + i1 * nely + j1)[ok])
        cols.append((k2 * nelx * nely + i2 * nely + j2)[ok])
        vals.append(np.full(ok.sum(), max(0.0, rmin - np.sqrt(di**2 + dj**2 + dk**2))))
    n = nelx * nely * nelz
    H = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    )
    return H, np.asarray(H.sum(axis=1)).ravel()


def top3d(
    nelx=60,
    nely=20,
    nelz=4,
    volfrac=0.3,
    penal=3.0,
    rmin=1.5,
    *,
    maxloop=200,
    tolx=0.01,
    timings=None,
    solve=None,
):
    """Run top3d; returns ``(xPhys, history)`` with xPhys (nely, nelx, nelz), row 0 at the top,
    and per-iteration ``compliance``, ``volume``, ``change``. ``timings`` and ``solve`` as in
    ``top88``."""
    E0, Emin, nu = 1.0, 1e-9, 0.3
    # USER-DEFINED LOAD DOFs: x = nelx, y = 0, all z
    il, jl, kl = np.meshgrid([nelx], [0], np.arange(nelz + 1), indexing="xy")
    loadnid = kl * (nelx + 1) * (nely + 1) + il * (nely + 1) + (nely + 1 - jl)  # 1-based
    loaddof = 3 * loadnid.reshape(-1, order="F") - 1  # 1-based y dofs
    # USER-DEFINED SUPPORT FIXED DOFs: x = 0
    iif, jf, kf = np.meshgrid([0], np.arange(nely + 1), np.arange(nelz + 1), indexing="xy")
    fixednid = (kf * (nelx + 1) * (nely + 1) + iif * (nely + 1) + (nely + 1 - jf)).reshape(
        -1, order="F"
    )
    fixeddof = np.concatenate([3 * fixednid, 3 * fixednid - 1, 3 * fixednid - 2]) - 1  # 0-based
    nele = nelx * nely * nelz
    ndof = 3 * (nelx + 1) * (nely + 1) * (nelz + 1)
    F = np.zeros(ndof)
    np.add.at(F, loaddof - 1, -1.0)
    U = np.zeros(ndof)
    freedofs = np.setdiff1d(np.arange(ndof), fixeddof)
    KE = lk_H8(nu)
    nodegrd = np.arange(1, (nely + 1) * (nelx + 1) + 1).reshape(nelx + 1, nely + 1).T
    nodeids = nodegrd[:-1, :-1].reshape(-1, order="F")
    nodeidz = np.arange(0, nelz * (nely + 1) * (nelx + 1), (nely + 1) * (nelx + 1))
    nodeids = (nodeids[:, None] + nodeidz[None, :]).reshape(-1, order="F")
    edofVec = 3 * nodeids + 1  # 1-based
    layer = [0, 1, 2, *(3 * nely + np.array([3, 4, 5, 0, 1, 2])), -3, -2, -1]
    off = np.array(layer + [3 * (nely + 1) * (nelx + 1) + v for v in layer])
    edofMat = edofVec[:, None] + off[None, :] - 1  # 0-based
    iK = np.kron(edofMat, np.ones((24, 1), dtype=int)).reshape(-1)
    jK = np.kron(edofMat, np.ones((1, 24), dtype=int)).reshape(-1)
    H, Hs = filter_matrix(nelx, nely, nelz, rmin)
    x = np.full(nele, float(volfrac))
    xPhys = x.copy()
    loop, change = 0, 1.0
    hist = {"compliance": [], "volume": [], "change": []}
    KEf = KE.reshape(-1, order="F")
    while change > tolx and loop < maxloop:
        t0 = time.perf_counter()
        loop += 1
        sK = (KEf[:, None] * (Emin + xPhys**penal * (E0 - Emin))).reshape(-1, order="F")
        K = sp.csc_matrix((sK, (iK, jK)), shape=(ndof, ndof))
        K = (K + K.T) / 2
        U[freedofs] = (solve or spla.spsolve)(K[freedofs][:, freedofs], F[freedofs])
        Ue = U[edofMat]
        ce = np.sum((Ue @ KE) * Ue, axis=1)
        c = np.sum((Emin + xPhys**penal * (E0 - Emin)) * ce)
        dc = -penal * (E0 - Emin) * xPhys ** (penal - 1) * ce
        dv = np.ones(nele)
        dc = H @ (dc / Hs)
        dv = H @ (dv / Hs)
        l1, l2, move = 0.0, 1e9, 0.2
        while (l2 - l1) / (l1 + l2) > 1e-3:
            lmid = 0.5 * (l2 + l1)
            xnew = np.maximum(
                0,
                np.maximum(
                    x - move, np.minimum(1, np.minimum(x + move, x * np.sqrt(-dc / dv / lmid)))
                ),
            )
            xPhys = (H @ xnew) / Hs
            if np.sum(xPhys) > volfrac * nele:
                l1 = lmid
            else:
                l2 = lmid
        change = float(np.max(np.abs(xnew - x)))
        x = xnew
        hist["compliance"].append(float(c))
        hist["volume"].append(float(np.mean(xPhys)))
        hist["change"].append(change)
        if timings is not None:
            timings.append(time.perf_counter() - t0)
    return xPhys.reshape(nely, nelx, nelz, order="F"), hist


if __name__ == "__main__":
    xf, h = top3d()
    print(f"{len(h['compliance'])} iterations, c = {h['compliance'][-1]:.6f}")
