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

Modules: :mod:`.structured` (gathers, scatters and the grid transfers), :mod:`.hierarchy` (the
levels and their Galerkin coarsening), :mod:`.smoother` (Chebyshev), :mod:`.solver`
(:class:`GridMultigrid`: the cycle and the preconditioned CG) and :mod:`.backend` (the
``multigrid`` backend on assembled matrices, registered on import).
"""

from . import backend as _backend  # noqa: F401  (registers the 'multigrid' backend)
from .hierarchy import GridLevel
from .solver import GridMultigrid
from .structured import gather, local_prolongations, scatter

# the per-axis transfers under the private names the tests import
from .structured import prolong_axis as _prolong_axis  # noqa: F401
from .structured import restrict_axis as _restrict_axis  # noqa: F401

__all__ = ["GridLevel", "GridMultigrid", "gather", "local_prolongations", "scatter"]
