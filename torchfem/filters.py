"""Filters and projections of density-based topology optimization.

* :class:`DensityFilter` — ``x̃ = H x / Hs`` (Bruns & Tortorelli 2001; Bourdin 2001).
* :class:`SensitivityFilter` — Sigmund's (1997) filtered sensitivities. It leaves the densities
  unchanged and replaces their gradient in the backward pass by
  ``H (x ⊙ g) / Hs / max(ε, x)`` (top88's ``ft == 1`` line). Put it on the path of the objective
  only (``c = compliance(sens(x))``); constraints such as the volume use ``x`` directly, as in
  top88.
* :func:`heaviside` / :class:`Heaviside` — the smooth tanh projection (Wang, Lazarov & Sigmund
  2011) with β continuation.

``H`` holds the cone weights ``H_ij = max(0, r_min − |c_i − c_j|)`` between cell centres (in model
units) and ``Hs_i = Σ_j H_ij``: cells near the boundary are normalized by their own (smaller)
weight sum, exactly as top88/top3d do. ``exponent = q`` raises the weights to
``r_min (1 − |c_i − c_j| / r_min)^q`` (the polynomial filter of PolyTop/PolyStress, Talischi et
al. 2012; q = 1 is the cone). ``domain`` (a Grid only) restricts the filter to a design domain
of any shape within the grid: cells outside it take no part (their weights are zero), so cells
along the domain's edges are normalized by the weights inside it, as on a mesh of the domain
alone. ``H`` is symmetric, so each filter's transpose is
``Hᵀ = H``. The cells are those of

* a :class:`~torchfem.Grid`: ``H`` is applied as a zero-padded convolution with the stencil of
  :func:`cone_kernel` (the same numbers as the sparse matrix of :func:`cone_weights`), on
  tensors of shape ``(n_cells,)`` or ``grid.shape`` (C order, indexed ``[ix, iy(, iz)]``);
* any :class:`~torchfem.Mesh`, or an ``(n, dim)`` tensor of cell centres: ``H`` is a sparse
  matrix of the pairs closer than ``r_min`` (found with a k-d tree);
* or any symmetric non-negative sparse ``H`` of the user's (:meth:`DensityFilter.from_weights`).

The stencil or matrix and ``Hs`` are buffers of the module: ``.to(device)``, ``.to(dtype)`` and
``state_dict()`` treat them as they treat any module's buffers.
"""

from __future__ import annotations

import itertools
import math
import warnings

import torch

from .errors import TorchFEMError
from .linalg.autograd import once_differentiable
from .mesh import Grid, Mesh

#: stencils larger than this (cells) are applied by FFT: a direct convolution costs its size per
#: cell, an FFT a few log terms (a 29 × 29 stencil on 280 × 280 cells: 0.8 s direct, ms by FFT)
FFT_KERNEL_SIZE = 125

__all__ = [
    "DensityFilter",
    "Heaviside",
    "SensitivityFilter",
    "cone_kernel",
    "cone_weights",
    "heaviside",
]


def cone_weights(grid, r_min: float):
    """Cone filter weights between cell centres.

    Parameters
    ----------
    grid : the design :class:`~torchfem.Grid`, any :class:`~torchfem.Mesh` (its cell
        centroids), or an (n, dim) tensor of cell centres.
    r_min : filter radius in model units (cells for ``cell_size = 1``), > 0.

    Returns
    -------
    H : (n_cells, n_cells) sparse COO tensor (coalesced) of weights ``max(0, r_min − distance)``.
    Hs : (n_cells,) row sums of ``H``.

    Examples
    --------
    >>> H, Hs = cone_weights(Grid((3, 1)), 1.5)
    >>> H.to_dense().tolist()
    [[1.5, 0.5, 0.0], [0.5, 1.5, 0.5], [0.0, 0.5, 1.5]]
    >>> H, Hs = cone_weights(torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 0.5]]), 1.0)
    >>> H.to_dense().tolist(), Hs.tolist()
    ([[1.0, 0.0, 0.5], [0.0, 1.0, 0.0], [0.5, 0.0, 1.0]], [1.5, 1.0, 1.5])
    """
    _check_radius(r_min)
    if not isinstance(grid, Grid):
        return _sparse_cone(_centres(grid), r_min)
    shape, h, dev = grid.shape, grid.cell_size, grid.device
    ids = torch.arange(grid.n_cells, device=dev).reshape(shape)
    reach = _reach(grid, r_min)
    rows, cols, vals = [], [], []
    # one vectorized slice per offset: the offsets span the filter's support, not the grid
    for off in itertools.product(*[range(-r, r + 1) for r in reach]):
        w = r_min - math.sqrt(sum((o * hh) ** 2 for o, hh in zip(off, h, strict=True)))
        if w <= 0:
            continue
        src = tuple(slice(max(0, -o), n - max(0, o)) for o, n in zip(off, shape, strict=True))
        dst = tuple(slice(max(0, o), n - max(0, -o)) for o, n in zip(off, shape, strict=True))
        r, c = ids[src].reshape(-1), ids[dst].reshape(-1)
        rows.append(r)
        cols.append(c)
        vals.append(torch.full(r.shape, w, dtype=grid.dtype, device=dev))
    index = torch.stack([torch.cat(rows), torch.cat(cols)])
    H = torch.sparse_coo_tensor(
        index, torch.cat(vals), (grid.n_cells,) * 2, check_invariants=False
    ).coalesce()
    return H, _row_sums(H)


