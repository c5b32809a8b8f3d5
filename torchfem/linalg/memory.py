"""How much memory a solve on a structured grid needs, estimated before anything is allocated.

:func:`estimate_memory` models the peak of one :meth:`torchfem.Elasticity.solve` on a
:class:`~torchfem.Grid` and its adjoint (a design-loop step) term by term: the mesh's arrays,
the sparsity pattern with its values and the linear scale map (assembled backends), the
direct factor, the multigrid hierarchy and the vectors and per-cell temporaries. The factor
fill is an ideal nested-dissection count on the grid (George 1973: each separator's columns
are dense over the separator and the earlier separators around its box), scaled by constants
measured against PARDISO (METIS ordering) and SuperLU (minimum degree); every per-entry cost
was calibrated against the peak resident memory of real solves (docs/performance.md has the
table). :func:`available_memory` reads what the machine (or its container) has free.
"""

from __future__ import annotations

import functools
import math
import numbers
import os
from dataclasses import dataclass

from ..errors import TorchFEMError

__all__ = ["MemoryEstimate", "available_memory", "estimate_memory", "format_bytes"]

MiB = 2**20

# ---- calibration: fitted to the peak resident memory of solves + gradients on cantilever grids
# (2D 10k-640k, 3D 2k-410k unknowns, docs/performance.md "Memory"); bytes per counted entry.
#: persistent assembled-path arrays and the backward's temporaries per nonzero of K: the CSR
#: pattern (int64 row and col, int32 copies for SciPy/MKL), values, their gradient −λᵢxⱼ
PATTERN_NNZ_BYTES = 64.0
#: per element-matrix entry (n_cells · kd²): the linear scale map (int64 column, float64 value)
#: and the assembler's scatter slots, with the gradient gathered through them
ELEMENT_ENTRY_BYTES = 40.0
#: PARDISO's nnz(L) over the ideal nested-dissection count (METIS ordering: 0.59-0.79 in 2D,
#: growing slowly with size, 1.0-1.1 in 3D, by PARDISO's own report at 2.6k-640k unknowns)
PARDISO_FILL = {2: 0.8, 3: 1.1}
#: PARDISO's factor bytes per nonzero of L (values and supernodal workspace: 1.13-1.3 × 8 B by
#: its report), plus its symbolic structures per nonzero of K and a fixed workspace
PARDISO_FACTOR_BYTES, PARDISO_SYMBOLIC_BYTES, PARDISO_WORKSPACE = 9.0, 26.0, 20 * MiB
#: SuperLU's nnz(L + U) over the ideal nested-dissection count grows like n^0.2 (minimum
#: degree ordering): this factor times n^0.2 (measured 1.0-1.4 in 2D, 1.3-2.9 in 3D)
SPLU_FILL = {2: 0.2, 3: 0.4}
#: SuperLU's bytes per nonzero of L + U (value and int32 index) and per nonzero of K (the CSC
#: copy it factorizes)
SPLU_FACTOR_BYTES, SPLU_COPY_BYTES = 12.0, 24.0
#: pyamg's smoothed-aggregation hierarchy per nonzero of K
AMG_NNZ_BYTES = 100.0
#: the multigrid's coarse levels per element-matrix entry, by dimension (float64 cells and
#: their float32 copy; in 3D also the Galerkin products' temporaries of 8 children per cell),
#: and its coarsest dense Cholesky per matrix entry
COARSE_ENTRY_BYTES, COARSEST_ENTRY_BYTES = {2: 12.0, 3: 40.0}, 16.0
#: float64 work vectors per load case of CG and the adjoint (x, r, z, p, Ap, flexible z …)
CG_VECTORS = 10
#: gathered element vectors (u_e, K0 u_e, reshaped copies) alive per cell and load case in the
#: matrix-free operator, the V-cycle and the element-wise gradient, in units of kd · 8 bytes
CELL_TEMPORARIES = {2: 9, 3: 5}
#: what the first solve loads: torch's and SciPy's kernels and allocator pools, and for
#: PARDISO the MKL libraries besides
RUNTIME_BYTES, PARDISO_RUNTIME_BYTES = 43 * MiB, 58 * MiB


@dataclass(frozen=True)
class MemoryEstimate:
    """Estimated peak memory of a solve, in bytes, with its parts.

    Attributes
    ----------
    total : sum of the parts (bytes).
    backend : the backend it was estimated for (``"auto"`` resolved).
    n_dofs : unknowns of the grid (fixed ones included).
    mesh : node coordinates, connectivity and dof maps.
    pattern : sparsity pattern, matrix values and their gradient, the linear scale map and the
        backend's copies (0 for the matrix-free multigrid).
    factor : the direct factor L (or L and U) with the solver's workspace (0 for iterative
        backends).
    multigrid : the coarse levels' element matrices and the coarsest dense Cholesky.
    vectors : right-hand sides, solutions, CG and adjoint vectors, per-cell temporaries.
    runtime : libraries the backend loads (MKL).
    """

    total: int
    backend: str
    n_dofs: int
    mesh: int
    pattern: int
    factor: int
    multigrid: int
    vectors: int
    runtime: int

    @property
    def breakdown(self) -> dict[str, int]:
        """The parts in bytes, by name."""
        names = ("mesh", "pattern", "factor", "multigrid", "vectors", "runtime")
        return {name: getattr(self, name) for name in names}

    def fits(self, limit: int | None = None) -> bool:
        """Whether ``total`` is within ``limit`` bytes (default: :func:`available_memory`)."""
        limit = available_memory() if limit is None else int(limit)
        return limit is None or self.total <= limit

    def __str__(self) -> str:
        parts = ", ".join(f"{k} {format_bytes(v)}" for k, v in self.breakdown.items() if v)
        return f"{format_bytes(self.total)} for {self.backend} ({parts})"


