"""Optimizers in the ``torch.optim`` style for bound- and inequality-constrained design problems.

``step(closure)``: the closure returns ``(objective, constraints)`` computed from the parameters
(``g <= 0`` feasible); the optimizer differentiates them with autograd. Param groups carry
``lower``, ``upper`` and ``move``; per-parameter state is saved by ``state_dict()``.

* :class:`OC` — optimality criteria with bisection (top88), one constraint.
* :class:`MMA` — method of moving asymptotes (Svanberg 1987).
* :class:`GCMMA` — globally convergent MMA with inner loops (Svanberg 2002).
* :func:`minimize_properties` — local subspace projection for property-matching least squares
  (Musialski et al. 2016), with full-space Levenberg–Marquardt and BFGS for comparison; it
  returns a :class:`SubspaceResult`.

The building blocks stay importable from their modules: the MMA subproblem solvers from
:mod:`torchfem.optim.subproblem` (``subsolv``, ``dual_subsolv``, ``primal_dual_subsolv``),
``kkt_residual`` from :mod:`torchfem.optim.mma`, ``oc_update`` from :mod:`torchfem.optim.oc`,
``least_norm_basis`` and ``diagonal_dominance`` from :mod:`torchfem.optim.subspace`.
"""

from .gcmma import GCMMA
from .mma import MMA
from .oc import OC
from .subspace import SubspaceResult, minimize_properties

__all__ = ["GCMMA", "MMA", "OC", "SubspaceResult", "minimize_properties"]