def _check_radius(r_min) -> None:
    if not (isinstance(r_min, int | float) and math.isfinite(r_min) and r_min > 0):
        raise TorchFEMError(f"r_min must be a positive number, got {r_min!r}")


def _centres(cells) -> torch.Tensor:
    """(n, dim) cell centres of a Mesh, or the given tensor after checking it."""
    if isinstance(cells, Mesh):
        return cells.centroids()
    if not isinstance(cells, torch.Tensor):
        raise TorchFEMError(
            f"filters need a Grid, a Mesh or an (n, dim) tensor of cell centres, "
            f"got {type(cells).__name__}"
        )
    if cells.dim() != 2 or len(cells) == 0 or not torch.is_floating_point(cells):
        raise TorchFEMError(
            f"cell centres must be a non-empty floating (n, dim) tensor, got {cells.dtype} "
            f"{tuple(cells.shape)}"
        )
    if not bool(torch.isfinite(cells).all()):
        raise TorchFEMError("cell centres contain NaN or inf")
    return cells


def _sparse_cone(centres: torch.Tensor, r_min: float):
    """Cone weights of the pairs of ``centres`` closer than ``r_min`` (k-d tree), both orders
    of each pair and the diagonal: exactly symmetric; coincident centres get weight r_min."""
    from scipy.spatial import cKDTree

    c = centres.detach()
    pairs = cKDTree(c.cpu().numpy()).query_pairs(r_min, output_type="ndarray")
    i, j = torch.as_tensor(pairs, dtype=torch.long, device=c.device).reshape(-1, 2).T
    w = r_min - (c[i] - c[j]).norm(dim=1)
    keep = w > 0
    i, j, w = i[keep], j[keep], w[keep]
    n = len(c)
    diag = torch.arange(n, device=c.device)
    index = torch.stack([torch.cat([i, j, diag]), torch.cat([j, i, diag])])
    values = torch.cat([w, w, torch.full((n,), float(r_min), dtype=c.dtype, device=c.device)])
    H = torch.sparse_coo_tensor(index, values, (n, n), check_invariants=False).coalesce()
    return H, _row_sums(H)


def _row_sums(H: torch.Tensor) -> torch.Tensor:
    return torch.zeros(H.shape[0], dtype=H.dtype, device=H.device).index_add_(
        0, H.indices()[0], H.values()
    )


def cone_kernel(grid: Grid, r_min: float) -> torch.Tensor:
    """The cone weights as a dense stencil of shape ``(2 r_x + 1, 2 r_y + 1[, 2 r_z + 1])``."""
    _check_radius(r_min)
    axes = [
        torch.arange(-r, r + 1, dtype=grid.dtype, device=grid.device) * hh
        for r, hh in zip(_reach(grid, r_min), grid.cell_size, strict=True)
    ]
    d = torch.stack(torch.meshgrid(*axes, indexing="ij")).square().sum(0).sqrt()
    return torch.clamp(r_min - d, min=0)


def _reach(grid, r_min):
    return [
        min(int(math.floor(r_min / hh)), n - 1)
        for hh, n in zip(grid.cell_size, grid.shape, strict=True)
    ]


def _flat(x: torch.Tensor, n: int) -> torch.Tensor:
    if x.numel() != n:
        raise TorchFEMError(f"expected {n} cell values, got a tensor of shape {tuple(x.shape)}")
    return x.reshape(n)


class _Smooth(torch.autograd.Function):
    """y = H x / Hs; backward: H (g / Hs) (H is symmetric). The backward is linear torch code,
    so second derivatives through it are exact (and zero in x)."""

    @staticmethod
    def forward(ctx, x, H, Hs):
        ctx.H = H
        ctx.save_for_backward(Hs)
        return H(x) / Hs

    @staticmethod
    def backward(ctx, g):
        (Hs,) = ctx.saved_tensors
        return ctx.H(g / Hs), None, None


