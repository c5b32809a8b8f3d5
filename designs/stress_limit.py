"""A stress limit for designs whose objective is something else (compliance, appearance).

The compliance and the appearance problems take the stress design's keys (``sigma_allow``,
``pnorm_p``, ``ks_rho``, ``relaxation_q``, ``relaxation_eps``, ``normalization_alpha``; the two
that would collide with their own names are ``stress_method`` and ``stress_relaxation``). With
``sigma_allow`` set, the design's MMA/GCMMA loop gets one more constraint, the aggregated
relaxed stress of :class:`designs.stress.StressConstraint` (``c · agg(η σ_vm / σ_lim) − 1 ≤ 0``,
Le et al. 2010's adaptive normalization), here over every load case, and the result reports the
largest relaxed stress of the final design and that of the design thresholded at 0.5
(:func:`thresholded_stress`, a fresh solve). Stresses are in the units of the problem's E0 (the
solid's modulus) times strain: the solid stress of a cell is ``E0 C_1 B_0 u_e`` at its centroid.
With ``sigma_allow`` unset (the default) nothing changes: no extra solve, the history and the
result records are those of the design without the keys.
"""

from __future__ import annotations

import torch

from .domain import DesignDomain
from .stress.constraint import StressConstraint
from .stress.model import centroid_stress_operator, centroid_von_mises

__all__ = ["StressLimit", "stress_limit", "thresholded_stress"]


class StressLimit(StressConstraint):
    """:class:`designs.stress.StressConstraint` over every load case of the domain: the
    relaxed stress ratios of all cases are aggregated together (one constraint that bounds the
    largest stress of any case).

    Without gradients (GCMMA's inner checks) the displacements come from the domain's last
    solve when the stiffness and the loads are the same (the compliance of the same design has
    just solved them), so a check costs no second solve.
    """

    def measure(self, x: torch.Tensor) -> torch.Tensor:
        """The relaxed stress ratios η σ / σ_lim, (n_cases · n_constrained,), differentiable."""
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


def stress_limit(domain: DesignDomain, problem) -> StressLimit | None:
    """The problem's stress constraint on ``domain``, or None when ``problem.sigma_allow`` is
    unset."""
    if problem.sigma_allow is None:
        return None
    return StressLimit(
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


def thresholded_stress(domain: DesignDomain, x_phys: torch.Tensor, level: float = 0.5) -> dict:
    """The check of a design by a fresh solve: cells of ``x_phys`` (n_cells,) above ``level``
    (inside the domain) solid, the others void (the interpolation's E_min; the self-weight of
    the thresholded design).

    Returns ``von_mises`` (n_cells,): the solid cells' von Mises stress at the centroid, the
    largest over the load cases (NaN at void cells); ``max_von_mises`` over the solid cells;
    ``volume_fraction`` of the thresholded design.
    """
    el = domain.elasticity
    with torch.no_grad():
        solid = (x_phys.detach() > level) & domain.inside
        rho = solid.to(x_phys.dtype)
        E, F = domain.stiffness(rho), domain.forces(rho)
        u = el.solve(E, forces=F).u.reshape(F.shape[0], -1)
        domain.solves += 1
        DB = centroid_stress_operator(el)
        E0 = domain.law["E0"]
        vm = torch.stack([centroid_von_mises(el, DB, uk, E0) for uk in u]).amax(0)
        vm = torch.where(solid, vm, vm.new_tensor(float("nan")))
    return {
        "von_mises": vm,
        "max_von_mises": float(torch.nan_to_num(vm, nan=0.0).max()),
        "volume_fraction": float(domain._volume_fraction(rho)),
    }
