"""The local step methods of :func:`~torchfem.optim.subspace.minimize_properties`:
Levenberg–Marquardt and BFGS on a least-squares or general objective of properties φ, taken in
the full space or in a subspace, with the evaluations of φ and its Jacobian counted the way
Musialski et al. (2016) count them.
"""

from __future__ import annotations

import math
import time
import warnings

import torch

from ..errors import TorchFEMError

__all__ = ["diagonal_dominance"]


def diagonal_dominance(G: torch.Tensor, active: torch.Tensor | None = None) -> float:
    """(1/k) Σ_i |G_ii| / Σ_j |G_ij| of a square (k, k) matrix: 1 for diagonal matrices.

    ``active`` (k,) bool restricts the mean to some rows (inactive properties, see
    :func:`least_norm_basis`); an inactive row that gains a gradient counts as not dominated.
    """
    A = G.abs()
    ratio = torch.diagonal(A) / A.sum(1).clamp_min(1e-300)
    if active is not None:
        grown = (~active) & (A.sum(1) > 0)
        ratio = torch.where(grown, torch.zeros_like(ratio), ratio)
        ratio = ratio[active | grown]
    return float(ratio.mean())


class _Evaluator:
    """φ and its Jacobian at a point of the full space or of the current subspace, counted."""

    def __init__(self, properties, k_expected=None):
        self.properties = properties
        self.n_full = 0
        self.n_sub = 0
        self.k = k_expected
        self.batched = True

    def __call__(self, x: torch.Tensor, origin=None, basis=None):
        x = x.detach().requires_grad_(True)
        with torch.enable_grad():
            alpha = x if basis is None else origin + basis @ x
            phi = self.properties(alpha)
            if not isinstance(phi, torch.Tensor) or phi.dim() != 1:
                raise TorchFEMError("properties(x) must return a 1-D tensor (k,)")
            if not torch.isfinite(phi).all():
                phi_d = phi.detach()
                jac = None
            else:
                jac = self._jacobian(phi, x)
                phi_d = phi.detach()
        if basis is None:
            self.n_full += 1
        else:
            self.n_sub += 1
        return phi_d, jac

    def _jacobian(self, phi: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """(k, len(x)): the k backward passes as one batched (vmap-ed) backward where every op
        of the graph has a batching rule (one pass through the graph for all rows), else row
        by row."""
        if not phi.requires_grad:
            return torch.zeros(len(phi), len(x), dtype=x.dtype, device=x.device)
        if self.batched and len(phi) > 1:
            eye = torch.eye(len(phi), dtype=phi.dtype, device=phi.device)
            try:
                with warnings.catch_warnings():
                    # a missing batching rule means a slow per-row fallback: use ours instead
                    warnings.simplefilter("error", UserWarning)
                    (g,) = torch.autograd.grad(
                        phi, x, eye, retain_graph=True, is_grads_batched=True, allow_unused=True
                    )
                return (
                    torch.zeros(len(phi), len(x), dtype=x.dtype, device=x.device)
                    if g is None
                    else g
                )
            except (RuntimeError, UserWarning, NotImplementedError):
                self.batched = False
        rows = []
        for i in range(len(phi)):
            (g,) = torch.autograd.grad(phi[i], x, retain_graph=i < len(phi) - 1, allow_unused=True)
            rows.append(torch.zeros_like(x) if g is None else g)
        return torch.stack(rows)


class _Objective:
    """f(φ) and ∂f/∂φ: the weighted least squares Σ ω ((φ − φ*)/s)² or a user function."""

    def __init__(self, targets, weights, scales, objective):
        self.targets, self.weights, self.scales, self.user = targets, weights, scales, objective

    @property
    def least_squares(self) -> bool:
        return self.user is None

    def residuals(self, phi):
        return self.weights.sqrt() * (phi - self.targets) / self.scales

    def value_and_grad(self, phi):
        if self.user is None:
            r = self.residuals(phi)
            return float((r * r).sum()), 2 * r * self.weights.sqrt() / self.scales
        p = phi.detach().requires_grad_(True)
        with torch.enable_grad():
            f = self.user(p)
            (g,) = torch.autograd.grad(f, p)
        return float(f.detach()), g


class _State:
    def __init__(self, x, phi, J, obj, t0, callback):
        self.x, self.phi, self.J = x, phi, J
        self.f, self.df = obj.value_and_grad(phi)
        self.obj = obj
        self.t0 = t0
        self.callback = callback
        self.reason = "budget"
        self.steps = 0
        self.outer = 0
        self.history = {"objective": [self.f], "space": ["full"], "time": [0.0]}

    def accept(self, x, phi, J, f, df, space):
        self.x, self.phi, self.J, self.f, self.df = x, phi, J, f, df
        self.steps += 1
        self.history["objective"].append(f)
        self.history["space"].append(space)
        self.history["time"].append(time.perf_counter() - self.t0)
        if self.callback is not None:
            self.callback({"x": x, "properties": phi, "objective": f, "space": space})

    def done(self, tol, gtol, J=None) -> str | None:
        if self.obj.least_squares:
            if float(self.obj.residuals(self.phi).abs().max()) <= tol:
                return "tolerance"
        g = (self.J if J is None else J).T @ self.df
        if float(g.norm()) <= gtol:
            return "stationary"
        return None


def _eval(ev, state, x, space):
    if space == "sub":
        return ev(x, state.origin, state.B)
    return ev(x)


def _lm(state, ev, obj, tol, gtol, max_evals, space, tau, max_steps):
    """Levenberg–Marquardt: scaled-identity damping in the full space, Marquardt's diagonal
    scaling in subspaces; steps until a stop reason."""
    mu = 1e-3
    for _ in range(max_steps):
        why = state.done(tol, gtol)
        if why:
            return why
        if tau is not None and diagonal_dominance(state.J, state.active) < tau:
            return "decorrelated"
        r = obj.residuals(state.phi)
        Jr = (obj.weights.sqrt() / obj.scales)[:, None] * state.J
        A = Jr.T @ Jr
        g = Jr.T @ r
        d = torch.diagonal(A).clone()
        if space == "full":
            # Levenberg's damping μ·mean(diag A)·I (as MATLAB's lsqnonlin): in an
            # underdetermined space it tends to the least-norm Gauss–Newton step, where
            # Marquardt's diag(A) would let insensitive parameters take huge steps
            d = torch.full_like(d, float(d.mean()) + 1e-300)
        else:
            # in a subspace every β_i steers one property: Marquardt's scaling by diag(GᵀG)
            d = d.clamp_min(1e-9 * float(d.max()) + 1e-300)
        while True:
            if ev.n_full + ev.n_sub >= max_evals:
                return "budget"
            step = -torch.linalg.solve(A + mu * torch.diag(d), g)
            x_new = state.x + step
            phi, J = _eval(ev, state, x_new, space)
            f_new = math.inf if J is None else obj.value_and_grad(phi)[0]
            if f_new < state.f:
                state.accept(x_new, phi, J, f_new, obj.value_and_grad(phi)[1], space)
                mu = max(mu / 3.0, 1e-12)
                break
            mu *= 4.0
            if mu > 1e12:
                return "stalled"
            if float(step.norm()) <= 1e-14 * (1.0 + float(state.x.norm())):
                return "stalled"
    return "steps"


def _bfgs(state, ev, obj, tol, gtol, max_evals, space, tau, max_steps):
    """BFGS on the inverse Hessian with Armijo backtracking. The start is ``state.H`` when set
    (the curvature carried over from the previous subspace), else a scaled identity whose first
    step changes f by a fraction of its value (the usual Nocedal–Wright start); the final
    inverse Hessian is left in ``state.H``."""
    n = len(state.x)
    H = getattr(state, "H", None)
    first = H is None
    g = state.J.T @ state.df
    why = None
    for _ in range(max_steps):
        why = state.done(tol, gtol)
        if why:
            break
        if tau is not None and diagonal_dominance(state.J, state.active) < tau:
            why = "decorrelated"
            break
        if H is None:
            first = True
            gn = float(g.norm())
            H = torch.eye(n, dtype=g.dtype, device=g.device) * (
                min(1.0, max(abs(state.f), 1e-12) / max(gn * gn, 1e-300))
            )
        p = -H @ g
        slope = float(g @ p)
        if slope >= 0:  # not a descent direction: restart with steepest descent
            H = None
            p, slope = -g, -float(g @ g)
        a = 1.0
        while True:
            if ev.n_full + ev.n_sub >= max_evals:
                why = "budget"
                break
            x_new = state.x + a * p
            phi, J = _eval(ev, state, x_new, space)
            f_new = math.inf if J is None else obj.value_and_grad(phi)[0]
            if f_new <= state.f + 1e-4 * a * slope:
                break
            a *= 0.3
            if a < 1e-10:
                why = "stalled"
                break
        if why:
            break
        df = obj.value_and_grad(phi)[1]
        g_new = J.T @ df
        sk, yk = x_new - state.x, g_new - g
        sy = float(sk @ yk)
        if sy > 1e-12 * float(sk.norm() * yk.norm()):
            if first or H is None:  # rescale the initial guess by the observed curvature
                H = torch.eye(n, dtype=g.dtype, device=g.device) * (sy / float(yk @ yk))
                first = False
            rho = 1.0 / sy
            I = torch.eye(n, dtype=g.dtype, device=g.device)
            V = I - rho * torch.outer(sk, yk)
            H = V @ H @ V.T + rho * torch.outer(sk, sk)
        f_old = state.f
        state.accept(x_new, phi, J, f_new, df, space)
        g = g_new
        if space == "full" and obj.user is not None and f_old - f_new <= tol * abs(f_old):
            why = "tolerance"  # the function tolerance of a general objective, per step
            break
    state.H = H
    return why or "steps"
