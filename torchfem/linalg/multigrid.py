"""Geometric multigrid for structured grids (:class:`~torchfem.Grid`), in pure torch.

The fine level is matrix-free: every cell of a grid is a translate of one reference cell, so
``K u = scatter(s_e · K0 u_e)`` with one shared element matrix ``K0`` and per-cell scale ``s_e``.
Gathers and scatters are slices of the structured node array (no index arrays). Coarse levels
are exact Galerkin operators ``Pᵀ K P`` computed element by element: trilinear (bilinear in 2D)
prolongation restricted to one coarse cell only involves that cell's nodes and every fine cell
lies inside one coarse cell, so ``Pᵀ K P`` is the assembly over coarse cells of
``Σ_children P_cᵀ K_child P_c`` with a few fixed local matrices ``P_c`` — a batched product, no
sparse-sparse multiplication. Odd cell counts are padded with one layer of void (zero) cells;
an axis with one cell is not coarsened (semi-coarsening).

Fixed dofs: the prolongation is masked, ``P̃ = D P`` with ``D`` the free-dof mask, so the coarse
operators are ``P̃ᵀ K P̃`` exactly; a dof whose diagonal vanishes (fixed, or touching only void
cells) is an identity row. Smoother: Chebyshev polynomial in ``diag⁻¹ A`` (degree 2 by default,
bounds from a few Lanczos steps); coarsest level: dense Cholesky; V- or W-cycles. The cycle
runs in float32 by default inside a float64 conjugate gradient (:func:`torchfem.linalg.pcg`),
which checks the true residual, so accuracy is that of the outer iteration.

Vectors are node arrays ``(*node_shape, dim, k)`` — a reshape of the interleaved global dof
layout ``(n_dofs, k)`` of :class:`~torchfem.Grid`, so no copies are needed at the boundary.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
import torch

from ..errors import TorchFEMError, UnderConstrainedError
from .backends import Solver, pcg, register_backend

__all__ = ["GridMultigrid", "GridLevel"]


# ---------------------------------------------------------------------------- structured helpers
def _corner_offsets(element) -> list[tuple[int, ...]]:
    """Node offsets (0/1 per axis) of the element's corners in its reference order."""
    return [tuple(int(v) for v in (r + 1) // 2) for r in np.asarray(element.ref_nodes)]


def _slices(offset, shape):
    return tuple(slice(o, o + n) for o, n in zip(offset, shape, strict=True))


def gather(u: torch.Tensor, shape, offsets) -> torch.Tensor:
    """Cell dofs (n_cells, kd, k) from a node array ``u`` (*node_shape, dim, k)."""
    d = len(shape)
    ue = torch.stack([u[_slices(o, shape)] for o in offsets], dim=d)  # (*shape, nn, dim, k)
    return ue.reshape(math.prod(shape), len(offsets) * u.shape[-2], u.shape[-1])


def scatter(ye: torch.Tensor, shape, offsets, dim: int) -> torch.Tensor:
    """Node array (*node_shape, dim, k): the sum of cell contributions ``ye`` (n_cells, kd, k)."""
    k = ye.shape[-1]
    ye = ye.reshape(*shape, len(offsets), dim, k)
    out = ye.new_zeros(*(n + 1 for n in shape), dim, k)
    d = len(shape)
    for c, o in enumerate(offsets):
        out[_slices(o, shape)] += ye.select(d, c)
    return out


def _prolong_axis(x: torch.Tensor, axis: int, n_fine: int) -> torch.Tensor:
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


def _restrict_axis(y: torch.Tensor, axis: int, n_coarse: int) -> torch.Tensor:
    """Transpose of :func:`_prolong_axis`."""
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


def _group_children(x: torch.Tensor, shape, factors) -> torch.Tensor:
    """Per-cell data (n_cells, *rest) to (n_coarse, n_children, *rest), padding odd axes with
    zeros (void cells)."""
    d = len(shape)
    rest = x.shape[1:]
    coarse = [-(-n // f) for n, f in zip(shape, factors, strict=True)]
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


# ---------------------------------------------------------------------------- one level
@dataclass
class GridLevel:
    """One level: ``shape`` cells, element matrices either shared (``Ke`` (kd, kd) times
    ``scale`` (n_cells,)) or per cell (``cells`` (n_cells, kd, kd)); ``active`` (*node_shape,
    dim) marks dofs that are not identity rows."""

    shape: tuple[int, ...]
    dim: int
    offsets: list
    active: torch.Tensor
    Ke: torch.Tensor | None = None
    scale: torch.Tensor | None = None
    cells: torch.Tensor | None = None
    diag: torch.Tensor | None = None
    inv_diag: torch.Tensor | None = None
    bounds: tuple[float, float] = (0.0, 0.0)
    factors: tuple[int, ...] | None = None  # coarsening towards the next level
    chol: torch.Tensor | None = None  # coarsest level only
    extra: dict = field(default_factory=dict)

    @property
    def node_shape(self) -> tuple[int, ...]:
        return tuple(n + 1 for n in self.shape)

    @property
    def n_dofs(self) -> int:
        return math.prod(self.node_shape) * self.dim

    def element_apply(self, ue: torch.Tensor) -> torch.Tensor:
        """K_e u_e for all cells: (n_cells, kd, k) -> (n_cells, kd, k)."""
        if self.cells is not None:
            return torch.bmm(self.cells, ue)
        m, kd, k = ue.shape
        ye = (ue.transpose(1, 2).reshape(m * k, kd) @ self.Ke).reshape(m, k, kd)
        return (ye * self.scale[:, None, None]).transpose(1, 2)

    def apply(self, u: torch.Tensor) -> torch.Tensor:
        """A u for node arrays (*node_shape, dim, k), identity on inactive dofs."""
        a = self.active[..., None]
        ue = gather(u * a, self.shape, self.offsets)
        y = scatter(self.element_apply(ue), self.shape, self.offsets, self.dim)
        return torch.where(a, y, u)

    def element_diagonal(self) -> torch.Tensor:
        """Diagonals of the element matrices (n_cells, kd)."""
        if self.cells is not None:
            return torch.diagonal(self.cells, dim1=1, dim2=2)
        return self.scale[:, None] * torch.diagonal(self.Ke)[None, :]

    def to(self, dtype) -> GridLevel:
        conv = {
            k: (getattr(self, k).to(dtype) if getattr(self, k) is not None else None)
            for k in ("Ke", "scale", "cells", "diag", "inv_diag", "chol")
        }
        return GridLevel(
            self.shape,
            self.dim,
            self.offsets,
            self.active,
            bounds=self.bounds,
            factors=self.factors,
            **conv,
        )


# ---------------------------------------------------------------------------- the hierarchy
class GridMultigrid:
    """Multigrid-preconditioned CG for elasticity on a structured grid.

    Parameters
    ----------
    element : the grid's :class:`~torchfem.elements.Element` (Quad4 or Hexa8).
    shape : cells per axis.
    fixed : (n_dofs,) bool, constrained dofs (homogeneous Dirichlet).
    Ke : (kd, kd) shared element matrix, with ``scale`` (n_cells,) per-cell factors; or
    cell_matrices : (n_cells, kd, kd) per-cell element matrices (e.g. per-cell material).
    precision : dtype of the V-cycle (default float32; the outer CG runs in the input's dtype).
    coarse_size : a level with at most this many dofs is solved by dense Cholesky.
    degree : Chebyshev smoother degree (pre- and post-smoothing).
    cycle : ``"V"`` or ``"W"`` (two coarse corrections per level; fewer CG iterations on
        thin-walled high-contrast 2D designs, about the same time, see docs/performance.md).

    Example
    -------
    >>> import torch
    >>> from torchfem import Elasticity, Grid
    >>> grid = Grid((8, 4, 4))
    >>> model = Elasticity(grid).fix(where=lambda x: x[:, 0] < 1e-9)
    >>> Ke = model.element_stiffness()[0]
    >>> mg = GridMultigrid(grid.element, grid.shape, model.fixed, Ke=Ke,
    ...                    scale=torch.ones(grid.n_cells), coarse_size=100)
    >>> len(mg.levels)
    3
    """

    def __init__(
        self,
        element,
        shape,
        fixed: torch.Tensor,
        *,
        Ke: torch.Tensor | None = None,
        scale: torch.Tensor | None = None,
        cell_matrices: torch.Tensor | None = None,
        precision: torch.dtype | None = torch.float32,
        coarse_size: int = 3000,
        degree: int = 2,
        cycle: str = "V",
    ):
        self.shape = tuple(int(s) for s in shape)
        self.dim = len(self.shape)
        self.element = element
        self.offsets = _corner_offsets(element)
        self.degree = int(degree)
        if self.degree < 1:
            raise TorchFEMError(f"Chebyshev degree must be >= 1, got {degree}")
        if cycle not in ("V", "W"):
            raise TorchFEMError(f"cycle must be 'V' or 'W', got {cycle!r}")
        self.cycle = cycle
        node_shape = tuple(n + 1 for n in self.shape)
        free = ~fixed.reshape(*node_shape, self.dim)
        if (Ke is None) == (cell_matrices is None):
            raise TorchFEMError("give Ke with scale, or cell_matrices")
        self.free = free
        fine = GridLevel(self.shape, self.dim, self.offsets, free)
        if Ke is not None:
            if scale is None:
                raise TorchFEMError("Ke needs a per-cell scale")
            fine.Ke, fine.scale = Ke.detach(), scale.detach().to(Ke.dtype)
        else:
            fine.cells = cell_matrices.detach()
        self.dtype = fine.Ke.dtype if fine.Ke is not None else fine.cells.dtype
        self.precision = precision or self.dtype
        self._finish_level(fine)
        self.fine = fine
        levels = [fine]
        while levels[-1].n_dofs > coarse_size:
            factors = tuple(2 if n > 1 else 1 for n in levels[-1].shape)
            if all(f == 1 for f in factors):
                break
            levels[-1].factors = factors
            levels.append(self._coarsen(levels[-1], factors))
        self._factor_coarsest(levels[-1])
        for lvl in levels[:-1]:
            lvl.bounds = self._chebyshev_bounds(lvl)
        # the V-cycle's copies in the working precision (the fine one shares the masks)
        self.levels = [
            lvl if self.precision == self.dtype else lvl.to(self.precision) for lvl in levels
        ]
        self.info: dict = {"levels": len(levels), "shapes": [lvl.shape for lvl in levels]}

    # ------------------------------------------------------------------ setup
    def _finish_level(self, lvl: GridLevel) -> None:
        de = lvl.element_diagonal()[..., None]  # (m, kd, 1)
        diag = scatter(de, lvl.shape, self.offsets, self.dim)[..., 0]
        active = lvl.active & (diag > 0)
        lvl.active = active
        lvl.diag = torch.where(active, diag, torch.ones_like(diag))
        lvl.inv_diag = 1.0 / lvl.diag

    def _coarsen(self, lvl: GridLevel, factors) -> GridLevel:
        P = local_prolongations(self.element, factors).to(self.dtype).to(lvl.active.device)
        nch = P.shape[0]
        coarse_shape = tuple(-(-n // f) for n, f in zip(lvl.shape, factors, strict=True))
        kd = P.shape[1]
        mask = gather(lvl.active[..., None].to(self.dtype), lvl.shape, self.offsets)[..., 0]
        if lvl.Ke is not None:
            # shared matrix: Kc = Σ_c s_child(c) Pcᵀ K0 Pc, then fix the cells touching masks
            M = (P.transpose(1, 2) @ lvl.Ke @ P).reshape(nch, kd * kd)
            s = _group_children(lvl.scale[:, None], lvl.shape, factors)[..., 0]  # (mc, nch)
            Kc = (s @ M).reshape(-1, kd, kd)
            partial = torch.nonzero((mask < 1).any(1)).reshape(-1)
            if len(partial):
                Dm = mask[partial]
                Kb = lvl.scale[partial, None, None] * (
                    Dm[:, :, None] * lvl.Ke * Dm[:, None, :] - lvl.Ke
                )
                parent, child = self._parent_child(partial, lvl.shape, factors)
                Pb = P[child]
                Kc.index_add_(0, parent, Pb.transpose(1, 2) @ Kb @ Pb)
        else:
            Kf = lvl.cells * (mask[:, :, None] * mask[:, None, :])
            Kch = _group_children(Kf, lvl.shape, factors)  # (mc, nch, kd, kd)
            Kc = (P.transpose(1, 2)[None] @ Kch @ P[None]).sum(1)
        # symmetrize against round-off so the coarse solves stay symmetric
        Kc = 0.5 * (Kc + Kc.transpose(1, 2))
        coarse_active = torch.ones(
            *(n + 1 for n in coarse_shape), self.dim, dtype=torch.bool, device=Kc.device
        )
        new = GridLevel(coarse_shape, self.dim, self.offsets, coarse_active, cells=Kc)
        self._finish_level(new)
        return new

    @staticmethod
    def _parent_child(cells: torch.Tensor, shape, factors):
        idx = []
        rem = cells
        for n in reversed(shape):
            idx.append(rem % n)
            rem = rem // n
        idx = idx[::-1]
        coarse = [-(-n // f) for n, f in zip(shape, factors, strict=True)]
        parent = torch.zeros_like(cells)
        child = torch.zeros_like(cells)
        for i, f, c in zip(idx, factors, coarse, strict=True):
            parent = parent * c + i // f
            child = child * f + i % f
        return parent, child

    def _factor_coarsest(self, lvl: GridLevel) -> None:
        n = lvl.n_dofs
        ids = torch.arange(n, device=lvl.active.device).reshape(*lvl.node_shape, self.dim, 1)
        dofs = gather(ids, lvl.shape, self.offsets)[..., 0]  # (m, kd)
        Ke = lvl.cells if lvl.cells is not None else lvl.scale[:, None, None] * lvl.Ke
        mask = gather(lvl.active[..., None], lvl.shape, self.offsets)[..., 0]
        Ke = Ke * (mask[:, :, None] & mask[:, None, :])
        A = Ke.new_zeros(n, n)
        kd = dofs.shape[1]
        A.index_put_(
            (
                dofs[:, :, None].expand(-1, -1, kd).reshape(-1),
                dofs[:, None, :].expand(-1, kd, -1).reshape(-1),
            ),
            Ke.reshape(-1),
            accumulate=True,
        )
        inactive = ~lvl.active.reshape(-1)
        A[inactive, inactive] = 1.0
        L, err = torch.linalg.cholesky_ex(A.double())
        if int(err) != 0:
            raise UnderConstrainedError(
                "multigrid: the coarsest operator is not positive definite; the structure may "
                "be under-constrained"
            )
        lvl.chol = L.to(self.dtype)

    def _chebyshev_bounds(self, lvl: GridLevel, steps: int = 12) -> tuple[float, float]:
        """Bounds on the spectrum of diag⁻¹A for the smoother, from Lanczos on
        diag^-½ A diag^-½ (Ritz values approach the largest eigenvalue from below)."""
        g = torch.Generator(device="cpu").manual_seed(0)
        v = torch.rand(lvl.n_dofs, generator=g, dtype=self.dtype).to(lvl.active.device)
        v = v.reshape(*lvl.node_shape, self.dim, 1) * lvl.active[..., None]
        sq = lvl.inv_diag.sqrt()[..., None]
        v = v / torch.linalg.vector_norm(v)
        alphas, betas = [], []
        v_prev, beta = torch.zeros_like(v), 0.0
        for _ in range(min(steps, int(lvl.active.sum()))):
            w = sq * lvl.apply(sq * v)
            alpha = float((w * v).sum())
            w = w - alpha * v - beta * v_prev
            alphas.append(alpha)
            beta = float(torch.linalg.vector_norm(w))
            if beta < 1e-12 * abs(alpha):
                break
            betas.append(beta)
            v_prev, v = v, w / beta
        k = len(alphas)
        T = np.diag(alphas) + np.diag(betas[: k - 1], 1) + np.diag(betas[: k - 1], -1)
        lmax = float(np.linalg.eigvalsh(T).max()) * 1.1
        return 0.1 * lmax, lmax

    # ------------------------------------------------------------------ cycle
    def _smooth(self, lvl: GridLevel, b: torch.Tensor, x: torch.Tensor | None):
        """Chebyshev iteration of ``degree`` steps on A x = b, preconditioned by the diagonal."""
        lo, hi = lvl.bounds
        theta, delta = 0.5 * (hi + lo), 0.5 * (hi - lo)
        sigma = theta / delta
        rho = 1.0 / sigma
        r = b.clone() if x is None else b - lvl.apply(x)
        d = (lvl.inv_diag[..., None] * r) / theta
        x = d if x is None else x + d
        for _ in range(self.degree - 1):
            r = r - lvl.apply(d)
            rho_new = 1.0 / (2.0 * sigma - rho)
            d = (rho_new * rho) * d + (2.0 * rho_new / delta) * (lvl.inv_diag[..., None] * r)
            rho = rho_new
            x = x + d
        return x

    def _prolong(self, fine: GridLevel, xc: torch.Tensor) -> torch.Tensor:
        for a, f in enumerate(fine.factors):
            if f == 2:
                xc = _prolong_axis(xc, a, fine.node_shape[a])
        return xc * fine.active[..., None]

    def _restrict(self, fine: GridLevel, coarse: GridLevel, r: torch.Tensor) -> torch.Tensor:
        r = r * fine.active[..., None]
        for a, f in enumerate(fine.factors):
            if f == 2:
                r = _restrict_axis(r, a, coarse.node_shape[a])
        return r

    def _vcycle(self, i: int, b: torch.Tensor) -> torch.Tensor:
        lvl = self.levels[i]
        if i == len(self.levels) - 1:
            k = b.shape[-1]
            x = torch.cholesky_solve(b.reshape(-1, k), lvl.chol)
            return x.reshape(b.shape)
        x = self._smooth(lvl, b, None)
        r = b - lvl.apply(x)
        coarse = self.levels[i + 1]
        bc = self._restrict(lvl, coarse, r)
        xc = self._vcycle(i + 1, bc)
        if self.cycle == "W" and i + 2 < len(self.levels):
            # W-cycle: a second coarse correction on the remaining coarse residual
            xc = xc + self._vcycle(i + 1, bc - coarse.apply(xc))
        x = x + self._prolong(lvl, xc)
        return self._smooth(lvl, b, x)

    # ------------------------------------------------------------------ public
    def _as_nodes(self, x: torch.Tensor) -> torch.Tensor:
        return x.reshape(*self.fine.node_shape, self.dim, x.shape[-1])

    def matvec(self, x: torch.Tensor) -> torch.Tensor:
        """The fine operator (identity on fixed dofs) on (n_dofs, k) in the input dtype."""
        return self.fine.apply(self._as_nodes(x)).reshape(x.shape)

    def precondition(self, r: torch.Tensor) -> torch.Tensor:
        """One V-cycle on (n_dofs, k)."""
        z = self._vcycle(0, self._as_nodes(r).to(self.precision))
        return z.reshape(r.shape).to(r.dtype)

    def solve(
        self,
        b: torch.Tensor,
        *,
        rtol: float = 1e-10,
        max_iter: int | None = None,
        x0: torch.Tensor | None = None,
    ):
        """Solve A x = b for (n_dofs,) or (n_dofs, k) right-hand sides (fixed dofs: x = b
        there, which is zero for masked loads). Raises ConvergenceError if CG stops early.

        ``x0`` (same shape as ``b``) starts CG, e.g. from the previous design iteration's
        displacements; its fixed-dof entries are replaced by ``b``'s."""
        vec = b.dim() == 1
        B = b[:, None] if vec else b
        X0 = None
        if x0 is not None:
            if x0.shape != b.shape:
                raise TorchFEMError(f"x0 has shape {tuple(x0.shape)}, b has {tuple(b.shape)}")
            X0 = (x0[:, None] if vec else x0).to(B)
            fixed = (~self.free).reshape(-1, 1)
            X0 = torch.where(fixed, B, X0)
        loose = (self.free & ~self.fine.active).reshape(-1)
        if loose.any() and (B[loose] != 0).any():
            raise UnderConstrainedError(
                "load on dofs that no cell stiffens (only zero-stiffness cells around them)"
            )
        x = pcg(
            self.matvec,
            B,
            self.precondition,
            rtol=rtol,
            max_iter=max_iter or 500,
            x0=X0,
            name="multigrid",
            info=self.info,
            flexible=True,
        )
        return x[:, 0] if vec else x


@register_backend("multigrid")
def _multigrid(pattern, values, *, rtol=1e-10, max_iter=None, multigrid=None, **context):
    """CG on the assembled matrix, preconditioned by a geometric multigrid V-cycle of the
    structured grid. ``multigrid`` (context) is a callable returning a :class:`GridMultigrid`
    for the same matrix (Elasticity passes one for Grid meshes) and ``free_dofs`` maps the
    reduced dofs to the grid's."""
    if multigrid is None:
        raise TorchFEMError(
            "the multigrid backend needs a structured Grid (Elasticity on a Grid passes one); "
            "use 'amg' for unstructured meshes"
        )
    mg: GridMultigrid = multigrid()
    free_dofs = context["free_dofs"]
    A = pattern.torch(values)
    n_full = mg.fine.n_dofs
    info: dict = {"levels": len(mg.levels)}

    def precond(r):
        full = r.new_zeros(n_full, r.shape[1])
        full[free_dofs] = r
        return mg.precondition(full)[free_dofs]

    def apply(b, x0=None):
        return pcg(
            lambda x: A @ x,
            b,
            precond,
            rtol=rtol,
            max_iter=max_iter or 500,
            x0=x0,
            name="multigrid",
            info=info,
            flexible=True,
        )

    return Solver(apply, "multigrid", info, iterative=True)
