"""The data term ½ Σ_k ‖S_k u_k(E) − ū_k‖² of eq. (8), differentiable in E through the core's
adjoint solve: every load case is a right-hand side of one factorization of K(E), and the backward
solves the adjoint systems with that same factorization.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import torch

from torchfem import Elasticity, Isotropic
from torchfem.errors import TorchFEMError

from . import solver as _solver  # registers the "pardiso-reuse" backend
from .problem import Problem


def default_backend(device: torch.device) -> str:
    """``pardiso-reuse`` on CPU when pypardiso is installed, else the core's automatic choice."""
    if device.type == "cpu" and importlib.util.find_spec("pypardiso") is not None:
        return _solver.NAME
    return "auto"


class Fidelity:
    """Evaluate the fidelity and its gradient in the scaled variable x = E / E_ref.

    The value is ½ Σ_k ‖(S_k u_k − ū_k) / u_ref‖², with u_ref the largest target displacement
    (a vertex's norm): the paper's term divided by u_ref², so that it is dimensionless and
    independent of the load's magnitude (the problem is linear in the force).

    Parameters
    ----------
    problem : the :class:`~designs.material.Problem`.
    backend : linear solver backend; ``"default"`` picks :func:`default_backend`.
    need_targets : False only to compute synthetic targets.
    """

    def __init__(self, problem: Problem, backend: str = "default", *, need_targets: bool = True):
        mesh = problem.mesh
        self.problem = problem
        self.backend = default_backend(mesh.device) if backend == "default" else backend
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

    @property
    def n_cells(self) -> int:
        return self.problem.mesh.n_cells

    def displacements(self, x: torch.Tensor) -> torch.Tensor:
        """Displacements (n_cases, n_nodes, 3) for scaled moduli ``x`` (n_cells,)."""
        self.evaluations += 1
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
