"""Nearest neighbourhoods by PatchMatch (Barnes et al. 2009), vectorized over all cells.

For a cell ``c`` of the density field and a candidate exemplar centre ``e'``, Martínez et al.
(2015, §4) use

    d(c, e') = Σ_o |x_{c+o} − I[e' + o]|^r  +  λ_occ · O[e'] / N² · |I| / (|x| N²)

(``o`` over the N×N offsets with ``c + o`` inside the grid; ``O`` the occurrence map of the
previous iteration: how many closest neighbourhoods use each exemplar pixel). The exemplar is
binary, so ``|x − I|^r = x^r + I·((1 − x)^r − x^r)`` and the data term is, up to a constant per
cell, the dot product of the candidate's exemplar patch with the cell's weight patch
``w = (1 − x)^r − x^r``: one gather and one row-wise product per candidate for all cells at once.

Propagation runs in parallel over all cells, one direction at a time (jump-flooding style: the
steps in ``jumps``, each in the four axis directions, a cell adopting ``m(c + s) − s`` when it is
better); random search tries ``m(c) + u``, ``u`` uniform in a window that halves from the
exemplar size down to one pixel. Everything is torch and runs on any device.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from torchfem.errors import TorchFEMError

from .energy import _windows, center_index, exemplar_patches, neighbourhood_patches

__all__ = [
    "ExemplarIndex",
    "exact_matches",
    "occurrence_map",
    "patchmatch",
    "random_matches",
    "upsample_matches",
]


@dataclass
class ExemplarIndex:
    """An exemplar prepared for matching at one resolution level.

    ``exemplar`` (a, b) is binary; ``patches`` (n_centers, N²) holds every full neighbourhood in
    ``dtype`` (float32 by default: the values are 0/1 and the sums are exact integers, so the
    lower precision only halves the memory traffic of the gathers); ``gather_patches`` is the
    same as uint8 for PatchMatch's row gathers.
    """

    exemplar: torch.Tensor
    delta: int = 7
    dtype: torch.dtype = torch.float32

    def __post_init__(self):
        self.patches = exemplar_patches(self.exemplar, self.delta, self.dtype)
        # the matching's gathers read bytes when the exemplar is binary: identical sums for a
        # quarter of the memory traffic of float32 rows
        binary = bool(((self.patches == 0) | (self.patches == 1)).all())
        self.gather_patches = self.patches.to(torch.uint8) if binary else self.patches
        a, b = self.exemplar.shape
        self.centers_shape = (a - 2 * self.delta, b - 2 * self.delta)

    @property
    def N(self) -> int:
        return 2 * self.delta + 1

    @property
    def device(self) -> torch.device:
        return self.patches.device

    def rows(self, matches: torch.Tensor) -> torch.Tensor:
        """Patch rows (n,) of matches (n, 2) given as exemplar centre pixels ``[ix, iy]``."""
        return center_index(matches, self.exemplar.shape, self.delta)

    def matches(self, rows: torch.Tensor) -> torch.Tensor:
        """Centre pixels (n, 2) of patch rows (n,)."""
        nb = self.centers_shape[1]
        return torch.stack([rows // nb + self.delta, rows % nb + self.delta], dim=1)

    def clamp(self, matches: torch.Tensor) -> torch.Tensor:
        lo = self.delta
        hi = torch.tensor(
            [self.exemplar.shape[0] - 1 - lo, self.exemplar.shape[1] - 1 - lo],
            device=matches.device,
        )
        return torch.minimum(torch.clamp(matches, min=lo), hi)


def random_matches(
    n_cells: int, index: ExemplarIndex, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Uniformly random exemplar centres (n_cells, 2) (the paper's initialization)."""
    n = index.centers_shape[0] * index.centers_shape[1]
    rows = torch.randint(0, n, (n_cells,), generator=generator, device=index.device)
    return index.matches(rows)


def occurrence_map(index: ExemplarIndex, matches: torch.Tensor) -> torch.Tensor:
    """``O``: how many of the closest neighbourhoods cover each exemplar pixel, (a, b).

    Each matched neighbourhood counts once for every one of its N² pixels.
    """
    n = index.centers_shape[0] * index.centers_shape[1]
    hist = torch.bincount(index.rows(matches), minlength=n).to(index.dtype)
    # the transposed convolution with an N×N box of ones, as two running sums over the
    # zero-padded histogram (exact: integer counts far below 2^24), O(pixels) instead of
    # O(pixels · N²)
    N = index.N
    out = F.pad(hist.reshape(index.centers_shape), (N - 1, N - 1, N - 1, N - 1))
    for dim in (0, 1):
        c = F.pad(out.cumsum(dim), (0, 0, 1, 0) if dim == 0 else (1, 0))
        out = c.narrow(dim, N, c.shape[dim] - N) - c.narrow(dim, 0, c.shape[dim] - N)
    return out