class _SensitivityHook(torch.autograd.Function):
    """Identity on values; backward maps g to H (x g) / Hs / max(eps, x) (Sigmund 1997)."""

    @staticmethod
    def forward(ctx, x, H, Hs, eps):
        ctx.H, ctx.eps = H, eps
        ctx.save_for_backward(x, Hs)
        return x.clone()

    @staticmethod
    @once_differentiable  # the filtered sensitivity is not the gradient of any function
    def backward(ctx, g):
        x, Hs = ctx.saved_tensors
        return ctx.H(x * g) / Hs / torch.clamp(x, min=ctx.eps), None, None, None


class _Filter(torch.nn.Module):
    """The weights ``H`` and their row sums ``Hs`` as buffers: on a Grid the convolution stencil
    ``kernel``, otherwise ``H`` in CSR form (``crow``, ``cols``, ``weights``)."""

    def __init__(
        self,
        grid,
        r_min: float | None = None,
        *,
        weights: torch.Tensor | None = None,
        exponent: float = 1.0,
        domain: torch.Tensor | None = None,
    ):
        super().__init__()
        if not (isinstance(exponent, int | float) and 0 < exponent <= 100):
            raise TorchFEMError(f"exponent must be a number in (0, 100], got {exponent!r}")
        self.exponent = float(exponent)
        self.register_buffer("domain", None)
        if domain is not None and not isinstance(grid, Grid):
            raise TorchFEMError("a filter domain needs a Grid (a Mesh is its own domain)")
        if weights is not None:
            H = _check_weights(weights)
            self.grid, self.r_min = None, None
        elif isinstance(grid, Grid):
            _check_radius(r_min)
            self.grid, self.r_min = grid, float(r_min)
            self.pad = tuple(_reach(grid, r_min))
            kernel = cone_kernel(grid, r_min)
            if self.exponent != 1:
                kernel = r_min * (kernel / r_min) ** self.exponent
            self.register_buffer("kernel", kernel[None, None])
            ones = torch.ones(grid.n_cells, dtype=grid.dtype, device=grid.device)
            if domain is not None:
                mask = torch.as_tensor(domain, device=grid.device).reshape(-1)
                if mask.shape != (grid.n_cells,) or mask.dtype != torch.bool or not mask.any():
                    raise TorchFEMError(
                        f"domain must be a ({grid.n_cells},) bool tensor with a True cell"
                    )
                self.register_buffer("domain", mask)
            Hs = self._weigh(ones)
            self.register_buffer("Hs", Hs if domain is None else torch.where(mask, Hs, 1.0))
            return
        else:
            _check_radius(r_min)
            self.grid, self.r_min = None, float(r_min)
            H = cone_weights(_centres(grid), r_min)[0]
            if self.exponent != 1:
                H = torch.sparse_coo_tensor(
                    H.indices(), r_min * (H.values() / r_min) ** self.exponent, H.shape
                ).coalesce()
        with warnings.catch_warnings():  # torch flags sparse CSR as beta
            warnings.simplefilter("ignore", UserWarning)
            csr = H.to_sparse_csr()
        self.register_buffer("crow", csr.crow_indices())
        self.register_buffer("cols", csr.col_indices())
        self.register_buffer("weights", csr.values())
        self.register_buffer("Hs", _row_sums(H))

    @classmethod
    def from_weights(cls, weights: torch.Tensor, **options):
        """The filter of a given sparse (or dense) symmetric non-negative (n, n) matrix ``H``
        of neighbourhood weights (every row with a positive sum); ``options`` as for the
        constructor (e.g. ``eps``)."""
        return cls(None, weights=weights, **options)

    @property
    def n_cells(self) -> int:
        return self.Hs.shape[0]

    def _weigh(self, v: torch.Tensor) -> torch.Tensor:
        """``H v`` for (n_cells,) ``v`` (differentiable); with a ``domain`` mask m it is
        ``m ⊙ H (m ⊙ v)``, still symmetric."""
        if self.grid is not None:
            m = self.domain
            v = v if m is None else v * m
            if self.kernel.numel() > FFT_KERNEL_SIZE:
                out = self._fft_convolution(v)
            else:
                F = torch.nn.functional
                conv = F.conv2d if self.grid.dim == 2 else F.conv3d
                out = conv(v.reshape(1, 1, *self.grid.shape), self.kernel.to(v), padding=self.pad)
            return out.reshape(-1) if m is None else out.reshape(-1) * m
        n = self.n_cells
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            H = torch.sparse_csr_tensor(
                self.crow, self.cols, self.weights.to(v), (n, n), check_invariants=False
            )
            return torch.mv(H, v)  # CSR mat-vec: deterministic, differentiable in v

    def _fft_convolution(self, v: torch.Tensor) -> torch.Tensor:
        """The stencil's zero-padded convolution by FFT (the stencil is symmetric, so
        convolution and correlation agree); the transformed stencil is kept per dtype and
        device."""
        shape = self.grid.shape
        size = [n + 2 * r for n, r in zip(shape, self.pad, strict=True)]  # no wrap-around
        key = (v.dtype, v.device)
        cache = self.__dict__.setdefault("_kernel_fft", {})
        if key not in cache:
            cache.clear()
            cache[key] = torch.fft.rfftn(self.kernel[0, 0].to(v), s=size)
        full = torch.fft.irfftn(torch.fft.rfftn(v.reshape(shape), s=size) * cache[key], s=size)
        return full[tuple(slice(r, r + n) for r, n in zip(self.pad, shape, strict=True))]

    def extra_repr(self) -> str:
        q = "" if self.exponent == 1 else f", exponent={self.exponent}"
        if self.grid is not None:
            return f"shape={self.grid.shape}, r_min={self.r_min}{q}"
        radius = "" if self.r_min is None else f", r_min={self.r_min}"
        return f"n_cells={self.n_cells}, nnz={len(self.weights)}{radius}"


