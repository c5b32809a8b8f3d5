"""Operators on structured node arrays: cell gathers and scatters, and the transfers between a
grid and its coarsening.

Node arrays are ``(*node_shape, dim, k)``; a cell's nodes are slices of that array shifted by
the element's corner offsets, so no index arrays are needed. Prolongation is linear along each
coarsened axis (trilinear in 3D, bilinear in 2D); restriction is its transpose.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import torch

__all__ = ["gather", "local_prolongations", "scatter"]


def corner_offsets(element) -> list[tuple[int, ...]]:
    """Node offsets (0/1 per axis) of the element's corners in its reference order."""
    return [tuple(int(v) for v in (r + 1) // 2) for r in np.asarray(element.ref_nodes)]


def _slices(offset, shape):
    return tuple(slice(o, o + n) for o, n in zip(offset, shape, strict=True))


def gather(u: torch.Tensor, shape, offsets) -> torch.Tensor:
    """Cell dofs (n_cells, kd, k) from a node array ``u`` (*node_shape, dim, k)."""
    d = len(shape)
    ue = torch.stack([u[_slices(o, shape)] for o in offsets], dim=d)  # (*shape, nn, dim, k)
    return ue.reshape(math.prod(shape), len(offsets) * u.shape[-2], u.shape[-1])


def scatter(ye: torch.Tensor, shape, offsets, dim: int, out: torch.Tensor | None = None):
    """Node array (*node_shape, dim, k): the sum of cell contributions ``ye`` (n_cells, kd, k),
    added into ``out`` when given (a view of a larger node array, e.g. one slab of it)."""
    k = ye.shape[-1]
    ye = ye.reshape(*shape, len(offsets), dim, k)
    if out is None:
        out = ye.new_zeros(*(n + 1 for n in shape), dim, k)
    d = len(shape)
    for c, o in enumerate(offsets):
        out[_slices(o, shape)] += ye.select(d, c)
    return out


def prolong_axis(x: torch.Tensor, axis: int, n_fine: int) -> torch.Tensor:
    """Linear interpolation along ``axis`` from nc to 2 nc − 1 nodes, cropped to ``n_fine``."""
    nc = x.shape[axis]
    shape = list(x.shape)
    shape[axis] = 2 * nc - 1
    out = x.new_empty(shape)
    even = [slice(None)] * x.dim()
    even[axis] = slice(0, None, 2)
    odd = [slice(None)] * x.dim()
    odd[axis] = slice(1, None, 2)
    out[tuple(even)] = x
    out[tuple(odd)] = 0.5 * (x.narrow(axis, 0, nc - 1) + x.narrow(axis, 1, nc - 1))
    return out.narrow(axis, 0, n_fine)


def restrict_axis(y: torch.Tensor, axis: int, n_coarse: int) -> torch.Tensor:
    """Transpose of :func:`prolong_axis`."""
    n_pad = 2 * n_coarse - 1
    if y.shape[axis] < n_pad:
        pad = list(y.shape)
        pad[axis] = n_pad - y.shape[axis]
        y = torch.cat([y, y.new_zeros(pad)], dim=axis)
    idx = [slice(None)] * y.dim()
    idx[axis] = slice(0, None, 2)
    x = y[tuple(idx)].clone()
    idx[axis] = slice(1, None, 2)
    half = 0.5 * y[tuple(idx)]
    x.narrow(axis, 0, n_coarse - 1).add_(half)
    x.narrow(axis, 1, n_coarse - 1).add_(half)
    return x


def local_prolongations(element, factors) -> torch.Tensor:
    """Local prolongation matrices (n_children, kd, kd) from a coarse cell's dofs to each
    child's dofs, children in C order over ``factors`` (1 or 2 per axis)."""
    ref = np.asarray(element.ref_nodes, dtype=float)
    d = ref.shape[1]
    mats = []
    for child in itertools.product(*(range(f) for f in factors)):
        xi = np.stack(
            [
                -1 + (2.0 / f) * (c + (ref[:, a] + 1) / 2)
                for a, (c, f) in enumerate(zip(child, factors, strict=True))
            ],
            axis=1,
        )
        N = element.shape(xi)  # (fine nodes, coarse nodes)
        mats.append(np.kron(N, np.eye(d)))
    return torch.as_tensor(np.stack(mats))


def coarse_shape(shape, factors) -> tuple[int, ...]:
    """Cells per axis after coarsening by ``factors``; an odd count rounds up (void padding)."""
    return tuple(-(-n // f) for n, f in zip(shape, factors, strict=True))


def group_children(x: torch.Tensor, shape, factors) -> torch.Tensor:
    """Per-cell data (n_cells, *rest) to (n_coarse, n_children, *rest), padding odd axes with
    zeros (void cells)."""
    d = len(shape)
    rest = x.shape[1:]
    coarse = coarse_shape(shape, factors)
    x = x.reshape(*shape, *rest)
    pad = [c * f - n for c, f, n in zip(coarse, factors, shape, strict=True)]
    if any(pad):
        full = x.new_zeros(*(c * f for c, f in zip(coarse, factors, strict=True)), *rest)
        full[tuple(slice(0, n) for n in shape)] = x
        x = full
    x = x.reshape(*itertools.chain(*zip(coarse, factors, strict=True)), *rest)
    perm = [2 * a for a in range(d)] + [2 * a + 1 for a in range(d)]
    perm += list(range(2 * d, 2 * d + len(rest)))
    return x.permute(perm).reshape(math.prod(coarse), math.prod(factors), *rest)


def parent_child(cells: torch.Tensor, shape, factors) -> tuple[torch.Tensor, torch.Tensor]:
    """For fine cell indices ``cells`` (C order over ``shape``): the coarse cell each lies in
    and its child index there (C order over ``factors``), as :func:`group_children` orders."""
    idx = []
    rem = cells
    for n in reversed(shape):
        idx.append(rem % n)
        rem = rem // n
    idx = idx[::-1]
    coarse = coarse_shape(shape, factors)
    parent = torch.zeros_like(cells)
    child = torch.zeros_like(cells)
    for i, f, c in zip(idx, factors, coarse, strict=True):
        parent = parent * c + i // f
        child = child * f + i % f
    return parent, child
