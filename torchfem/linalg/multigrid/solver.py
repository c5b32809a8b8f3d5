"""The multigrid-preconditioned conjugate gradient of a structured grid: the hierarchy's
V- or W-cycle as the preconditioner of a (flexible) CG in the input's dtype."""

from __future__ import annotations

import torch

from ...errors import TorchFEMError, UnderConstrainedError
from ..backends import pcg
from .hierarchy import GridLevel, build_levels, fine_level
from .smoother import chebyshev_bounds, chebyshev_smooth
from .structured import corner_offsets, prolong_axis, restrict_axis

__all__ = ["GridMultigrid"]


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

    Examples
    --------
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
        self.offsets = corner_offsets(element)
        self.degree = int(degree)
        if self.degree < 1:
            raise TorchFEMError(f"Chebyshev degree must be >= 1, got {degree}")
        if cycle not in ("V", "W"):
            raise TorchFEMError(f"cycle must be 'V' or 'W', got {cycle!r}")
        self.cycle = cycle
        node_shape = tuple(n + 1 for n in self.shape)
        self.free = ~fixed.reshape(*node_shape, self.dim)
        fine = fine_level(
            self.shape, self.offsets, self.free, Ke=Ke, scale=scale, cell_matrices=cell_matrices
        )
        self.dtype = fine.Ke.dtype if fine.Ke is not None else fine.cells.dtype
        self.precision = precision or self.dtype
        self.fine = fine
        levels = build_levels(fine, element, self.dtype, coarse_size)
        # the V-cycle's copies in the working precision (the fine one shares the masks)
        self.levels = [
            lvl if self.precision == self.dtype else lvl.to(self.precision) for lvl in levels
        ]
        # the smoother's bounds (10 % margins) from Lanczos on the working copies: in float32
        # these products cost half the float64 ones, the largest setup item at 10⁶ cells
        for lvl, work in zip(levels[:-1], self.levels[:-1], strict=True):
            lvl.bounds = work.bounds = chebyshev_bounds(work, self.precision)
        self.info: dict = {"levels": len(levels), "shapes": [lvl.shape for lvl in levels]}

    # ------------------------------------------------------------------ cycle
    def _prolong(self, fine: GridLevel, xc: torch.Tensor) -> torch.Tensor:
        for a, f in enumerate(fine.factors):
            if f == 2:
                xc = prolong_axis(xc, a, fine.node_shape[a])
        return xc * fine.active[..., None]

    def _restrict(self, fine: GridLevel, coarse: GridLevel, r: torch.Tensor) -> torch.Tensor:
        r = r * fine.active[..., None]
        for a, f in enumerate(fine.factors):
            if f == 2:
                r = restrict_axis(r, a, coarse.node_shape[a])
        return r

    def _vcycle(self, i: int, b: torch.Tensor) -> torch.Tensor:
        lvl = self.levels[i]
        if i == len(self.levels) - 1:
            k = b.shape[-1]
            x = torch.cholesky_solve(b.reshape(-1, k), lvl.chol)
            return x.reshape(b.shape)
        x = chebyshev_smooth(lvl, b, None, self.degree)
        r = b - lvl.apply(x)
        coarse = self.levels[i + 1]
        bc = self._restrict(lvl, coarse, r)
        xc = self._vcycle(i + 1, bc)
        if self.cycle == "W" and i + 2 < len(self.levels):
            # W-cycle: a second coarse correction on the remaining coarse residual
            xc = xc + self._vcycle(i + 1, bc - coarse.apply(xc))
        x = x + self._prolong(lvl, xc)
        return chebyshev_smooth(lvl, b, x, self.degree)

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