def _check_weights(H: torch.Tensor) -> torch.Tensor:
    """``H`` as a coalesced COO tensor, after checking it is square, finite, non-negative,
    symmetric and has positive row sums."""
    if not isinstance(H, torch.Tensor) or H.dim() != 2 or H.shape[0] != H.shape[1]:
        shape = tuple(H.shape) if isinstance(H, torch.Tensor) else type(H).__name__
        raise TorchFEMError(f"weights must be a square (n, n) tensor, got {shape}")
    H = (H.to_sparse() if H.layout == torch.strided else H.to_sparse_coo()).coalesce()
    v = H.values()
    if not torch.is_floating_point(v) or not bool(torch.isfinite(v).all()) or (v < 0).any():
        raise TorchFEMError("weights must be finite, non-negative floating-point numbers")
    if len(v) == 0:
        raise TorchFEMError("weights have no nonzero entries")
    diff = (H - H.t()).coalesce().values()
    asym = float(diff.abs().max()) if len(diff) else 0.0
    if asym > 1e-12 * float(v.abs().max()):
        raise TorchFEMError(f"weights must be symmetric (H = Hᵀ), max |H − Hᵀ| = {asym:.3g}")
    sums = _row_sums(H)
    if not bool((sums > 0).all()):
        raise TorchFEMError(
            f"every cell needs a positive weight sum; row {int(torch.argmin(sums))} sums to 0"
        )
    return H


class DensityFilter(_Filter):
    """Density filter ``x̃ = H x / Hs`` with cone weights of radius ``r_min``.

    Parameters
    ----------
    grid : the design :class:`~torchfem.Grid` (stencil), any :class:`~torchfem.Mesh` or an
        (n, dim) tensor of cell centres (sparse weights); ``r_min`` in model units.
        :meth:`from_weights` takes a given weight matrix instead.
    exponent : q of the weights ``r_min (1 − d / r_min)^q`` (1: the cone).
    domain : (n_cells,) bool, a Grid's cells that form the design domain (None: all); the
        filtered value of a cell outside it is 0.

    Examples
    --------
    >>> f = DensityFilter(Grid((3, 1)), 1.5)
    >>> [round(v, 4) for v in f(torch.tensor([1.0, 0.0, 0.0])).tolist()]
    [0.75, 0.2, 0.0]
    >>> f = DensityFilter(Grid((3, 1)).centroids(), 1.5)          # the same cells, as points
    >>> [round(v, 4) for v in f(torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)).tolist()]
    [0.75, 0.2, 0.0]
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Filtered densities, same shape as ``x`` ((n_cells,) or ``grid.shape``)."""
        xf = _flat(x, self.n_cells)
        y = _Smooth.apply(xf, self._weigh, self.Hs)
        if self.grid is not None and self.kernel.numel() > FFT_KERNEL_SIZE:
            # the FFT's round-off may leave -1e-17 where the weights sum zeros: densities
            # stay non-negative (x^p of a negative number is NaN)
            y = torch.where(y < 0, y.detach().clamp(min=0), y) if bool((xf >= 0).all()) else y
        return y.reshape(x.shape)


