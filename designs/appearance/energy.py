"""The appearance energy of Martínez et al. 2015, eq. (2), and its ε-regularized form.

Notation (their §3.2): the neighbourhood size is ``N = 2δ + 1``; each grid cell ``c`` has a best
matching exemplar coordinate ``m(c)``; ``z_c^e = I[m(c) + (e − c)]`` is the value the
neighbourhood matched at ``c`` asks of cell ``e``. The energy sums, over every cell ``e`` and
every cell ``c`` of the grid with ``‖c − e‖∞ ≤ δ``,

    A(x)  = Σ |x_e − z_c^e|^r                      (eq. 2, r = 1.2)
    Ã(x)  = Σ ((x_e − z_c^e)² + ε)^{r/2}           (regularized, differentiable everywhere)
    ∂Ã/∂x_e = Σ_c r (x_e − z_c^e) ((x_e − z_c^e)² + ε)^{r/2 − 1}

Pairs whose cell ``e`` falls outside the grid are left out. Two implementations:

* :func:`appearance_energy` works on the (n_cells, N²) targets from :func:`target_patches`
  (unfold/gather) and holds for any grey-level exemplar;
* :func:`binary_appearance_energy` uses the fact that the paper's exemplar is black and white:
  then each cell only needs how many of its terms ask for solid (``n1``) and for void (``n0``),
  ``Ã = Σ_e n1_e φ(x_e − 1) + n0_e φ(x_e)``, which :func:`match_counts` computes once per
  matching with ``N²`` shifted additions (what ``fold`` does). Both are plain torch, so
  autograd gives the gradient.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from torchfem.errors import TorchFEMError

__all__ = [
    "appearance_energy",
    "appearance_gradient",
    "binary_appearance_energy",
    "exemplar_patches",
    "match_counts",
    "neighbourhood_patches",
    "target_patches",
]


def _check_delta(delta: int) -> int:
    delta = int(delta)
    if delta < 1:
        raise TorchFEMError(f"neighbourhood half-size δ must be ≥ 1, got {delta}")
    return delta


def neighbourhood_patches(field: torch.Tensor, delta: int):
    """The (2δ+1)² neighbourhood of every cell of a 2D field.

    Parameters
    ----------
    field : (a, b) values per cell, indexed ``[ix, iy]``.
    delta : neighbourhood half-size δ.

    Returns
    -------
    values : (a·b, N²) values at ``c + o`` (0 outside the field); rows in cell order, columns in
        offset order ``o = (k // N − δ, k % N − δ)``.
    valid : (a·b, N²) bool, whether ``c + o`` lies inside the field.
    """
    delta = _check_delta(delta)
    v = _windows(field, delta)
    ones = torch.ones(field.shape, dtype=torch.uint8, device=field.device)
    valid = _windows(ones, delta) > 0
    return v, valid


def _windows(field: torch.Tensor, delta: int) -> torch.Tensor:
    """(a·b, N²) zero-padded neighbourhoods: the same values and order as ``F.unfold`` (then
    transposed), written in one pass from a strided view instead of unfold's copy and the
    transpose's second one."""
    N = 2 * delta + 1
    padded = F.pad(field, (delta, delta, delta, delta))
    return padded.unfold(0, N, 1).unfold(1, N, 1).reshape(-1, N * N)


def exemplar_patches(exemplar: torch.Tensor, delta: int, dtype=None) -> torch.Tensor:
    """Every full (2δ+1)² neighbourhood of the exemplar, (n_centers, N²).

    Row ``p`` is the neighbourhood centred at pixel ``(δ + p // (b − 2δ), δ + p % (b − 2δ))`` of
    an (a, b) exemplar; columns use the offset order of :func:`neighbourhood_patches`.
    """
    delta = _check_delta(delta)
    N = 2 * delta + 1
    a, b = exemplar.shape
    if a < N or b < N:
        raise TorchFEMError(
            f"exemplar {a}x{b} is smaller than the {N}x{N} neighbourhood; use a larger exemplar "
            "or a smaller neighbourhood"
        )
    ex = exemplar.to(dtype or exemplar.dtype)
    return F.unfold(ex[None, None], N)[0].T.contiguous()


def center_index(matches: torch.Tensor, exemplar_shape, delta: int) -> torch.Tensor:
    """Row of :func:`exemplar_patches` for matches (n, 2) given as exemplar centre pixels."""
    nb = exemplar_shape[1] - 2 * delta
    return (matches[:, 0] - delta) * nb + (matches[:, 1] - delta)


def target_patches(exemplar: torch.Tensor, matches: torch.Tensor, delta: int) -> torch.Tensor:
    """``z`` values: row ``c`` holds ``I[m(c) + o]`` for every offset ``o``, (n_cells, N²)."""
    P = exemplar_patches(exemplar, delta)
    return P[center_index(matches, exemplar.shape, delta)]


def appearance_energy(
    x: torch.Tensor,
    targets: torch.Tensor,
    *,
    delta: int = 7,
    r: float = 1.2,
    eps: float = 0.0,
) -> torch.Tensor:
    """Eq. (2) (``eps = 0``) or its regularized form (``eps > 0``) for any grey-level targets.

    Parameters
    ----------
    x : (a, b) densities indexed ``[ix, iy]``.
    targets : (a·b, N²) ``z`` values from :func:`target_patches`.
    delta, r, eps : neighbourhood half-size, exponent, regularization.

    Returns
    -------
    Scalar tensor, differentiable in ``x``.
    """
    v, valid = neighbourhood_patches(x, delta)
    d = v - targets.to(v.dtype)
    terms = d.abs() ** r if eps == 0 else (d * d + eps) ** (r / 2)
    return torch.where(valid, terms, torch.zeros((), dtype=v.dtype, device=v.device)).sum()


def appearance_gradient(
    x: torch.Tensor, targets: torch.Tensor, *, delta: int = 7, r: float = 1.2, eps: float = 1e-4
) -> torch.Tensor:
    """The paper's closed-form derivative ∂Ã/∂x_e, (a, b), summed with ``fold`` over every
    neighbourhood that covers ``e`` (used to check autograd)."""
    v, valid = neighbourhood_patches(x, delta)
    d = v - targets.to(v.dtype)
    g = torch.where(valid, r * d * (d * d + eps) ** (r / 2 - 1), torch.zeros_like(d))
    N = 2 * delta + 1
    return F.fold(g.T[None], x.shape, N, padding=delta)[0, 0]


def match_counts(exemplar_patches_: torch.Tensor, rows: torch.Tensor, shape, delta: int):
    """How many energy terms of each cell ask for solid (``n1``) and in all (``n_terms``).

    Parameters
    ----------
    exemplar_patches_ : (n_centers, N²) from :func:`exemplar_patches` (binary values).
    rows : (a·b,) long, the matched row of every cell (:func:`center_index`).
    shape : grid shape (a, b).
    delta : neighbourhood half-size.

    Returns
    -------
    n1, n_terms : (a, b) tensors in the patches' dtype (float32 for integer patches, e.g. the
        uint8 ``ExemplarIndex.gather_patches``); ``n0 = n_terms − n1``.
    """
    N = 2 * delta + 1
    a, b = shape
    dtype = torch.float32 if not exemplar_patches_.is_floating_point() else exemplar_patches_.dtype
    # what fold does (value of cell c at offset o lands on c + o), as N² shifted adds on the
    # padded grid, each of one offset's values gathered for all cells from the offset-major
    # patches: bytes are gathered, and no (cells, N²) buffer is formed
    by_offset = exemplar_patches_.T.contiguous()  # (N², n_centers)
    padded = torch.zeros((a + 2 * delta, b + 2 * delta), dtype=dtype, device=rows.device)
    z = torch.empty(a * b, dtype=by_offset.dtype, device=rows.device)
    for k in range(N * N):
        i, j = divmod(k, N)
        torch.index_select(by_offset[k], 0, rows, out=z)
        padded[i : i + a, j : j + b] += z.view(a, b)
    n1 = padded[delta : delta + a, delta : delta + b]
    # cells within δ along each axis, inside the grid: n_terms is their outer product
    per_axis = [
        (torch.clamp(i, max=delta) + torch.clamp(n - 1 - i, max=delta) + 1).to(dtype)
        for n in (a, b)
        for i in [torch.arange(n, device=rows.device)]
    ]
    return n1, per_axis[0][:, None] * per_axis[1][None, :]


def binary_appearance_energy(
    x: torch.Tensor, n1: torch.Tensor, n_terms: torch.Tensor, *, r: float = 1.2, eps: float = 1e-4
) -> torch.Tensor:
    """Ã(x) for a black-and-white exemplar from the per-cell counts of :func:`match_counts`:
    ``Σ_e n1_e ((x_e − 1)² + ε)^{r/2} + (n_terms_e − n1_e) (x_e² + ε)^{r/2}`` (``eps = 0`` gives
    eq. 2 exactly). ``x`` has the counts' shape; differentiable in ``x``."""
    n1 = n1.to(x.dtype)
    n0 = n_terms.to(x.dtype) - n1
    if eps == 0:
        return (n1 * (1 - x).abs() ** r + n0 * x.abs() ** r).sum()
    return (n1 * ((x - 1) ** 2 + eps) ** (r / 2) + n0 * (x * x + eps) ** (r / 2)).sum()
