"""Geometric multigrid on a periodic voxel grid (a homogenization unit cell), matrix-free.

The unit cell has n_x·n_y(·n_z) nodes: node i wraps to i mod n along every axis. Every voxel is a
translate of one element matrix ``K0`` times a per-voxel scale, so ``K u`` is a gather, one
(kd × kd) GEMM over all voxels and load cases, and a scatter on the node array
``(dim, *shape, k)`` (component-major, so that a voxel's dofs stack into the GEMM's rows without
a transpose) — the cell's nodes are slices of the array padded by one wrapped layer
(:func:`wrap`), and the scatter adds that layer back (:func:`fold`). In the float32 V-cycle the
gather and GEMM are one convolution with a 2^d kernel instead (faster on the CPU). Coarse levels
are the exact Galerkin operators ``Pᵀ K P`` of periodic trilinear (bilinear) interpolation,
element by element as in :mod:`.hierarchy`: inside a coarse cell the interpolation only involves
that cell's corners, so the local matrices ``P_c`` of :func:`~.structured.local_prolongations`
apply unchanged; they are applied as assembled CSR matrices. Axes are halved while every cell
count is even and at least 4.

The periodic operator is singular: the rigid translations are its null space. No node is fixed
on the fine level; the loads of homogenization are orthogonal to translations (each element
load ``K_e χ⁰`` is), CG then stays in the range, and the solution is defined up to a translation
(which no element energy sees). The coarsest level is solved by dense Cholesky with node 0
pinned, which is exact on consistent right-hand sides; the right-hand side and each
preconditioned residual have their mean (a translation) removed, so CG's search directions stay
in the range. Smoother: the Chebyshev polynomial of :mod:`.smoother`; the cycle runs in float32
inside a float64 flexible CG.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import torch

from ...errors import TorchFEMError, UnderConstrainedError
from ..backends import pcg
from ..pattern import SparsePattern
from .smoother import chebyshev_bounds, chebyshev_smooth
from .structured import corner_offsets, group_children, local_prolongations

__all__ = ["PeriodicMultigrid", "fold", "periodic_gather", "periodic_scatter", "wrap"]


def wrap(u: torch.Tensor, d: int) -> torch.Tensor:
    """Node array (dim, *shape, k) padded by one periodic layer per axis: (dim, *(n + 1), k)."""
    for a in range(1, d + 1):
        u = torch.cat([u, u.narrow(a, 0, 1)], dim=a)
    return u


def fold(y: torch.Tensor, d: int, first: int = 1) -> torch.Tensor:
    """Inverse of :func:`wrap` for sums: (dim, *(n + 1), k) to (dim, *shape, k), the last layer
    of each axis added onto the first; the d spatial axes start at axis ``first``."""
    for a in range(first, first + d):
        n = y.shape[a] - 1
        body = y.narrow(a, 0, n)
        body.narrow(a, 0, 1).add_(y.narrow(a, n, 1))
        y = body
    return y.contiguous()


def _slices(offset, shape):
    return (slice(None),) + tuple(slice(o, o + n) for o, n in zip(offset, shape, strict=True))


def periodic_gather(u: torch.Tensor, shape, offsets) -> torch.Tensor:
    """Cell dofs (kd, n_cells, k) from a periodic node array (dim, *shape, k); the cell dofs
    are node-major (corner, component) as in the element matrices, cells in C order."""
    w = wrap(u, len(shape))
    ue = torch.stack([w[_slices(o, shape)] for o in offsets])  # (nn, dim, *shape, k)
    return ue.reshape(len(offsets) * u.shape[0], math.prod(shape), u.shape[-1])


def periodic_scatter(ye: torch.Tensor, shape, offsets) -> torch.Tensor:
    """Periodic node array (dim, *shape, k): the sum of cell contributions (kd, n_cells, k)."""
    nn = len(offsets)
    dim, k = ye.shape[0] // nn, ye.shape[-1]
    ye = ye.reshape(nn, dim, *shape, k)
    out = ye.new_zeros(dim, *(n + 1 for n in shape), k)
    for c, o in enumerate(offsets):
        out[_slices(o, shape)] += ye[c]
    return fold(out, len(shape))


def _prolong(x: torch.Tensor, axis: int) -> torch.Tensor:
    """Periodic linear interpolation along ``axis`` from nc to 2 nc nodes."""
    nxt = torch.roll(x, -1, dims=axis)
    return torch.stack([x, 0.5 * (x + nxt)], dim=axis + 1).flatten(axis, axis + 1)


def _restrict(y: torch.Tensor, axis: int) -> torch.Tensor:
    """Transpose of :func:`_prolong`: 2 nc nodes to nc."""
    n = y.shape[axis] // 2
    y = y.unflatten(axis, (n, 2))
    even, odd = y.select(axis + 1, 0), y.select(axis + 1, 1)
    return even + 0.5 * (odd + torch.roll(odd, 1, dims=axis))


@dataclass
class PeriodicLevel:
    """One level: ``shape`` cells (= nodes, periodic); element matrices shared (``Ke`` times
    ``scale``) or per cell (``cells`` (n_cells, kd, kd)). Vectors are (dim, *shape, k)."""

    shape: tuple[int, ...]
    dim: int
    offsets: list
    Ke: torch.Tensor | None = None
    scale: torch.Tensor | None = None
    cells: torch.Tensor | None = None
    inv_diag: torch.Tensor | None = None  # (dim, *shape)
    bounds: tuple[float, float] = (0.0, 0.0)
    chol: torch.Tensor | None = None
    pin: torch.Tensor | None = None  # coarsest level: node 0's dofs, pinned
    conv_weight: torch.Tensor | None = None  # Ke as a 2^d convolution, see apply
    csr: torch.Tensor | None = None  # coarse levels: the assembled operator, see assemble

    @property
    def n_dofs(self) -> int:
        return math.prod(self.shape) * self.dim

    @property
    def active(self) -> torch.Tensor:
        """Every dof is active (no identity rows); :func:`.smoother.chebyshev_bounds` reads it."""
        return torch.ones(self.inv_diag.shape, dtype=torch.bool, device=self.inv_diag.device)

    def element_apply(self, ue: torch.Tensor) -> torch.Tensor:
        """K_e u_e for all cells: (kd, n_cells, k) -> (kd, n_cells, k)."""
        kd, m, k = ue.shape
        if self.cells is not None:
            return torch.bmm(self.cells, ue.transpose(0, 1)).transpose(0, 1)
        y = (self.Ke @ ue.reshape(kd, m * k)).reshape(kd, m, k)
        return y.mul_(self.scale[None, :, None])

    def apply(self, u: torch.Tensor) -> torch.Tensor:
        """K u on node arrays (dim, *shape, k)."""
        if self.csr is not None:
            return (self.csr @ u.reshape(self.n_dofs, -1)).reshape(u.shape)
        if self.conv_weight is not None:
            return self._apply_conv(u)
        ue = periodic_gather(u, self.shape, self.offsets)
        return periodic_scatter(self.element_apply(ue), self.shape, self.offsets)

    def assemble(self) -> None:
        """Keep the per-cell matrices also as one sparse CSR matrix: a coarse level's products
        then cost one sparse mat-mat instead of a batch of small (kd × kd) ones (16³ × 6 cases,
        float32, one thread: 0.8 ms against 7.6 ms)."""
        offsets = tuple(map(tuple, self.offsets))
        pattern, slot = _csr_pattern(self.shape, self.dim, offsets, str(self.cells.device))
        values = self.cells.new_zeros(pattern.nnz).index_add_(0, slot, self.cells.reshape(-1))
        self.csr = pattern.torch(values)

    def use_convolution(self) -> None:
        """Apply the shared ``Ke`` as one convolution with a 2^d kernel (kd outputs, dim
        inputs), periodic padding: in float32 on the CPU about twice as fast as the gather and
        GEMM (oneDNN; 32³ × 6 cases, one thread: 16 ms against 30 ms); float64 convolutions
        are slow there, so the float64 operator keeps the GEMM."""
        d, nn = self.dim, len(self.offsets)
        W = self.Ke.new_zeros(nn * d, d, *(2,) * d)
        for c, o in enumerate(self.offsets):
            W[(slice(None), slice(None), *o)] = self.Ke[:, c * d : (c + 1) * d]
        self.conv_weight = W

    def _apply_conv(self, u: torch.Tensor) -> torch.Tensor:
        d, shape = self.dim, self.shape
        x = torch.nn.functional.pad(u.movedim(-1, 0), (0, 1) * d, mode="circular")
        conv = getattr(torch.nn.functional, f"conv{d}d")
        y = conv(x, self.conv_weight) * self.scale.reshape(shape)  # (k, kd, *shape)
        out = y.new_zeros(y.shape[0], d, *(n + 1 for n in shape))
        for c, o in enumerate(self.offsets):
            out[(slice(None), *_slices(o, shape))] += y[:, c * d : (c + 1) * d]
        return fold(out, d, first=2).movedim(0, -1)

    def finish(self) -> None:
        if self.cells is not None:
            de = torch.diagonal(self.cells, dim1=1, dim2=2).T
        else:
            de = torch.diagonal(self.Ke)[:, None] * self.scale[None, :]
        diag = periodic_scatter(de[..., None], self.shape, self.offsets)[..., 0]
        if not (diag > 0).all():
            raise UnderConstrainedError("periodic multigrid: a dof has no stiffness")
        self.inv_diag = 1.0 / diag

    def to(self, dtype) -> PeriodicLevel:
        c = {
            k: (None if getattr(self, k) is None else getattr(self, k).to(dtype))
            for k in ("Ke", "scale", "cells", "inv_diag", "chol")
        }
        new = PeriodicLevel(
            self.shape, self.dim, self.offsets, bounds=self.bounds, pin=self.pin, **c
        )
        if self.csr is not None:
            new.assemble()
        return new


@functools.lru_cache(maxsize=16)
def _csr_pattern(shape, dim, offsets, device: str) -> tuple[SparsePattern, torch.Tensor]:
    """The CSR pattern of a periodic grid's operator and the slot of every element-matrix entry
    (C order over cells, rows, columns), kept per shape."""
    n = math.prod(shape) * dim
    ids = torch.arange(n, device=device).reshape(dim, *shape, 1)
    dofs = periodic_gather(ids, shape, [list(o) for o in offsets])[..., 0].T  # (m, kd)
    kd = dofs.shape[1]
    lin = (dofs[:, :, None] * n + dofs[:, None, :]).reshape(-1)
    uniq, slot = torch.unique(lin, return_inverse=True)  # sorted: row-major
    rows, col = uniq // n, uniq % n
    crow = torch.zeros(n + 1, dtype=torch.long, device=device)
    crow[1:] = torch.cumsum(torch.bincount(rows, minlength=n), 0)
    return SparsePattern(crow, col, rows, n), slot.reshape(dofs.shape[0] * kd * kd)


def _coarsen(lvl: PeriodicLevel, P: torch.Tensor) -> PeriodicLevel:
    factors = (2,) * lvl.dim
    nch, kd = P.shape[0], P.shape[1]
    if lvl.Ke is not None:
        M = (P.transpose(1, 2) @ lvl.Ke @ P).reshape(nch, kd * kd)
        s = group_children(lvl.scale[:, None], lvl.shape, factors)[..., 0]  # (mc, nch)
        Kc = (s @ M).reshape(-1, kd, kd)
    else:
        Kch = group_children(lvl.cells, lvl.shape, factors)  # (mc, nch, kd, kd)
        Kc = torch.einsum("cba,mcbd,cde->mae", P, Kch, P)
    Kc = 0.5 * (Kc + Kc.transpose(1, 2))
    new = PeriodicLevel(tuple(n // 2 for n in lvl.shape), lvl.dim, lvl.offsets, cells=Kc)
    new.finish()
    new.assemble()
    return new


def _factor_pinned(lvl: PeriodicLevel) -> None:
    """Dense Cholesky of the level with node 0 pinned (its rows and columns the identity)."""
    n, N = lvl.n_dofs, math.prod(lvl.shape)
    Ke = lvl.cells if lvl.cells is not None else lvl.scale[:, None, None] * lvl.Ke
    ids = torch.arange(n, device=Ke.device).reshape(lvl.dim, *lvl.shape, 1)
    dofs = periodic_gather(ids, lvl.shape, lvl.offsets)[..., 0].T  # (m, kd)
    kd = dofs.shape[1]
    A = Ke.new_zeros(n, n)
    A.index_put_(
        (
            dofs[:, :, None].expand(-1, -1, kd).reshape(-1),
            dofs[:, None, :].expand(-1, kd, -1).reshape(-1),
        ),
        Ke.reshape(-1),
        accumulate=True,
    )
    pin = torch.arange(lvl.dim, device=A.device) * N  # node 0's dofs
    A[pin, :] = 0.0
    A[:, pin] = 0.0
    A[pin, pin] = 1.0
    L, err = torch.linalg.cholesky_ex(A.double())
    if int(err) != 0:
        raise UnderConstrainedError("periodic multigrid: the coarsest operator is singular")
    lvl.chol = L
    lvl.pin = pin


class PeriodicMultigrid:
    """Multigrid-preconditioned CG for K χ = f on a periodic voxel grid.

    Parameters
    ----------
    element : the voxel's :class:`~torchfem.elements.Element` (Quad4 or Hexa8).
    shape : voxels per axis (the coarsening halves them while all are even and at least 4).
    Ke : (kd, kd) element matrix of a unit-scale voxel, with ``scale`` (n_cells,) per voxel,
        voxels in C order over ``shape``.
    precision : dtype of the cycle (float32 by default; the CG runs in ``Ke``'s dtype).
    coarse_size : coarsening stops at this many dofs or fewer; the coarsest level is dense.
    degree : Chebyshev smoother degree.

    Vectors are node arrays (dim, *shape, k): component-major, nodes in C order.
    """

    #: the largest coarsest level (dofs) factored densely; above it no multigrid is built
    MAX_COARSE = 6000

    def __init__(
        self,
        element,
        shape,
        Ke: torch.Tensor,
        scale: torch.Tensor,
        *,
        precision: torch.dtype | None = torch.float32,
        coarse_size: int = 1500,
        degree: int = 2,
    ):
        self.shape = tuple(int(n) for n in shape)
        self.dim = len(self.shape)
        self.degree = int(degree)
        self.offsets = corner_offsets(element)
        fine = PeriodicLevel(
            self.shape, self.dim, self.offsets, Ke=Ke.detach(), scale=scale.detach().to(Ke.dtype)
        )
        fine.finish()
        levels = [fine]
        P = local_prolongations(element, (2,) * self.dim).to(Ke)
        while levels[-1].n_dofs > coarse_size and coarsenable(levels[-1].shape):
            levels.append(_coarsen(levels[-1], P))
        if levels[-1].n_dofs > self.MAX_COARSE:
            raise TorchFEMError(
                f"periodic multigrid: {self.shape} voxels coarsen only to {levels[-1].shape} "
                f"({levels[-1].n_dofs} dofs, more than {self.MAX_COARSE} to factor densely); "
                "use cell counts with more factors of 2"
            )
        _factor_pinned(levels[-1])
        for lvl in levels[:-1]:
            lvl.bounds = chebyshev_bounds(lvl, Ke.dtype)
        self.dtype = Ke.dtype
        self.precision = precision or Ke.dtype
        self.fine = fine
        self.levels = [
            lvl if self.precision == self.dtype else lvl.to(self.precision) for lvl in levels
        ]
        if self.precision == torch.float32 and len(self.levels) > 1:
            self.levels[0].use_convolution()
        self.info: dict = {"levels": len(levels), "shapes": [lvl.shape for lvl in levels]}

    def _cycle(self, i: int, b: torch.Tensor) -> torch.Tensor:
        lvl = self.levels[i]
        if i == len(self.levels) - 1:
            rhs = b.reshape(-1, b.shape[-1]).clone()
            rhs[lvl.pin] = 0.0
            x = torch.cholesky_solve(rhs.to(lvl.chol.dtype), lvl.chol).to(b.dtype)
            return x.reshape(b.shape)
        x = chebyshev_smooth(lvl, b, None, self.degree)
        r = b - lvl.apply(x)
        for a in range(1, self.dim + 1):
            r = _restrict(r, a)
        xc = self._cycle(i + 1, r)
        for a in range(1, self.dim + 1):
            xc = _prolong(xc, a)
        return chebyshev_smooth(lvl, b, x + xc, self.degree)

    def _nodes(self, x: torch.Tensor) -> torch.Tensor:
        return x.reshape(self.dim, *self.shape, x.shape[-1])

    def matvec(self, x: torch.Tensor) -> torch.Tensor:
        """K x on (n_dofs, k) in the node-array order flattened."""
        return self.fine.apply(self._nodes(x)).reshape(x.shape)

    def precondition(self, r: torch.Tensor) -> torch.Tensor:
        """One V-cycle, then the translations projected out: the cycle's coarse solve
        leaves an arbitrary translation in z, which would make CG's search directions nearly
        null on high-contrast cells (pᵀAp lost to round-off)."""
        z = self._cycle(0, self._nodes(r).to(self.precision)).to(r.dtype)
        z = z - z.mean(dim=tuple(range(1, self.dim + 1)), keepdim=True)
        return z.reshape(r.shape)

    def solve(self, b: torch.Tensor, *, rtol: float = 1e-8, max_iter: int = 500) -> torch.Tensor:
        """χ (dim, *shape, k) with K χ = b for node arrays ``b`` (dim, *shape, k); ``b``'s
        translation part (round-off of an assembled load) is removed first, since K has no
        range there. χ is defined up to a translation."""
        b = b - b.mean(dim=tuple(range(1, self.dim + 1)), keepdim=True)
        x = pcg(
            self.matvec,
            b.reshape(-1, b.shape[-1]),
            self.precondition,
            rtol=rtol,
            max_iter=max_iter,
            name="periodic multigrid",
            info=self.info,
            flexible=True,
        )
        return self._nodes(x)


def coarsenable(shape) -> bool:
    """Whether a periodic grid halves: every cell count even and at least 4."""
    return all(n % 2 == 0 and n >= 4 for n in shape)