def _occurrence_penalty(index, occurrence, n_cells, lambda_occ):
    """λ_occ · O[e'] / N² · |I| / (|x| N²) for every candidate centre e' (n_centers,)."""
    if occurrence is None or lambda_occ == 0:
        return None
    d, N2 = index.delta, index.N**2
    O = occurrence[d : occurrence.shape[0] - d, d : occurrence.shape[1] - d].reshape(-1)
    norm = index.exemplar.numel() / (n_cells * N2)
    return (lambda_occ / N2 * norm) * O.to(index.dtype)


def _costs(W, P, rows, penalty, chunk, cells=None):
    """Data term (plus occurrence penalty) of patch ``rows[i]`` for cell ``cells[i]`` (all
    cells in order when ``cells`` is None), (len(rows),)."""
    out = torch.empty(len(rows), dtype=W.dtype, device=W.device)
    # chunks bound the (chunk, N²) temporaries; the default 8192 rows (7 MB) stay in cache
    for s in range(0, len(rows), chunk):
        r = rows[s : s + chunk]
        w = W[s : s + chunk] if cells is None else W.index_select(0, cells[s : s + chunk])
        out[s : s + chunk] = (w * P.index_select(0, r)).sum(1)
    if penalty is not None:
        out += penalty[rows]
    return out


class _Search:
    """PatchMatch's state for all cells: each match as 0-based centre coordinates (mx, my), its
    patch row ``mx·nbw + my`` and its cost; :meth:`attempt` adopts better candidates."""

    def __init__(self, W, P, pen, chunk, index: ExemplarIndex, matches: torch.Tensor):
        self.W, self.P, self.pen, self.chunk = W, P, pen, chunk
        d = index.delta
        self.nax, self.nbw = index.centers_shape
        self.mx, self.my = matches[:, 0] - d, matches[:, 1] - d
        self.rows = self.mx * self.nbw + self.my
        self.cost = _costs(W, P, self.rows, pen, chunk)

    def attempt(self, cx_new, cy_new, allowed) -> None:
        """Adopt the candidates that lower the cost; only cells whose candidate differs from
        their match are evaluated (coherent regions propose their own match again)."""
        W, P, pen, chunk = self.W, self.P, self.pen, self.chunk
        cand = cx_new * self.nbw + cy_new
        todo = cand != self.rows if allowed is None else allowed & (cand != self.rows)
        sel = torch.nonzero(todo).reshape(-1)
        if len(sel) == 0:
            return
        if len(sel) > 0.7 * len(self.rows):  # most differ: all cells, without gathering W's rows
            c = _costs(W, P, cand, pen, chunk)
            sel = torch.nonzero(todo & (c < self.cost)).reshape(-1)
            c = c[sel]
        else:
            c = _costs(W, P, cand[sel], pen, chunk, cells=sel)
            better = c < self.cost[sel]
            sel, c = sel[better], c[better]
        self.mx[sel], self.my[sel], self.rows[sel], self.cost[sel] = (
            cx_new[sel], cy_new[sel], cand[sel], c
        )  # fmt: skip

    def propagate(self, steps) -> None:
        """Try ``m(c + s) − s`` for every step, clamped to the exemplar (only the shifted axis
        can leave it)."""
        mx, my, nax, nbw = self.mx, self.my, self.nax, self.nbw
        for dx, dy, has, nb in steps:
            px = mx[nb] if dx == 0 else torch.clamp(mx[nb] - dx, 0, nax - 1)
            py = my[nb] if dy == 0 else torch.clamp(my[nb] - dy, 0, nbw - 1)
            self.attempt(px, py, has)

    def random_search(self, size: int, generator) -> None:
        """Try ``m(c) + u``, u uniform in a window halving from ``size`` down to one pixel."""
        radius, n, dev = size, len(self.rows), self.rows.device
        while radius >= 1:
            u = torch.randint(-radius, radius + 1, (n, 2), generator=generator, device=dev)
            self.attempt(
                torch.clamp(self.mx + u[:, 0], 0, self.nax - 1),
                torch.clamp(self.my + u[:, 1], 0, self.nbw - 1),
                None,
            )
            radius //= 2


