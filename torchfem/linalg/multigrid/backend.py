"""The ``multigrid`` backend of :func:`torchfem.linalg.factorize`: CG on an assembled matrix,
preconditioned by the cycle of a :class:`~.solver.GridMultigrid` of the same grid."""

from __future__ import annotations

from ...errors import TorchFEMError
from ..backends import Solver, pcg, register_backend
from .solver import GridMultigrid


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
