"""The data term ½ Σ_k ‖S_k u_k(E) − ū_k‖² of eq. (8), differentiable in E through the core's
adjoint solve: every load case is a right-hand side of one factorization of K(E), and the backward
solves the adjoint systems with that same factorization.

The optimizers call :meth:`Fidelity.value_and_grad`, which on the CPU runs the direct path of
:mod:`.direct` (precomputed element matrices, PARDISO analysis once); :meth:`Fidelity.__call__` is
the torch-differentiable form of the same function (checked against each other in the tests).
"""

from __future__ import annotations

import numpy as np
import torch

from torchfem import Elasticity, Isotropic
from torchfem.errors import TorchFEMError

from . import direct
from .problem import Problem


class Fidelity:
    """Evaluate the fidelity and its gradient in the scaled variable x = E / E_ref.

    The value is ½ Σ_k ‖(S_k u_k − ū_k) / u_ref‖², with u_ref the largest target displacement
    (a vertex's norm): the paper's term divided by u_ref², so that it is dimensionless and
    independent of the load's magnitude (the problem is linear in the force).

    Parameters
    ----------
    problem : the :class:`~designs.material.Problem`.
    backend : linear solver backend. ``"default"``: the direct path (:mod:`.direct`) on the
        CPU when pypardiso is installed, else the core's automatic choice; any other name runs
        every evaluation through :meth:`__call__` with that core backend.
    need_targets : False only to compute synthetic targets.
    """

    def __init__(self, problem: Problem, backend: str = "default", *, need_targets: bool = True):
        mesh = problem.mesh
        self.problem = problem
        use_direct = need_targets and backend == "default" and direct.available(mesh.device)
        self.backend = "auto" if backend == "default" else backend
        self.model = Elasticity(mesh, Isotropic(E=problem.e_ref, nu=problem.nu))
        self.model.fix(problem.fixed)
        for k, lc in enumerate(problem.load_cases):
            self.model.add_force(lc.force_vertices, force=lc.forces.to(mesh.dtype), case=k)
        self.vertices = [lc.target_vertices.to(mesh.device) for lc in problem.load_cases]
        self.evaluations = 0
        if need_targets:
            if any(lc.targets is None for lc in problem.load_cases):
                raise TorchFEMError(
                    "every load case needs targets (or call with_synthetic_targets)"
                )
            self.targets = [lc.targets.to(mesh.device, mesh.dtype) for lc in problem.load_cases]
            self.u_ref = max(float(t.norm(dim=1).max()) for t in self.targets)
            if self.u_ref == 0:
                raise TorchFEMError("all target displacements are zero: nothing to match")
        self.direct = (
            direct.DirectFidelity(self.model, self.vertices, self.targets, self.u_ref)
            if use_direct
            else None
        )

    @property
    def unit_noise_fidelity(self) -> float:
        """The scaled fidelity of targets off by σ_k = each case's largest target displacement
        in every component: ½ Σ_k 3 c_k (max‖ū_k‖ / u_ref)². Noise of relative level η has the
        expected fidelity η² times this, and :meth:`misfit` divides by it."""
        return 0.5 * sum(
            t.numel() * (float(t.norm(dim=1).max()) / self.u_ref) ** 2 for t in self.targets
        )

    def misfit(self, value: float) -> float:
        """The data misfit of a fidelity ``value`` as a relative level: the RMS over observed
        components of (S u − ū) / max‖ū_k‖, comparable to the noise level η (Problem.noise)."""
        return float(np.sqrt(max(value, 0.0) / self.unit_noise_fidelity))

    @property
    def factorizations(self) -> int:
        """Numeric factorizations of the direct path (0 when it is off)."""
        return 0 if self.direct is None else self.direct.factorizations

    @property
    def cg_iterations(self) -> int:
        """CG iterations of the direct path's factorization reuse (0 when it is off)."""
        return 0 if self.direct is None else self.direct.cg_iterations

    @property
    def cg_solves(self) -> int:
        """Systems the direct path solved by CG on an earlier factor instead of refactorizing."""
        return 0 if self.direct is None else self.direct.cg_solves

    @property
    def n_cells(self) -> int:
        return self.problem.mesh.n_cells

    def displacements(self, x: torch.Tensor) -> torch.Tensor:
        """Displacements (n_cases, n_nodes, 3) for scaled moduli ``x`` (n_cells,); differentiable
        unless the direct path serves an ``x`` that needs no gradient."""
        self.evaluations += 1
        if self.direct is not None and not (torch.is_tensor(x) and x.requires_grad):
            xn = torch.as_tensor(x).detach().cpu().double().numpy()
            u = self.direct.displacements(xn)
            mesh = self.problem.mesh
            return torch.as_tensor(u, dtype=mesh.dtype, device=mesh.device)
        return self.model.solve(scale=x, backend=self.backend).u

    def observed(self, u: torch.Tensor) -> list[torch.Tensor]:
        """S_k u_k per case, each (c_k, 3)."""
        return [u[k, v] for k, v in enumerate(self.vertices)]

    def value(self, u: torch.Tensor) -> torch.Tensor:
        """The scaled fidelity for displacements ``u`` (differentiable)."""
        r = [(s - t) / self.u_ref for s, t in zip(self.observed(u), self.targets, strict=True)]
        return 0.5 * sum((ri**2).sum() for ri in r)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """½ Σ ‖(S u(x) − ū)/u_ref‖², differentiable in ``x``."""
        return self.value(self.displacements(x))

    def value_and_grad(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """Value and gradient for a numpy ``x`` (scipy's optimizers): one factorization, one
        forward and one adjoint multi-right-hand-side solve."""
        if self.direct is not None:
            self.evaluations += 1
            return self.direct.value_and_grad(np.asarray(x, dtype=np.float64))
        xt = torch.as_tensor(x, dtype=self.problem.mesh.dtype, device=self.problem.mesh.device)
        xt = xt.detach().requires_grad_(True)
        f = self(xt)
        (g,) = torch.autograd.grad(f, xt)
        return float(f.detach()), g.detach().cpu().numpy()

    def best_uniform(self) -> float:
        """The uniform scaled modulus x₀ minimising the fidelity: u(x₀) = u(1)/x₀ for a uniform
        material, so 1/x₀ = ⟨Su(1), ū⟩ / ‖Su(1)‖² (one solve)."""
        with torch.no_grad():
            ones = torch.ones(self.n_cells, dtype=self.problem.mesh.dtype)
            s = torch.cat([o.reshape(-1) for o in self.observed(self.displacements(ones))])
            t = torch.cat([t.reshape(-1) for t in self.targets])
            inv = float((s * t).sum() / (s * s).sum())
        if inv <= 0:
            raise TorchFEMError(
                "the targets point against the forces' deformation; check their signs"
            )
        return 1.0 / inv