def format_bytes(n: float) -> str:
    """``n`` bytes as a short human-readable size, e.g. ``"1.5 GiB"``."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError("unreachable")


def available_memory() -> int | None:
    """Memory this process can still allocate, in bytes: Linux's ``MemAvailable``
    (/proc/meminfo), capped by the container's cgroup limit minus its usage; elsewhere the
    free physical pages (``os.sysconf``); None where neither is known."""
    free = _meminfo_available()
    if free is None:
        try:
            free = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            free = None
    cgroup = _cgroup_headroom()
    if cgroup is not None:
        free = cgroup if free is None else min(free, cgroup)
    return free


def _meminfo_available() -> int | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def _cgroup_headroom() -> int | None:
    """A cgroup memory limit minus current usage (v2, then v1), or None without a limit."""
    for limit_file, usage_file in (
        ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
        (
            "/sys/fs/cgroup/memory/memory.limit_in_bytes",
            "/sys/fs/cgroup/memory/memory.usage_in_bytes",
        ),
    ):
        try:
            with open(limit_file) as f:
                text = f.read().strip()
            if text == "max":
                return None
            limit = int(text)
            if limit >= 2**60:  # v1 writes a huge number for "no limit"
                return None
            with open(usage_file) as f:
                usage = int(f.read().strip())
            return max(limit - usage, 0)
        except (OSError, ValueError):
            continue
    return None


# ---------------------------------------------------------------------------- the estimate
def estimate_memory(
    shape,
    *,
    dim: int | None = None,
    dofs_per_node: int | None = None,
    backend: str = "auto",
    n_cases: int = 1,
    device: str = "cpu",
    coarse_size: int = 3000,
) -> MemoryEstimate:
    """Estimated peak memory of one solve and its adjoint on a structured grid.

    Parameters
    ----------
    shape : cells per axis, 2 or 3 positive integers (a :class:`~torchfem.Grid`'s ``shape``).
    dim : spatial dimension; must equal ``len(shape)`` when given.
    dofs_per_node : unknowns per node (default ``dim``: elasticity).
    backend : ``"auto"`` (resolved as :meth:`torchfem.Elasticity.solve` does on a Grid with one
        material) or ``"pardiso"``, ``"splu"``, ``"cholmod"``, ``"pcg"``, ``"amg"``,
        ``"multigrid"`` (the matrix-free grid path).
    n_cases : load cases solved together.
    device : where the solve runs (off the CPU ``"auto"`` picks the multigrid).
    coarse_size : the multigrid's coarsest-level size (see
        :class:`~torchfem.linalg.GridMultigrid`).

    Returns
    -------
    MemoryEstimate
        Total bytes and the parts. Calibrated within a factor 1.5 of measured peaks (above the
        interpreter's own memory) on 10k-650k unknowns; a direct factor's fill is extrapolated
        from nested dissection beyond.

    Examples
    --------
    >>> from torchfem.linalg import estimate_memory
    >>> est = estimate_memory((200_000, 100_000))   # 4e10 unknowns: far beyond any machine
    >>> est.backend, est.total > 10 * 2**40
    ('pardiso', True)
    >>> est.fits(24 * 2**30)
    False
    """
    dims = _check_shape(shape, dim)
    d = len(dims) if dofs_per_node is None else _positive_int(dofs_per_node, "dofs_per_node")
    n_cases = _positive_int(n_cases, "n_cases")
    coarse_size = _positive_int(coarse_size, "coarse_size")
    nodes = tuple(n + 1 for n in dims)
    n_cells, n_nodes = math.prod(dims), math.prod(nodes)
    n = n_nodes * d
    name = _resolve(backend, n, len(dims), device)
    kd = 2 ** len(dims) * d
    mesh = n_nodes * len(dims) * 8 + n_cells * (2 ** len(dims) + kd) * 8 + n * 2
    vectors = 8 * n_cases * CG_VECTORS * n
    pattern = factor = multigrid = 0.0
    if name == "multigrid":
        multigrid = _multigrid_bytes(dims, d, coarse_size)
        vectors += 8 * n_cases * CELL_TEMPORARIES[len(dims)] * n_cells * kd
    else:
        nnz = d * d * math.prod(3 * c + 1 for c in dims)  # node pairs sharing a cell, × d²
        pattern = PATTERN_NNZ_BYTES * nnz + ELEMENT_ENTRY_BYTES * n_cells * kd * kd
        factor = _factor_bytes(name, nodes, d, n, nnz)
        multigrid = AMG_NNZ_BYTES * nnz if name == "amg" else 0.0
    runtime = PARDISO_RUNTIME_BYTES if name == "pardiso" else RUNTIME_BYTES
    parts = [int(v) for v in (mesh, pattern, factor, multigrid, vectors, runtime)]
    return MemoryEstimate(sum(parts), name, n, *parts)


def _check_shape(shape, dim) -> tuple[int, ...]:
    try:
        dims = tuple(shape)
    except TypeError:
        raise TorchFEMError(f"shape must be 2 or 3 cell counts, got {shape!r}") from None
    if len(dims) not in (2, 3):
        raise TorchFEMError(f"shape must be 2 or 3 cell counts, got {shape!r}")
    dims = tuple(_positive_int(v, "shape entries") for v in dims)
    if dim is not None and dim != len(dims):
        raise TorchFEMError(f"dim = {dim} does not match the {len(dims)} entries of {shape!r}")
    return dims


def _positive_int(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise TorchFEMError(f"{name} must be positive integers, got {value!r}")
    return int(value)


def _resolve(backend: str, n: int, dim: int, device: str) -> str:
    from .backends import _BACKENDS, default_backend

    if backend == "auto":
        return default_backend(n, dim=dim, device=device, structured=True)
    if backend not in _BACKENDS:
        known = ", ".join(sorted(_BACKENDS))
        raise TorchFEMError(f"unknown solver backend {backend!r}; choose 'auto' or {known}")
    return backend


def _factor_bytes(name: str, nodes, d: int, n: int, nnz: int) -> float:
    """The direct factor's bytes: ideal nested-dissection fill, calibrated per solver."""
    dim = len(nodes)
    if name not in ("pardiso", "cholmod", "splu"):
        return 0.0
    fill = d * d * _nested_dissection_fill(tuple(nodes), (0,) * dim, (0,) * dim)
    if name == "splu":
        return SPLU_FACTOR_BYTES * SPLU_FILL[dim] * n**0.2 * fill + SPLU_COPY_BYTES * nnz
    symbolic = PARDISO_SYMBOLIC_BYTES * nnz + PARDISO_WORKSPACE
    return PARDISO_FACTOR_BYTES * PARDISO_FILL[dim] * fill + symbolic


#: boxes of at most this many nodes are eliminated as one dense block
_LEAF = 64


@functools.cache
def _nested_dissection_fill(dims: tuple[int, ...], lo: tuple[int, ...], hi: tuple[int, ...]):
    """nnz of the Cholesky factor (lower triangle, node units) of a box of ``dims`` nodes
    ordered by ideal nested dissection: the middle plane across the longest axis is the
    separator, eliminated after the two halves; its columns are dense over itself and over the
    halo, the nodes of earlier separators on the box's faces (``lo``/``hi`` flag, per axis,
    which faces are separators rather than the domain boundary)."""
    n = math.prod(dims)
    halo = sum(
        (lo[a] + hi[a]) * math.prod(dims[b] for b in range(len(dims)) if b != a)
        for a in range(len(dims))
    )
    if n <= _LEAF or max(dims) < 3:
        return n * (n + 1) / 2 + n * halo
    a = max(range(len(dims)), key=lambda i: dims[i])
    s = n // dims[a]
    first = (dims[a] - 1) // 2
    low = dims[:a] + (first,) + dims[a + 1 :]
    high = dims[:a] + (dims[a] - 1 - first,) + dims[a + 1 :]
    separator = s * (s + 1) / 2 + s * halo
    return (
        separator
        + _nested_dissection_fill(low, lo, hi[:a] + (1,) + hi[a + 1 :])
        + _nested_dissection_fill(high, lo[:a] + (1,) + lo[a + 1 :], hi)
    )


def _multigrid_bytes(dims, d: int, coarse_size: int) -> float:
    """The coarse levels' element matrices and the coarsest level's dense Cholesky, following
    the hierarchy :class:`~torchfem.linalg.GridMultigrid` builds (halve every axis with more
    than one cell until a level has at most ``coarse_size`` dofs)."""
    kd = 2 ** len(dims) * d
    shape, entries = tuple(dims), 0
    while math.prod(n + 1 for n in shape) * d > coarse_size:
        factors = tuple(2 if n > 1 else 1 for n in shape)
        if all(f == 1 for f in factors):
            break
        shape = tuple(-(-n // f) for n, f in zip(shape, factors, strict=True))
        entries += math.prod(shape) * kd * kd
    n_coarse = math.prod(n + 1 for n in shape) * d
    coarse = COARSE_ENTRY_BYTES[len(dims)] * entries
    return coarse + COARSEST_ENTRY_BYTES * n_coarse * n_coarse
