"""Optimizers in the ``torch.optim`` style for bound- and inequality-constrained design problems.

``step(closure)``: the closure returns ``(objective, constraints)`` computed from the parameters
(``g <= 0`` feasible); the optimizer differentiates them with autograd. Param groups carry
``lower``, ``upper`` and ``move``; per-parameter state is saved by ``state_dict()``.

* :class:`OC` — optimality criteria with bisection (top88), one constraint.
* :class:`MMA` — method of moving asymptotes (Svanberg 1987).
* :class:`GCMMA` — globally convergent MMA with inner loops (Svanberg 2002).
* :func:`minimize_properties` — local subspace projection for property-matching least squares
  (Musialski et al. 2016), with full-space Levenberg–Marquardt and BFGS for comparison.
"""

from .mma import GCMMA, MMA, dual_subsolv, kkt_residual, primal_dual_subsolv, subsolv
from .oc import OC, oc_update
from .subspace import SubspaceResult, diagonal_dominance, least_norm_basis, minimize_properties

__all__ = [
    "GCMMA",
    "MMA",
    "OC",
    "SubspaceResult",
    "diagonal_dominance",
    "dual_subsolv",
    "kkt_residual",
    "least_norm_basis",
    "minimize_properties",
    "oc_update",
    "primal_dual_subsolv",
    "subsolv",
]
