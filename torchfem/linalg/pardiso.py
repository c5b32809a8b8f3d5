"""Sparse Cholesky by Intel MKL PARDISO with the symbolic analysis kept per sparsity pattern.

PARDISO works in phases: 11 (fill-reducing ordering and symbolic factorization; depends on the
sparsity pattern only), 22 (numeric factorization), 33 (forward and back substitution). A design
loop changes the values of K, never its pattern, so :class:`PardisoCholesky` runs phase 11 once and
every new matrix costs phase 22 only. The MKL library comes with ``pypardiso`` (its dependency);
it is called through ctypes directly, so that the phases, the thread count and the 1-based index
arrays (built once) are under our control.

:func:`pooled` hands out analysed solvers per :class:`~torchfem.linalg.SparsePattern`: a solver
returns to its pattern's pool when its last user drops it, and the next factorization of the same
pattern reuses its analysis. The ``pardiso`` backend of :func:`torchfem.linalg.factorize` uses it.
"""

from __future__ import annotations

import ctypes
import os
import sys
import threading
import time
import weakref
from ctypes.util import find_library

import numpy as np
import torch

from ..errors import TorchFEMError, UnderConstrainedError

__all__ = ["PardisoCholesky", "SERIAL_BELOW", "pooled"]

# Below this many unknowns PARDISO runs single-threaded by default: on small systems its threads
# wait for each other (and for a busy machine's cores) longer than they compute. Measured on the
# 2-core machine (designs/material/direct.py): a 2.5k-dof factorization took 8 ms on one thread
# and 25-130 ms on two.
SERIAL_BELOW = 20_000

_ERRORS = {
    -1: "input inconsistent",
    -2: "not enough memory",
    -3: "reordering problem",
    -4: "zero pivot, numerical factorization or iterative refinement problem",
    -5: "unclassified (internal) error",
    -6: "reordering failed",
    -7: "diagonal matrix is singular",
    -8: "32-bit integer overflow problem",
    -9: "not enough memory for out-of-core solver",
    -10: "error opening out-of-core files",
    -11: "read/write error with out-of-core files",
}

_LIB = None
_LIB_LOCK = threading.Lock()


def _mkl_candidates() -> list[str]:
    """Where libmkl_rt may be: ``PYPARDISO_MKL_RT`` alone if set (as pypardiso honours it),
    else the environment's own lib directory (pip's ``mkl`` wheel puts it there), then the
    linker's search path."""
    path = os.environ.get("PYPARDISO_MKL_RT")
    if path:
        return [path]
    import glob

    found = sorted(glob.glob(f"{sys.prefix}/lib/libmkl_rt.so*"), key=len)
    system = find_library("mkl_rt")
    return found + ([system] if system else [])


def _mkl():
    """The MKL runtime library (the one pypardiso uses), loaded once: the first candidate that
    opens and exports PARDISO. Raises :class:`~torchfem.TorchFEMError` naming what was tried."""
    global _LIB
    with _LIB_LOCK:
        if _LIB is not None:
            return _LIB
        tried = []
        for path in _mkl_candidates():
            try:
                lib = ctypes.CDLL(path)
                lib.pardiso, lib.MKL_Set_Num_Threads_Local  # noqa: B018 (the symbols exist)
                break
            except (OSError, AttributeError) as exc:
                tried.append(f"{path}: {exc}")
        else:
            where = "; ".join(tried) if tried else "no libmkl_rt in sys.prefix/lib or on the path"
            raise TorchFEMError(
                f"MKL PARDISO does not load ({where}): pip install pypardiso, or set "
                "PYPARDISO_MKL_RT to the path of libmkl_rt"
            )
        i32p = ctypes.POINTER(ctypes.c_int32)
        lib.pardiso.argtypes = [
            ctypes.POINTER(ctypes.c_int64),  # pt (handle, 64 pointers)
            i32p,  # maxfct
            i32p,  # mnum
            i32p,  # mtype
            i32p,  # phase
            i32p,  # n
            ctypes.c_void_p,  # a
            i32p,  # ia
            i32p,  # ja
            i32p,  # perm
            i32p,  # nrhs
            i32p,  # iparm
            i32p,  # msglvl
            ctypes.c_void_p,  # b
            ctypes.c_void_p,  # x
            i32p,  # error
        ]
        lib.pardiso.restype = None
        lib.MKL_Set_Num_Threads_Local.argtypes = [ctypes.c_int]
        lib.MKL_Set_Num_Threads_Local.restype = ctypes.c_int
        _LIB = lib
        return lib


