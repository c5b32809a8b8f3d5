"""The local step methods of :func:`~torchfem.optim.subspace.minimize_properties`:
Levenberg–Marquardt and BFGS on a least-squares or general objective of properties φ, taken in
the full space or in a subspace, with the evaluations of φ and its Jacobian counted the way
Musialski et al. (2016) count them; the checks of the optimizer's options, the inner loop's view
of a subspace and the transport of BFGS curvature from one subspace to the next.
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
    """Levenberg–Marquardt steps until a stop reason (at most ``max_steps``), the damping
    starting from μ = 1e-3."""
    mu = 1e-3
    for _ in range(max_steps):
        why, mu = _lm_step(state, ev, obj, tol, gtol, max_evals, space, tau, mu)
        if why:
            return why
    return "steps"


def _lm_step(state, ev, obj, tol, gtol, max_evals, space, tau, mu):
    """One Levenberg–Marquardt step: scaled-identity damping in the full space, Marquardt's
    diagonal scaling in subspaces; μ shrinks after an accepted step and grows after each
    rejected trial. Returns (stop reason or None after an accepted step, the new μ)."""
    why = state.done(tol, gtol)
    if why:
        return why, mu
    if tau is not None and diagonal_dominance(state.J, state.active) < tau:
        return "decorrelated", mu
    r = obj.residuals(state.phi)
    Jr = (obj.weights.sqrt() / obj.scales)[:, None] * state.J
    A = Jr.T @ Jr
    g = Jr.T @ r
    d = torch.diagonal(A).clone()
    if space == "full":
        # Levenberg's damping μ·mean(diag A)·I (as MATLAB's lsqnonlin): in an underdetermined
        # space it tends to the least-norm Gauss–Newton step, where Marquardt's diag(A) would
        # let insensitive parameters take huge steps
        d = torch.full_like(d, float(d.mean()) + 1e-300)
    else:
        # in a subspace every β_i steers one property: Marquardt's scaling by diag(GᵀG)
        d = d.clamp_min(1e-9 * float(d.max()) + 1e-300)
    while True:
        if ev.n_full + ev.n_sub >= max_evals:
            return "budget", mu
        step = -torch.linalg.solve(A + mu * torch.diag(d), g)
        x_new = state.x + step
        phi, J = _eval(ev, state, x_new, space)
        f_new = math.inf if J is None else obj.value_and_grad(phi)[0]
        if f_new < state.f:
            state.accept(x_new, phi, J, f_new, obj.value_and_grad(phi)[1], space)
            return None, max(mu / 3.0, 1e-12)
        mu *= 4.0
        if mu > 1e12:
            return "stalled", mu
        if float(step.norm()) <= 1e-14 * (1.0 + float(state.x.norm())):
            return "stalled", mu


class _BfgsMemory:
    """What BFGS carries from one step to the next: the inverse Hessian ``H`` (None: a scaled
    identity at the next step), whether it is still the initial guess (``first``) and the
    gradient ``g`` at the current point."""

    def __init__(self, state, H=None):
        self.H = H
        self.first = H is None
        self.g = state.J.T @ state.df

    def state_dict(self) -> dict:
        return {"H": _clone(self.H), "first": self.first, "g": self.g.clone()}

    def load_state_dict(self, saved: dict) -> None:
        self.H, self.first, self.g = _clone(saved["H"]), bool(saved["first"]), saved["g"].clone()


def _clone(t):
    return None if t is None else t.clone()


def _bfgs(state, ev, obj, tol, gtol, max_evals, space, tau, max_steps):
    """BFGS on the inverse Hessian with Armijo backtracking, at most ``max_steps`` steps. The
    start is ``state.H`` when set (the curvature carried over from the previous subspace),
    else a scaled identity whose first step changes f by a fraction of its value (the usual
    Nocedal–Wright start); the final inverse Hessian is left in ``state.H``."""
    memory = _BfgsMemory(state, getattr(state, "H", None))
    why = None
    for _ in range(max_steps):
        why = _bfgs_step(state, memory, ev, obj, tol, gtol, max_evals, space, tau)
        if why:
            break
    state.H = memory.H
    return why or "steps"


def _bfgs_step(state, memory, ev, obj, tol, gtol, max_evals, space, tau):
    """One BFGS step from ``state`` with the curvature in ``memory`` (updated in place);
    returns a stop reason, or None after an accepted step."""
    why = state.done(tol, gtol)
    if why:
        return why
    if tau is not None and diagonal_dominance(state.J, state.active) < tau:
        return "decorrelated"
    n, g = len(state.x), memory.g
    if memory.H is None:
        memory.first = True
        gn = float(g.norm())
        memory.H = torch.eye(n, dtype=g.dtype, device=g.device) * (
            min(1.0, max(abs(state.f), 1e-12) / max(gn * gn, 1e-300))
        )
    p = -memory.H @ g
    slope = float(g @ p)
    if slope >= 0:  # not a descent direction: restart with steepest descent
        memory.H = None
        p, slope = -g, -float(g @ g)
    a = 1.0
    while True:
        if ev.n_full + ev.n_sub >= max_evals:
            return "budget"
        x_new = state.x + a * p
        phi, J = _eval(ev, state, x_new, space)
        f_new = math.inf if J is None else obj.value_and_grad(phi)[0]
        if f_new <= state.f + 1e-4 * a * slope:
            break
        a *= 0.3
        if a < 1e-10:
            return "stalled"
    df = obj.value_and_grad(phi)[1]
    g_new = J.T @ df
    sk, yk = x_new - state.x, g_new - g
    sy = float(sk @ yk)
    if sy > 1e-12 * float(sk.norm() * yk.norm()):
        if memory.first or memory.H is None:  # rescale the initial guess by the curvature seen
            memory.H = torch.eye(n, dtype=g.dtype, device=g.device) * (sy / float(yk @ yk))
            memory.first = False
        rho = 1.0 / sy
        I = torch.eye(n, dtype=g.dtype, device=g.device)
        V = I - rho * torch.outer(sk, yk)
        memory.H = V @ memory.H @ V.T + rho * torch.outer(sk, sk)
    f_old = state.f
    state.accept(x_new, phi, J, f_new, df, space)
    memory.g = g_new
    if space == "full" and obj.user is not None and f_old - f_new <= tol * abs(f_old):
        return "tolerance"  # the function tolerance of a general objective, per step
    return None


def _start(x0, method, tau, targets, objective) -> torch.Tensor:
    """The start point (m,) of :func:`minimize_properties`, after checking its options."""
    if method not in ("lm", "qn"):
        raise TorchFEMError(f"method must be 'lm' or 'qn', got {method!r}")
    if not 0.0 < tau < 1.0:
        raise TorchFEMError(f"tau must be in (0, 1), got {tau}")
    x = torch.as_tensor(x0).detach().clone()
    if not torch.is_floating_point(x):
        x = x.double()
    if x.dim() != 1:
        raise TorchFEMError(f"x0 must be a 1-D tensor (m,), got shape {tuple(x.shape)}")
    if objective is None and targets is None:
        raise TorchFEMError("give targets (least squares) or an objective function of φ")
    if objective is not None and method == "lm":
        raise TorchFEMError("Levenberg–Marquardt needs a least-squares objective: use method='qn'")
    return x


def _objective(k, targets, weights, scales, objective, opts) -> _Objective:
    """The objective of :func:`minimize_properties` for k properties, its inputs checked."""
    tgt = torch.zeros(k, **opts) if targets is None else torch.as_tensor(targets, **opts)
    if tgt.shape != (k,):
        raise TorchFEMError(f"targets must have shape ({k},), got {tuple(tgt.shape)}")
    w = torch.ones(k, **opts) if weights is None else torch.as_tensor(weights, **opts)
    if w.shape != (k,) or (w <= 0).any():
        raise TorchFEMError(f"weights must be {k} positive values")
    if scales is None:
        if (tgt == 0).any() or objective is not None:
            raise TorchFEMError(
                "give scales (the size of one unit of each property) when a target is zero or "
                "the objective is a general function"
            )
        s = tgt.abs()
    else:
        s = torch.as_tensor(scales, **opts)
        if s.shape != (k,) or (s <= 0).any():
            raise TorchFEMError(f"scales must be {k} positive values")
    return _Objective(tgt, w, s, objective)


class _SubState:
    """The inner loop's view: x is β, Jacobians are G = (∂φ/∂α) B; accepted steps are recorded
    on the outer state."""

    def __init__(self, outer: _State):
        self.outer = outer
        self.obj = outer.obj

    def start(self, outer, B):
        self.B = B
        self.origin = outer.x
        self.x = torch.zeros(B.shape[1], dtype=B.dtype, device=B.device)
        self.phi, self.f, self.df = outer.phi, outer.f, outer.df
        self.J = outer.J @ B  # = diag(γ) up to round-off
        self.active = B.abs().sum(0) > 0

    def accept(self, x, phi, J, f, df, space):
        self.x, self.phi, self.J, self.f, self.df = x, phi, J, f, df
        self.outer.accept(self.origin + self.B @ x, phi, self.outer.J, f, df, space)

    def done(self, tol, gtol, J=None):
        return _State.done(self, tol, gtol, J)

    @property
    def callback(self):
        return None


def _transport(H: torch.Tensor, G_old: torch.Tensor, G_new: torch.Tensor) -> torch.Tensor | None:
    """Carry a BFGS inverse Hessian from one subspace to the next.

    f depends on β only through φ, and to first order dφ = G_old dβ_old = G_new dβ_new at the
    point where the basis changes, so dβ_new = T dβ_old with T = G_new⁺ G_old and the inverse
    Hessian becomes T H Tᵀ (the change of variables of a quadratic model). Coordinates that T
    does not reach (a property that was inactive before) get the mean curvature scale of the
    others. Returns None (restart from a scaled identity) if the result is not positive
    definite.
    """
    T = torch.linalg.pinv(G_new) @ G_old
    H_new = T @ H @ T.T
    H_new = 0.5 * (H_new + H_new.T)
    reached = T.abs().sum(1) > 1e-12 * float(T.abs().max().clamp_min(1e-300))
    if not reached.any():
        return None
    if not reached.all():
        scale = float(torch.diagonal(H_new)[reached].mean())
        H_new[~reached, :] = 0.0
        H_new[:, ~reached] = 0.0
        idx = torch.nonzero(~reached).flatten()
        H_new[idx, idx] = scale
    ev = torch.linalg.eigvalsh(H_new)
    if not bool(torch.isfinite(ev).all()) or float(ev.min()) <= 1e-12 * float(ev.max()):
        return None
    return H_new