class SensitivityFilter(_Filter):
    """Sigmund's sensitivity filter as an autograd hook.

    ``forward(x)`` returns ``x`` unchanged; in the backward pass the incoming gradient ``g`` becomes
    ``H (x ⊙ g) / Hs / max(eps, x)`` (top88, ``ft = 1``). Use it on the objective only::

        c = model.solve(simp(sens(x))).compliance()   # dc/dx is filtered
        v = x.mean()                                   # dv/dx is not

    Parameters
    ----------
    grid : as for :class:`DensityFilter`; ``r_min`` in model units.
    eps : lower bound on x in the division (top88: 1e-3).
    """

    def __init__(self, grid, r_min: float | None = None, eps: float = 1e-3, **options):
        super().__init__(grid, r_min, **options)
        if not (math.isfinite(eps) and eps > 0):
            raise TorchFEMError(f"eps must be a positive number, got {eps!r}")
        self.eps = float(eps)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = _SensitivityHook.apply(_flat(x, self.n_cells), self._weigh, self.Hs, self.eps)
        return y.reshape(x.shape)

    def filter_gradient(self, x: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """The filtered sensitivity for densities ``x`` and raw gradient ``g`` (same shape)."""
        n = self.n_cells
        xf, gf = _flat(x, n), _flat(g, n)
        return (self._weigh(xf * gf) / self.Hs / torch.clamp(xf, min=self.eps)).reshape(x.shape)


def heaviside(x: torch.Tensor, beta: float, eta: float = 0.5) -> torch.Tensor:
    """Smooth Heaviside projection (Wang, Lazarov & Sigmund 2011).

    ``(tanh(β η) + tanh(β (x − η))) / (tanh(β η) + tanh(β (1 − η)))``: maps 0 → 0, 1 → 1 and
    pushes values towards 0 below ``eta`` and towards 1 above it, sharper as β grows.

    Examples
    --------
    >>> [round(v, 4) for v in heaviside(torch.tensor([0.0, 0.5, 1.0]), 8.0).tolist()]
    [0.0, 0.5, 1.0]
    """
    if not (beta > 0 and math.isfinite(beta)):
        raise TorchFEMError(f"beta must be a positive number, got {beta!r}")
    if not (0 <= eta <= 1):
        raise TorchFEMError(f"eta must be in [0, 1], got {eta!r}")
    a, b = math.tanh(beta * eta), math.tanh(beta * (1 - eta))
    return (a + torch.tanh(beta * (x - eta))) / (a + b)


class Heaviside(torch.nn.Module):
    """Heaviside projection with β continuation.

    Parameters
    ----------
    beta : initial sharpness.
    eta : threshold.
    beta_max : β stops growing here.
    factor : β is multiplied by this at each continuation step.
    every : :meth:`update` steps β every ``every`` iterations, or earlier when the design change
        falls below ``tol`` (whichever comes first; the counter restarts after each step).
    tol : change that triggers the next step.

    Examples
    --------
    >>> proj = Heaviside(beta=1.0, beta_max=4.0, every=2)
    >>> [proj.update(change=1.0) for _ in range(6)][-1], proj.beta
    (False, 4.0)
    """

    def __init__(
        self,
        beta: float = 1.0,
        eta: float = 0.5,
        *,
        beta_max: float = 32.0,
        factor: float = 2.0,
        every: int = 50,
        tol: float = 0.0,
    ):
        super().__init__()
        if factor <= 1 or every < 1:
            raise TorchFEMError(f"need factor > 1 and every >= 1, got {factor}, {every}")
        heaviside(torch.zeros(1), beta, eta)  # validates beta and eta
        self.beta, self.eta = float(beta), float(eta)
        self.beta_max, self.factor, self.every, self.tol = beta_max, factor, every, tol
        self._since = 0

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return heaviside(x, self.beta, self.eta)

    def update(self, change: float = math.inf) -> bool:
        """Count one iteration; raise β if due. Returns whether β changed."""
        self._since += 1
        if self.beta >= self.beta_max or (self._since < self.every and change > self.tol):
            return False
        self.beta = min(self.beta * self.factor, self.beta_max)
        self._since = 0
        return True

    @property
    def converged(self) -> bool:
        """True once β has reached ``beta_max``."""
        return self.beta >= self.beta_max

    def extra_repr(self) -> str:
        return f"beta={self.beta}, eta={self.eta}, beta_max={self.beta_max}"