def _release(lib, pt, n) -> None:
    """Phase −1: free every buffer of the handle ``pt`` (called by the finalizer)."""
    if not pt.any():
        return
    one = ctypes.c_int32(1)
    mtype = ctypes.c_int32(2)
    phase = ctypes.c_int32(-1)
    nn = ctypes.c_int32(n)
    dummy = np.zeros(1, dtype=np.int32)
    iparm = np.zeros(64, dtype=np.int32)
    err = ctypes.c_int32(0)
    p = dummy.ctypes.data_as(ctypes.POINTER(ctypes.c_int32))
    lib.pardiso(
        pt.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)),
        ctypes.byref(one),
        ctypes.byref(one),
        ctypes.byref(mtype),
        ctypes.byref(phase),
        ctypes.byref(nn),
        None,
        p,
        p,
        p,
        ctypes.byref(one),
        iparm.ctypes.data_as(ctypes.POINTER(ctypes.c_int32)),
        ctypes.byref(ctypes.c_int32(0)),
        None,
        None,
        ctypes.byref(err),
    )
    pt[:] = 0


class PardisoCholesky:
    """Symmetric positive definite sparse solver (PARDISO, ``mtype=2``) for one sparsity pattern:
    the symbolic analysis once, a numeric factorization per :meth:`factor` call.

    Parameters
    ----------
    indptr : (n + 1,) CSR row pointers of the **upper triangle** (diagonal included).
    indices : (nnz,) CSR column indices of the upper triangle, sorted within each row.
    threads : MKL threads during the calls; None: 1 below :data:`SERIAL_BELOW` unknowns, else
        MKL's own choice.
    ordering : fill-reducing ordering, ``"metis"`` (nested dissection), ``"parallel-metis"`` or
        ``"amd"`` (minimum degree); None: ``"amd"`` below :data:`SERIAL_BELOW` unknowns, else
        ``"metis"``. Measured here on grids with random moduli (factor time, one / two threads):
        2D 125k unknowns 0.34 / 0.20 s with AMD, 0.18 / 0.11 s with METIS, 0.13 s with parallel
        METIS on two; 3D 27k unknowns 0.73 / 0.51 s with AMD, 0.32 / 0.22 s with METIS. Below
        20k unknowns AMD's cheaper analysis wins and the factor times are within 30 %.

    Attributes
    ----------
    n : unknowns. ``factorizations`` : numeric factorizations so far.
    timings : cumulated wall seconds of ``analysis``, ``factor`` and ``solve``.

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> A = sp.csr_matrix(np.array([[4.0, 1.0], [0.0, 3.0]]))  # upper triangle of [[4,1],[1,3]]
    >>> chol = PardisoCholesky(A.indptr, A.indices)
    >>> chol.factor(A.data)
    >>> np.round(chol.solve(np.array([1.0, 2.0])), 4)
    array([0.0909, 0.6364])
    """

    def __init__(self, indptr, indices, *, threads: int | None = None, ordering: str | None = None):
        indptr = np.asarray(indptr)
        indices = np.asarray(indices)
        self.n = len(indptr) - 1
        self.nnz = len(indices)
        if self.n < 1 or int(indptr[-1]) != self.nnz:
            raise TorchFEMError(
                f"bad CSR structure: indptr ends at {int(indptr[-1])}, {self.nnz} indices"
            )
        if self.nnz >= 2**31:
            raise TorchFEMError(f"{self.nnz} nonzeros exceed PARDISO's 32-bit indices")
        rows = np.repeat(np.arange(self.n), np.diff(indptr))
        if (indices < rows).any():
            raise TorchFEMError("PardisoCholesky needs the upper triangle (column >= row)")
        if self.nnz and (np.diff(indices.astype(np.int64)) <= 0)[np.diff(rows) == 0].any():
            raise TorchFEMError("PardisoCholesky needs sorted, unique column indices per row")
        if (np.diff(indptr) == 0).any():
            raise UnderConstrainedError("matrix has an empty row: it is singular")
        self._ia = (indptr + 1).astype(np.int32)  # PARDISO's default is 1-based indexing
        self._ja = (indices + 1).astype(np.int32)
        self.threads = (1 if self.n < SERIAL_BELOW else 0) if threads is None else int(threads)
        if ordering is None:
            ordering = "amd" if self.n < SERIAL_BELOW else "metis"
        codes = {"amd": 0, "metis": 2, "parallel-metis": 3}
        if ordering not in codes:
            raise TorchFEMError(f"ordering must be one of {sorted(codes)}, got {ordering!r}")
        self.ordering = ordering
        self._lib = _mkl()
        self._pt = np.zeros(64, dtype=np.int64)
        self._iparm = np.zeros(64, dtype=np.int32)
        self._iparm[0] = 1  # the values below, not MKL's defaults
        self._iparm[1] = codes[ordering]
        self._iparm[7] = 0  # no iterative refinement: SPD Cholesky is backward stable
        self._values = None
        self.analysed = False
        self.factorizations = 0
        self.timings = {"analysis": 0.0, "factor": 0.0, "solve": 0.0}
        self._finalizer = weakref.finalize(self, _release, self._lib, self._pt, self.n)

    @classmethod
    def from_pattern(cls, pattern, **options) -> PardisoCholesky:
        """A solver for the symmetric matrices on ``pattern`` (a full CSR
        :class:`~torchfem.linalg.SparsePattern`); :meth:`factor` then takes the pattern's
        (nnz,) values and keeps their upper triangle."""
        indptr, indices, slots = pattern.upper_triangle
        self = cls(indptr, indices, **options)
        self._slots = slots
        self._full_nnz = pattern.nnz
        return self

    # ------------------------------------------------------------------ calls
    def _call(self, phase: int, values, b=None) -> np.ndarray | None:
        nrhs = 1 if b is None or b.ndim == 1 else b.shape[1]
        x = None if b is None else np.zeros_like(b)
        err = ctypes.c_int32(0)
        one = ctypes.c_int32(1)
        i32p = ctypes.POINTER(ctypes.c_int32)
        previous = self._lib.MKL_Set_Num_Threads_Local(self.threads) if self.threads else None
        try:
            self._lib.pardiso(
                self._pt.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)),
                ctypes.byref(one),
                ctypes.byref(one),
                ctypes.byref(ctypes.c_int32(2)),  # real symmetric positive definite
                ctypes.byref(ctypes.c_int32(phase)),
                ctypes.byref(ctypes.c_int32(self.n)),
                values.ctypes.data,
                self._ia.ctypes.data_as(i32p),
                self._ja.ctypes.data_as(i32p),
                None,
                ctypes.byref(ctypes.c_int32(nrhs)),
                self._iparm.ctypes.data_as(i32p),
                ctypes.byref(ctypes.c_int32(0)),
                None if b is None else b.ctypes.data,
                None if x is None else x.ctypes.data,
                ctypes.byref(err),
            )
        finally:
            if previous is not None:
                self._lib.MKL_Set_Num_Threads_Local(previous)
        if err.value != 0:
            msg = _ERRORS.get(err.value, "unknown error")
            if err.value in (-4, -7):
                raise UnderConstrainedError(
                    f"PARDISO: the matrix is not positive definite ({msg}); the structure may be "
                    "under-constrained"
                )
            raise TorchFEMError(f"PARDISO phase {phase} failed with error {err.value}: {msg}")
        return x

    def analyse(self) -> None:
        """Phase 11 (ordering and symbolic factorization); :meth:`factor` runs it when needed."""
        if self.analysed:
            return
        t0 = time.perf_counter()
        self._call(11, np.ones(self.nnz))  # the values are not read in this phase
        self.timings["analysis"] += time.perf_counter() - t0
        self.analysed = True

    def factor(self, values, *, check: bool = True) -> None:
        """Numeric factorization (phase 22) of the matrix with these values: (nnz,) on the
        upper-triangle structure, or on the full pattern for :meth:`from_pattern`. numpy or
        torch; copied, so the caller may change them afterwards. ``check=False`` skips the
        NaN/inf check for callers that made it already."""
        if isinstance(values, torch.Tensor):
            values = values.detach().cpu().numpy()
        values = np.asarray(values, dtype=np.float64)
        expected = getattr(self, "_full_nnz", self.nnz)
        if values.shape != (expected,):
            raise TorchFEMError(f"expected ({expected},) matrix values, got {values.shape}")
        if check and not np.isfinite(values).all():
            raise TorchFEMError("matrix has NaN or inf entries: check the design parameters")
        slots = getattr(self, "_slots", None)
        values = np.ascontiguousarray(values[slots] if slots is not None else values)
        self.analyse()
        t0 = time.perf_counter()
        self._values = None
        self._call(22, values)
        self._values = values
        self.factorizations += 1
        self.timings["factor"] += time.perf_counter() - t0

    def solve(self, b):
        """K⁻¹ b for (n,) or (n, k) ``b`` (numpy, or torch: returned in its dtype and device)."""
        if self._values is None:
            raise TorchFEMError("PardisoCholesky.solve before factor")
        like = b if isinstance(b, torch.Tensor) else None
        arr = b.detach().cpu().double().numpy() if like is not None else np.asarray(b, float)
        if arr.shape[0] != self.n:
            raise TorchFEMError(f"right-hand side has {arr.shape[0]} rows, matrix has {self.n}")
        t0 = time.perf_counter()
        x = self._call(33, self._values, np.asfortranarray(arr))
        self.timings["solve"] += time.perf_counter() - t0
        if not np.isfinite(x).all():
            raise UnderConstrainedError("PARDISO solve produced non-finite values")
        x = np.ascontiguousarray(x)
        return x if like is None else torch.from_numpy(x).to(dtype=like.dtype, device=like.device)


