"""The macro-scale model of a two-scale :class:`Problem`: cells in property space.

Every macro cell ``i`` holds ``p_i = [ρ_i, e_i]`` (:class:`~designs.twoscale.gamut.Gamut`'s
names). The optimizer sees ``x`` (n_cells, n_free) in [0, 1]: the normalized coordinates of
``p`` that the gamut's box leaves free (the analytic gamut holds ν fixed). The smoothing filter
of the paper (§6.1) acts on each normalized coordinate, then ``p = lower + x̃ (upper − lower)``.
The stiffness of a cell is the gamut's Voigt tensor of ``p`` (relative to E0) plus ``E_min``
times the isotropic solid's (void stays regular), and the equilibrium ``K(p) u = f`` is
:meth:`torchfem.Elasticity.solve` with per-cell tensors ``C``, whose backward is the adjoint
solve: every function below is a plain torch function of ``x``, differentiable by autograd.

Functions (Zhu et al. 2017, §6):

- compliance ``C_c = fᵀu`` (eq. 14);
- target term ``C_d = (u − û)ᵀ D (u − û) / ûᵀ D û`` (eq. 13, scaled so that u = 0 scores 1);
- mass ``M = mean ρ`` (cells of one size: the mass fraction of the domain) and the mass term
  ``(M − M̂)²`` (eq. 11);
- the gamut constraints ``Φ(p_i) ≤ 0``, one per cell.
"""

from __future__ import annotations

import torch

from torchfem import Grid
from torchfem.errors import TorchFEMError
from torchfem.filters import DensityFilter

from ..compliance.model import _elasticity, _nodes
from .gamut import Gamut, stiffness_2d
from .problem import Problem

__all__ = ["TwoScaleModel", "project_to_gamut"]

MODULI = ("E", "Ex", "Ey", "G", "Gxy")


def project_to_gamut(gamut: Gamut, p: torch.Tensor, free=None, *, steps: int = 30) -> torch.Tensor:
    """``p`` (n, k) moved onto ``Φ ≤ 0`` where it lies outside: Newton steps along ∇Φ
    (``p ← p − Φ ∇Φ / |∇Φ|²``, a signed distance's gradient has unit length) over the
    coordinates ``free`` ((k,) bool; default those the box leaves free), clipped to the box.
    Rows already inside are returned as they are. No gradient."""
    lo, hi = gamut.lower.to(p), gamut.upper.to(p)
    free = (hi > lo) if free is None else free.to(p.device)
    p = p.detach().clone()
    for _ in range(steps):
        q = p.clone().requires_grad_(True)
        with torch.enable_grad():
            phi = gamut.phi(q)
            (grad,) = torch.autograd.grad(phi.sum(), q)
        out = phi.detach() > 0
        if not bool(out.any()):
            break
        grad = grad * free.to(p.dtype)
        norm2 = (grad**2).sum(1).clamp_min(1e-12)
        step = (phi.detach().clamp_min(0) / norm2)[:, None] * grad
        # a little past the boundary, so that round-off leaves the point inside
        p = torch.where(out[:, None], p - 1.05 * step, p)
        p = torch.maximum(torch.minimum(p, hi), lo)
    return p


