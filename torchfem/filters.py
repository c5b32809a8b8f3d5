"""Filters and projections of density-based topology optimization on a :class:`~torchfem.Grid`.

* :class:`DensityFilter` — ``x̃ = H x / Hs`` (Bruns & Tortorelli 2001; Bourdin 2001).
* :class:`SensitivityFilter` — Sigmund's (1997) filtered sensitivities. It leaves the densities
  unchanged and replaces their gradient in the backward pass by
  ``H (x ⊙ g) / Hs / max(ε, x)`` (top88's ``ft == 1`` line). Put it on the path of the objective
  only (``c = compliance(sens(x))``); constraints such as the volume use ``x`` directly, as in
  top88.
* :func:`heaviside` / :class:`Heaviside` — the smooth tanh projection (Wang, Lazarov & Sigmund
  2011) with β continuation.

``H`` holds the cone weights ``H_ij = max(0, r_min − |c_i − c_j|)`` between cell centres (in model
units), restricted to cells inside the grid, and ``Hs_i = Σ_j H_ij``: cells near the boundary are
normalized by their own (smaller) weight sum, exactly as top88/top3d do. ``H`` is symmetric, so
each filter's transpose is ``Hᵀ = H``.
The filters apply ``H`` as a zero-padded convolution with the stencil of :func:`cone_kernel`
(the same numbers as the sparse matrix of :func:`cone_weights`). All operators work on CPU or
CUDA tensors of shape ``(n_cells,)`` or ``grid.shape`` (C order, indexed ``[ix, iy(, iz)]``).
"""

from __future__ import annotations

import itertools
import math

import torch

from .errors import TorchFEMError
from .mesh import Grid

__all__ = [
    "DensityFilter",
    "Heaviside",
    "SensitivityFilter",
    "cone_kernel",
    "cone_weights",
    "heaviside",
]


def cone_weights(grid: Grid, r_min: float):
    """Cone filter weights on a grid.

    Parameters
    ----------
    grid : the design grid.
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
    """
    if not isinstance(grid, Grid):
        raise TorchFEMError(f"filters need a structured Grid, got {type(grid).__name__}")
    if not (isinstance(r_min, int | float) and math.isfinite(r_min) and r_min > 0):
        raise TorchFEMError(f"r_min must be a positive number, got {r_min!r}")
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
    Hs = torch.zeros(grid.n_cells, dtype=grid.dtype, device=dev).index_add_(
        0, H.indices()[0], H.values()
    )
    return H, Hs


def cone_kernel(grid: Grid, r_min: float) -> torch.Tensor:
    """The cone weights as a dense stencil of shape ``(2 r_x + 1, 2 r_y + 1[, 2 r_z + 1])``."""
    if not (isinstance(r_min, int | float) and math.isfinite(r_min) and r_min > 0):
        raise TorchFEMError(f"r_min must be a positive number, got {r_min!r}")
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


class _Stencil:
    """``v ↦ H v`` as a zero-padded convolution with the cone kernel: cells outside the grid
    contribute nothing, which is exactly the boundary treatment of the sparse ``H``."""

    def __init__(self, grid: Grid, r_min: float):
        self.shape = grid.shape
        self.kernel = cone_kernel(grid, r_min)[None, None]
        self.pad = tuple(_reach(grid, r_min))
        self.conv = torch.nn.functional.conv2d if grid.dim == 2 else torch.nn.functional.conv3d

    def __call__(self, v: torch.Tensor) -> torch.Tensor:
        k = self.kernel.to(v)
        out = self.conv(v.reshape(1, 1, *self.shape), k, padding=self.pad)
        return out.reshape(-1)

    def to(self, fn):
        self.kernel = fn(self.kernel)
        return self


class _Smooth(torch.autograd.Function):
    """y = H x / Hs; backward: H (g / Hs) (H is symmetric)."""

    @staticmethod
    def forward(ctx, x, H, Hs):
        ctx.H, ctx.Hs = H, Hs
        return H(x) / Hs

    @staticmethod
    def backward(ctx, g):
        return ctx.H(g / ctx.Hs), None, None


class _SensitivityHook(torch.autograd.Function):
    """Identity on values; backward maps g to H (x g) / Hs / max(eps, x) (Sigmund 1997)."""

    @staticmethod
    def forward(ctx, x, H, Hs, eps):
        ctx.H, ctx.Hs, ctx.eps = H, Hs, eps
        ctx.save_for_backward(x)
        return x.clone()

    @staticmethod
    def backward(ctx, g):
        (x,) = ctx.saved_tensors
        return ctx.H(x * g) / ctx.Hs / torch.clamp(x, min=ctx.eps), None, None, None


class _GridFilter(torch.nn.Module):
    def __init__(self, grid: Grid, r_min: float):
        super().__init__()
        if not isinstance(grid, Grid):
            raise TorchFEMError(f"filters need a structured Grid, got {type(grid).__name__}")
        self.grid = grid
        self.r_min = float(r_min)
        self.H = _Stencil(grid, r_min)
        self.Hs = self.H(torch.ones(grid.n_cells, dtype=grid.dtype, device=grid.device))

    def _apply(self, fn, recurse=True):  # keep the stencil on the module's device
        self.H.to(fn)
        self.Hs = fn(self.Hs)
        return super()._apply(fn, recurse)

    def extra_repr(self) -> str:
        return f"shape={self.grid.shape}, r_min={self.r_min}"


class DensityFilter(_GridFilter):
    """Density filter ``x̃ = H x / Hs`` with cone weights of radius ``r_min``.

    Parameters
    ----------
    grid : the design grid; ``r_min`` in model units.

    Examples
    --------
    >>> f = DensityFilter(Grid((3, 1)), 1.5)
    >>> [round(v, 4) for v in f(torch.tensor([1.0, 0.0, 0.0])).tolist()]
    [0.75, 0.2, 0.0]
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Filtered densities, same shape as ``x`` ((n_cells,) or ``grid.shape``)."""
        y = _Smooth.apply(_flat(x, self.grid.n_cells), self.H, self.Hs)
        return y.reshape(x.shape)


class SensitivityFilter(_GridFilter):
    """Sigmund's sensitivity filter as an autograd hook.

    ``forward(x)`` returns ``x`` unchanged; in the backward pass the incoming gradient ``g`` becomes
    ``H (x ⊙ g) / Hs / max(eps, x)`` (top88, ``ft = 1``). Use it on the objective only::

        c = model.solve(simp(sens(x))).compliance()   # dc/dx is filtered
        v = x.mean()                                   # dv/dx is not

    Parameters
    ----------
    grid : the design grid; ``r_min`` in model units.
    eps : lower bound on x in the division (top88: 1e-3).
    """

    def __init__(self, grid: Grid, r_min: float, eps: float = 1e-3):
        super().__init__(grid, r_min)
        self.eps = float(eps)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = _SensitivityHook.apply(_flat(x, self.grid.n_cells), self.H, self.Hs, self.eps)
        return y.reshape(x.shape)

    def filter_gradient(self, x: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """The filtered sensitivity for densities ``x`` and raw gradient ``g`` (same shape)."""
        n = self.grid.n_cells
        xf, gf = _flat(x, n), _flat(g, n)
        return (self.H(xf * gf) / self.Hs / torch.clamp(xf, min=self.eps)).reshape(x.shape)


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