# ---------------------------------------------------------------------------- pool
_POOLS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_POOL_LOCK = threading.Lock()


def _give_back(pool: list, chol: PardisoCholesky) -> None:
    # one analysed solver per pattern is enough for a design loop (one live factorization at a
    # time); more would keep their factors' memory for nothing
    with _POOL_LOCK:
        if not pool:
            pool.append(chol)


class _Lease:
    """A pooled solver in use; it goes back to its pattern's pool when this is dropped."""

    def __init__(self, chol: PardisoCholesky, pool: list):
        self.chol = chol
        weakref.finalize(self, _give_back, pool, chol)

    def solve(self, b):
        return self.chol.solve(b)


def pooled(pattern, values, *, check: bool = True, **options) -> _Lease:
    """A factorization of the matrix (pattern, values) whose solver reuses the symbolic analysis
    of an earlier, released solver on the same pattern. Keep the returned object as long as its
    ``solve`` is needed (e.g. until the backward pass); dropping it returns the solver.
    ``check=False`` skips the NaN/inf check of the values (see :meth:`PardisoCholesky.factor`)."""
    with _POOL_LOCK:
        pool = _POOLS.setdefault(pattern, [])
        chol = pool.pop() if pool else None
    if chol is None:
        chol = PardisoCholesky.from_pattern(pattern, **options)
    chol.factor(values, check=check)
    return _Lease(chol, pool)