class TwoScaleModel:
    """The FE model, the filter and the functions of a two-scale design.

    Parameters
    ----------
    problem : the problem.
    gamut : its :class:`~designs.twoscale.gamut.Gamut`.
    device, dtype : where the tensors live (float64 by default).
    backend : linear solver backend for :meth:`torchfem.Elasticity.solve`.

    Attributes
    ----------
    problem, gamut, grid, elasticity : what the model is made of.
    free : (k,) bool, the property coordinates the optimizer moves.
    constants : (k,) bool, the free ones after the density.
    n_cells, n_free : cells, and free coordinates per cell.
    force : (n_dofs,) the load.
    target, weight : (n_dofs,) the target displacements û and the diagonal of D.
    """

    def __init__(self, problem: Problem, gamut: Gamut, *, device=None, dtype=torch.float64,
                 backend: str = "auto"):  # fmt: skip
        p = problem
        self.problem, self.gamut = p, gamut
        self.grid = grid = Grid(p.shape, cell_size=p.cell_size, dtype=dtype, device=device)
        self.elasticity = _elasticity(p, grid, backend)
        self.force = self.elasticity.forces[0].clone()
        self.lower = gamut.lower.to(dtype=dtype, device=grid.device)
        self.upper = gamut.upper.to(dtype=dtype, device=grid.device)
        self.free = self.upper > self.lower
        if not bool(self.free[0]):
            raise TorchFEMError("the gamut fixes the density: nothing to design")
        self.constants = self.free.clone()
        self.constants[0] = False
        self.n_cells, self.n_free = grid.n_cells, int(self.free.sum())
        self.filter = DensityFilter(grid, p.rmin) if p.rmin > 0 else None
        solid = torch.tensor([[1.0, p.nu]], dtype=dtype, device=grid.device)
        self.void = p.E_min * stiffness_2d("isotropic", solid)[0]
        self.target, self.weight = self._targets()
        self.solves = 0

    def _targets(self):
        grid = self.grid
        target = torch.zeros(grid.n_dofs, dtype=grid.dtype, device=grid.device)
        weight = torch.zeros_like(target)
        for t in self.problem.targets:
            nodes = _nodes(t, grid, "targets")
            for a, axis in enumerate("xy"):
                if axis in t.dofs:
                    target[nodes * 2 + a] = t.displacement[a]
                    weight[nodes * 2 + a] = t.weight
        if self.problem.objective == "target" and float((weight * target**2).sum()) == 0:
            raise TorchFEMError("the targets ask for no displacement (all zero or weight 0)")
        return target, weight

    # ------------------------------------------------------------------ design fields
    def properties(self, x: torch.Tensor) -> torch.Tensor:
        """``p`` (n_cells, k) of the design ``x`` (n_cells, n_free): filtered, then scaled to
        the gamut's box; the fixed coordinates at their value."""
        if self.filter is not None:
            smooth = range(x.shape[1]) if self.problem.smooth == "all" else range(1)
            x = torch.stack(
                [self.filter(x[:, j]) if j in smooth else x[:, j] for j in range(x.shape[1])],
                dim=1,
            )
        p = self.lower.expand(x.shape[0], -1).clone()
        span = (self.upper - self.lower)[self.free]
        p[:, self.free] = self.lower[self.free] + x * span
        return p

    def design(self, p: torch.Tensor) -> torch.Tensor:
        """The normalized free coordinates (n_cells, n_free) of properties ``p`` (unfiltered)."""
        span = (self.upper - self.lower)[self.free]
        return ((p[:, self.free] - self.lower[self.free]) / span).clamp(0, 1)

    def initial(self) -> torch.Tensor:
        """The start (n_cells, n_free): every cell at the start density (``start``, else the
        mass budget or target) with the other coordinates at the middle of the box, projected
        onto the gamut along the constants (the density kept)."""
        p = self.problem
        rho = p.start or p.volfrac or p.mass_target
        mid = (self.lower + self.upper) / 2
        mid[0] = min(max(rho, float(self.lower[0])), float(self.upper[0]))
        cells = mid.expand(self.n_cells, -1).clone()
        return self.design(self.feasible(cells))

    def feasible(self, p: torch.Tensor) -> torch.Tensor:
        """``p`` moved onto the gamut where it lies outside, along the constants first (the
        density, hence the mass, kept), then along every free coordinate where that could not
        reach it (:func:`project_to_gamut`)."""
        return project_to_gamut(self.gamut, project_to_gamut(self.gamut, p, self.constants))

    # ------------------------------------------------------------------ physics
    def stiffness(self, p: torch.Tensor) -> torch.Tensor:
        """Voigt tensors (n_cells, 3, 3) of the cells, in units of E0 · (the gamut's). Moduli
        are floored at 1e-12 first (the orthotropic law divides by them; void is E_min's)."""
        moduli = torch.tensor([n in MODULI for n in self.gamut.names], device=p.device)
        p = torch.where(moduli, p.clamp_min(1e-12), p)
        return self.problem.E0 * (self.gamut.stiffness(p) + self.void)

    def displacements(self, p: torch.Tensor) -> torch.Tensor:
        """``u`` (n_dofs,) of ``K(p) u = f``, differentiable in ``p`` (the adjoint solve)."""
        self.solves += 1
        sol = self.elasticity.solve(C=self.stiffness(p), forces=self.force)
        return sol.u.reshape(-1)

    def compliance(self, u: torch.Tensor) -> torch.Tensor:
        """``fᵀu`` (eq. 14)."""
        return (self.force * u).sum()

    def target_error(self, u: torch.Tensor) -> torch.Tensor:
        """``(u − û)ᵀ D (u − û) / ûᵀ D û`` (eq. 13, 1 at u = 0)."""
        scale = (self.weight * self.target**2).sum()
        return (self.weight * (u - self.target) ** 2).sum() / scale

    @staticmethod
    def mass(p: torch.Tensor) -> torch.Tensor:
        """Mean density (the mass fraction of the domain)."""
        return p[:, 0].mean()

    def phi(self, p: torch.Tensor) -> torch.Tensor:
        """The gamut constraints ``Φ(p_i)`` (n_cells,), ≤ 0 inside."""
        return self.gamut.phi(p)

    def retract(self, q: torch.Tensor, steps: int = 4) -> tuple[torch.Tensor, torch.Tensor]:
        """``(p, outside)``: the properties ``q`` (n_cells, k) where they lie inside the gamut,
        else moved onto it by ``steps`` Newton steps ``p ← p − Φ(p) n`` with ``n = g / |g|²``,
        ``g`` the gradient ∇Φ(p) over the free coordinates (for a signed distance the first
        step lands on the nearest point of the gamut, the others correct for an interpolated
        field and for the box; a curved level set that is no distance, E − ρ³, may be
        overshot into its inside), each clipped to the box; ``outside`` is ``max(Φ(q), 0)``
        (n_cells,). The density moves too, so the mass a problem budgets is that of ``p``.

        Differentiable in ``q`` with each step's ``n`` held constant: the derivative of a step
        is ``I − n ∇Φᵀ``, the projection onto the boundary's tangent plane, exact on the
        boundary (Φ = 0) and first order beside it (the curvature term ``Φ ∂n/∂q`` is left
        out; a gamut interpolated on a grid has no finite second derivatives to give it)."""
        p, outside = q, None
        for _ in range(steps):
            with torch.enable_grad():
                probe = p.detach().requires_grad_(True)
                value = self.gamut.phi(probe)
                (grad,) = torch.autograd.grad(value.sum(), probe)
            # Φ(p) with its value and its gradient, without a second interpolation
            phi = value.detach() + (grad * (p - p.detach())).sum(1)
            if outside is None:
                outside = torch.relu(phi)
            if not bool((value > 0).any()):
                break
            grad = grad * self.free.to(grad.dtype)
            n = grad / (grad**2).sum(1, keepdim=True).clamp_min(1e-12)
            p = torch.minimum(torch.maximum(p - torch.relu(phi)[:, None] * n, self.lower),
                              self.upper)  # fmt: skip
        return p, outside

    def evaluate(self, x: torch.Tensor) -> dict:
        """``q`` (the filtered properties of ``x``), ``p`` (those the physics sees: ``q``, or
        with ``constraint = "projection"`` its :meth:`retract`), ``outside`` (how far ``q``
        lies outside the gamut; 0 for ``"al"``), ``u``, ``compliance``, ``target_error``
        (target problems), ``mass`` and ``phi`` (of ``q`` for ``"al"``, of ``p`` otherwise),
        each differentiable in ``x``."""
        q = self.properties(x)
        if self.problem.constraint == "projection":
            p, outside = self.retract(q)
        else:
            p, outside = q, torch.zeros_like(q[:, 0])
        u = self.displacements(p)
        out = {"q": q, "p": p, "outside": outside, "u": u}
        out.update(compliance=self.compliance(u), mass=self.mass(p), phi=self.phi(p))
        if self.problem.objective == "target":
            out["target_error"] = self.target_error(u)
        return out

    def objective(self, state: dict, start: dict) -> torch.Tensor:
        """The objective of the problem, each term over its value at the ``start`` state:
        ``C_c / C_c0`` (minimum compliance) or ``C_d / C_d0 + compliance_weight C_c / C_c0``,
        plus ``mass_weight (M − M̂)²``."""
        p = self.problem
        rel = state["compliance"] / start["compliance"]
        if p.objective == "compliance":
            f = rel
        else:
            f = state["target_error"] / start["target_error"] + p.compliance_weight * rel
        if p.mass_weight > 0:
            f = f + p.mass_weight * (state["mass"] - p.mass_target) ** 2
        return f
