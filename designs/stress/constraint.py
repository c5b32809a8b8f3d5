"""A stress limit for any density design: one aggregated constraint ``c · agg(η σ / σ_lim) − 1
≤ 0`` on a :class:`designs.domain.DesignDomain` (Le et al. 2010's adaptive normalization), for
designs whose own objective is something else (compliance, appearance).

The compliance and the appearance problems take the stress design's keys (``sigma_allow``,
``pnorm_p``, ``ks_rho``, ``relaxation_q``, ``relaxation_eps``, ``normalization_alpha``; the two
that would collide with their own names are ``stress_method`` and ``stress_relaxation``,
:mod:`designs.stress_keys`). With ``sigma_allow`` set, :func:`stress_limit` gives their MMA/GCMMA
loop one more constraint, and the result reports the largest relaxed stress of the final design
and that of the thresholded design (:func:`designs.stress.thresholded_stress`). Stresses are in
the units of the problem's E0 times strain: the solid stress of a cell is ``E0 C_1 B_0 u_e`` at
its centroid. With ``sigma_allow`` unset nothing changes: no extra solve, the history and the
result records are those of the design without the keys.
"""

from __future__ import annotations

import torch

from torchfem.errors import TorchFEMError
from torchfem.stress import AdaptiveNormalization, aggregate, relaxation

from ..domain import DesignDomain
from .model import centroid_stress_operator, centroid_von_mises

__all__ = ["StressConstraint", "stress_limit"]


class StressConstraint:
    """The solid von Mises stress at the cells' centroids, relaxed by η(ρ), aggregated over
    the cells and the load cases and normalized towards its true maximum, as one constraint
    ``g ≤ 0``.

    Call it with the design variables ``x`` (n_vars,): it solves ``K(x) u = f(x)`` with
    autograd (the gradient comes from one adjoint solve) and returns ``g`` (scalar). Call
    :meth:`update` once per iteration, after the optimizer's step; ``last`` holds the largest
    relaxed stress ``max_stress`` (model units) and ``max_stress_ratio`` of the last call.

    Parameters
    ----------
    domain : the design domain (its FE model, interpolation law, filters).
    sigma_allow : the stress limit, in the units of the domain's E0 (the stiffness of the
        solid): the stress of a solid cell is ``E0 C_1 B_0 u_e``.
    method : ``"pnorm"`` or ``"ks"``; ``p``, ``rho`` their parameters.
    relaxation, q, eps : η(ρ): ``"stiffness"`` (E(ρ)/E0), ``"qp"`` or ``"epsilon"`` (see
        :func:`torchfem.stress.relaxation`).
    alpha : damping of the adaptive normalization.

    Examples
    --------
    >>> from designs.compliance import ComplianceModel, mbb
    >>> domain = ComplianceModel(mbb(12, 4, filter="density"))
    >>> limit = StressConstraint(domain, sigma_allow=2.0)
    >>> g = limit(domain.initial())
    >>> round(limit.last["max_stress"], 3) > 0
    True
    """

    def __init__(
        self,
        domain: DesignDomain,
        sigma_allow: float,
        *,
        method: str = "pnorm",
        p: float = 8.0,
        rho: float = 50.0,
        relaxation: str = "qp",
        q: float = 0.5,
        eps: float = 0.2,
        alpha: float = 0.5,
    ):
        if not sigma_allow > 0:
            raise TorchFEMError(f"sigma_allow must be positive, got {sigma_allow}")
        if method not in ("pnorm", "ks"):
            raise TorchFEMError(f"method must be 'pnorm' or 'ks', got {method!r}")
        self.domain, self.sigma_allow = domain, float(sigma_allow)
        self.method, self.p, self.rho = method, p, rho
        self.kind, self.q, self.eps = relaxation, q, eps
        self.normalization = AdaptiveNormalization(alpha)
        self.DB = centroid_stress_operator(domain.elasticity)
        self.cells = domain.inside & ~domain.passive_void
        self.last: dict = {}

    def _eta(self, x_phys, E):
        if self.kind == "stiffness":
            return E / self.domain.law["E0"]
        return relaxation(x_phys, self.kind, q=self.q, eps=self.eps)

    def measure(self, x: torch.Tensor) -> torch.Tensor:
        """The relaxed stress ratios η σ / σ_lim of the constrained cells in every load case,
        (n_cases · n_constrained,), differentiable. Without gradients (GCMMA's inner checks)
        the displacements are the domain's last solve when the stiffness and the loads are the
        same, so a check after the objective's evaluation costs no second solve."""
        d = self.domain
        x_phys, x_fe = d.physical(x)
        E, F = d.stiffness(x_fe), d.forces(x_fe)
        if torch.is_grad_enabled() and (E.requires_grad or F.requires_grad):
            u = d.elasticity.solve(E, forces=F).u.reshape(F.shape[0], -1)
            d.solves += 1
        else:
            u = d.displacements(E, F)
        eta = self._eta(x_phys, E)[self.cells]
        E0 = d.law["E0"]
        vm = [centroid_von_mises(d.elasticity, self.DB, uk, E0)[self.cells] for uk in u]
        return (eta * torch.stack(vm) / self.sigma_allow).reshape(-1)

    def max_stress(self, x: torch.Tensor) -> float:
        """The largest relaxed stress η σ_vm (model units) of design ``x``, any load case."""
        with torch.no_grad():
            return float(self.measure(x).max()) * self.sigma_allow

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        m = self.measure(x)
        agg = aggregate(m, self.method, p=self.p, rho=self.rho)
        c = 1.0 if self.normalization.c is None else self.normalization.c
        peak = float(m.detach().max())
        self.last = {"max_stress_ratio": peak, "max_stress": peak * self.sigma_allow,
                     "aggregate": float(agg.detach())}  # fmt: skip
        return c * agg - 1

    def update(self) -> float:
        """Move the normalization to the last call's maximum; returns the new factor."""
        return self.normalization.update(self.last["max_stress_ratio"], self.last["aggregate"])

    def state_dict(self) -> dict:
        return self.normalization.state_dict()

    def load_state_dict(self, state: dict) -> None:
        self.normalization.load_state_dict(state)


def stress_limit(domain: DesignDomain, problem) -> StressConstraint | None:
    """The problem's stress constraint on ``domain`` (its keys of :mod:`designs.stress_keys`),
    or None when ``problem.sigma_allow`` is unset."""
    if problem.sigma_allow is None:
        return None
    return StressConstraint(
        domain,
        problem.sigma_allow,
        method=problem.stress_method,
        p=problem.pnorm_p,
        rho=problem.ks_rho,
        relaxation=problem.stress_relaxation,
        q=problem.relaxation_q,
        eps=problem.relaxation_eps,
        alpha=problem.normalization_alpha,
    )