def _steps(a: int, b: int, jumps, device) -> list:
    """Each propagation direction's neighbour table on an (a, b) grid (the same every pass):
    ``(dx, dy, has_neighbour, neighbour_cell)``."""
    cells = torch.arange(a * b, device=device)
    cx, cy = cells // b, cells % b
    steps = []
    for s in jumps:
        for dx, dy in ((s, 0), (-s, 0), (0, s), (0, -s)):
            nx, ny = cx + dx, cy + dy
            has = (nx >= 0) & (nx < a) & (ny >= 0) & (ny < b)
            steps.append((dx, dy, has, torch.where(has, nx * b + ny, cells)))
    return steps


def patchmatch(
    x: torch.Tensor,
    index: ExemplarIndex,
    matches: torch.Tensor,
    occurrence: torch.Tensor | None = None,
    *,
    r: float = 1.2,
    lambda_occ: float = 20.0,
    passes: int = 1,
    jumps=(1,),
    generator: torch.Generator | None = None,
    chunk: int = 1 << 13,
):
    """Improve the nearest-neighbourhood field of a density field.

    Parameters
    ----------
    x : (a, b) densities in [0, 1], indexed ``[ix, iy]``.
    index : the exemplar of this level.
    matches : (a·b, 2) long current matches (exemplar centre pixels), e.g. from
        :func:`random_matches`.
    occurrence : (exemplar shape) occurrence map of the previous iteration, or None.
    r, lambda_occ : exponent of the data term and weight of the occurrence term.
    passes : propagation + random-search rounds.
    jumps : propagation steps per pass (e.g. ``(8, 4, 2, 1)`` from a random start).
    generator : torch random generator (on ``x``'s device) for reproducible searches.

    Returns
    -------
    matches : (a·b, 2) improved matches.
    cost : (a·b,) their similarity ``d`` up to a constant per cell.
    """
    if x.dim() != 2:
        raise TorchFEMError(f"density field must be 2D (a, b), got {tuple(x.shape)}")
    a, b = x.shape
    if matches.shape != (a * b, 2):
        raise TorchFEMError(f"matches must be ({a * b}, 2), got {tuple(matches.shape)}")
    xd = x.detach().clamp(0, 1).to(index.dtype)
    w = (1 - xd) ** r - xd**r
    W = _windows(w, index.delta)  # zero outside the grid: no contribution
    pen = _occurrence_penalty(index, occurrence, a * b, lambda_occ)
    search = _Search(W, index.gather_patches, pen, chunk, index, matches)
    steps = _steps(a, b, jumps, x.device)
    for _ in range(passes):
        search.propagate(steps)
        search.random_search(max(index.exemplar.shape), generator)
    d = index.delta
    return torch.stack([search.mx + d, search.my + d], dim=1), search.cost


def exact_matches(x: torch.Tensor, index: ExemplarIndex, *, r: float = 1.2, chunk: int = 4096):
    """Exact nearest neighbourhoods (no occurrence term) by brute force: the data term for all
    cells and all exemplar centres as one matrix product per chunk of cells. Costs
    n_cells × n_centers × N² operations; meant for measuring energies on small problems.

    Returns
    -------
    matches : (a·b, 2) long; cost : (a·b,) the data term up to a constant per cell.
    """
    xd = x.detach().clamp(0, 1).to(index.dtype)
    W, _ = neighbourhood_patches((1 - xd) ** r - xd**r, index.delta)
    P = index.patches
    rows, costs = [], []
    for s in range(0, W.shape[0], chunk):
        c = W[s : s + chunk] @ P.T
        v, i = c.min(dim=1)
        rows.append(i)
        costs.append(v)
    return index.matches(torch.cat(rows)), torch.cat(costs)


def upsample_matches(
    matches: torch.Tensor, coarse_shape, fine_shape, index: ExemplarIndex
) -> torch.Tensor:
    """Matches for the next finer level: cell ``c`` inherits ``2·m(c // 2) + (c mod 2)`` so that
    coherent patches stay coherent when the grid and the exemplar both double."""
    fa, fb = fine_shape
    ca, cb = coarse_shape
    ix = torch.arange(fa, device=matches.device)
    iy = torch.arange(fb, device=matches.device)
    gx, gy = torch.meshgrid(ix, iy, indexing="ij")
    px = torch.clamp(gx * ca // fa, max=ca - 1)
    py = torch.clamp(gy * cb // fb, max=cb - 1)
    parent = matches.reshape(ca, cb, 2)[px, py]  # (fa, fb, 2)
    fine = 2 * parent + torch.stack([gx % 2, gy % 2], dim=-1)
    return index.clamp(fine.reshape(-1, 2))
