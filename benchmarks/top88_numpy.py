"""A faithful NumPy/SciPy port of the 88-line topology optimization code (Andreassen, Clausen,
Schevenels, Lazarov & Sigmund 2011, "Efficient topology optimization in MATLAB using 88 lines of
code"), kept line for line: MBB half-beam, modified SIMP, sensitivity (ft=1) or density (ft=2)
filter, OC with bisection. It is the independent reference of the tests and the baseline of
``bench_topopt.py``; it imports nothing from torchfem.

Arrays keep MATLAB's layout: fields are (nely, nelx) with row 0 at the top, flattened in column
(Fortran) order; node and dof numbers are MATLAB's minus one. The only change is the direct
solver: SciPy's ``spsolve`` (SuperLU) where MATLAB's backslash uses CHOLMOD.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla


def element_stiffness(nu: float = 0.3) -> np.ndarray:
    """top88's closed-form Q4 plane-stress stiffness (E = 1, unit square, thickness 1)."""
    A11 = np.array([[12, 3, -6, -3], [3, 12, 3, 0], [-6, 3, 12, -3], [-3, 0, -3, 12]])
    A12 = np.array([[-6, -3, 0, 3], [-3, -6, -3, -6], [0, -3, -6, 3], [3, -6, 3, -6]])
    B11 = np.array([[-4, 3, -2, 9], [3, -4, -9, 4], [-2, -9, -4, -3], [9, 4, -3, -4]])
    B12 = np.array([[2, -3, 4, -9], [-3, 2, 9, -2], [4, 9, 2, 3], [-9, -2, 3, 2]])
    A = np.block([[A11, A12], [A12.T, A11]])
    B = np.block([[B11, B12], [B12.T, B11]])
    return 1 / (1 - nu**2) / 24 * (A + nu * B)


def filter_matrix(nelx: int, nely: int, rmin: float):
    """top88's H and Hs (lines 36–53), built with array operations instead of four loops."""
    r = int(np.ceil(rmin)) - 1
    i1, j1 = np.meshgrid(np.arange(nelx), np.arange(nely), indexing="ij")
    rows, cols, vals = [], [], []
    for di in range(-r, r + 1):
        for dj in range(-r, r + 1):
            i2, j2 = i1 + di, j1 + dj
            ok = (i2 >= 0) & (i2 < nelx) & (j2 >= 0) & (j2 < nely)
            rows.append((i1 * nely + j1)[ok])
            cols.append((i2 * nely + j2)[ok])
            vals.append(np.full(ok.sum(), max(0.0, rmin - np.sqrt(di**2 + dj**2))))
    n = nelx * nely
    H = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    )
    Hs = np.asarray(H.sum(axis=1)).ravel()
    return H, Hs


def top88(
    nelx=60,
    nely=20,
    volfrac=0.5,
    penal=3.0,
    rmin=1.5,
    ft=1,
    *,
    max_iter=None,
    tolx=0.01,
    timings=None,
    solve=None,
):
    """Run top88 and return ``(x, history)``.

    ``x`` is the final physical density (nely, nelx), row 0 at the top; ``history`` is a dict
    with per-iteration ``compliance``, ``volume`` and ``change``. ``max_iter`` stops early (the
    original has no limit); ``timings``, if a list, receives the seconds of each iteration;
    ``solve(A, b)`` replaces ``scipy.sparse.linalg.spsolve`` (e.g. ``pypardiso.spsolve``
    to make tests faster).
    """
    E0, Emin, nu = 1.0, 1e-9, 0.3
    KE = element_stiffness(nu)
    nodenrs = np.arange((1 + nelx) * (1 + nely)).reshape(1 + nelx, 1 + nely).T  # column-wise
    edofVec = (2 * nodenrs[:-1, :-1] + 2).reshape(-1, order="F")  # 0-based 2*node+1
    edofMat = edofVec[:, None] + np.array(
        [0, 1, 2 * nely + 2, 2 * nely + 3, 2 * nely, 2 * nely + 1, -2, -1]
    )
    iK = np.kron(edofMat, np.ones((8, 1), dtype=int)).reshape(-1)
    jK = np.kron(edofMat, np.ones((1, 8), dtype=int)).reshape(-1)
    ndof = 2 * (nely + 1) * (nelx + 1)
    F = np.zeros(ndof)
    F[1] = -1.0
    U = np.zeros(ndof)
    fixeddofs = np.union1d(np.arange(0, 2 * (nely + 1), 2), [ndof - 1])
    freedofs = np.setdiff1d(np.arange(ndof), fixeddofs)
    H, Hs = filter_matrix(nelx, nely, rmin)
    x = np.full(nelx * nely, float(volfrac))  # column-major (nely, nelx)
    xPhys = x.copy()
    loop, change = 0, 1.0
    hist = {"compliance": [], "volume": [], "change": []}
    while change > tolx and (max_iter is None or loop < max_iter):
        t0 = time.perf_counter()
        loop += 1
        sK = (KE.reshape(-1, order="F")[:, None] * (Emin + xPhys**penal * (E0 - Emin))).reshape(
            -1, order="F"
        )
        K = sp.csc_matrix((sK, (iK, jK)), shape=(ndof, ndof))
        K = (K + K.T) / 2
        U[freedofs] = (solve or spla.spsolve)(K[freedofs][:, freedofs], F[freedofs])
        Ue = U[edofMat]
        ce = np.sum((Ue @ KE) * Ue, axis=1)
        c = np.sum((Emin + xPhys**penal * (E0 - Emin)) * ce)
        dc = -penal * (E0 - Emin) * xPhys ** (penal - 1) * ce
        dv = np.ones(nelx * nely)
        if ft == 1:
            dc = H @ (x * dc) / Hs / np.maximum(1e-3, x)
        elif ft == 2:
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
            if ft == 1:
                xPhys = xnew
            elif ft == 2:
                xPhys = (H @ xnew) / Hs
            if np.sum(xPhys) > volfrac * nelx * nely:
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
    return xPhys.reshape(nely, nelx, order="F"), hist


if __name__ == "__main__":
    import sys

    ft = int(sys.argv[1]) if len(sys.argv) > 1 else 1
    xf, h = top88(ft=ft)
    print(f"ft={ft}: {len(h['compliance'])} iterations, c = {h['compliance'][-1]:.6f}")
