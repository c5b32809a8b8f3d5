"""Local subspace projection for property-matching shape optimization.

Musialski et al. 2016, "Non-linear shape optimization using local subspace projections" (§4.3).
A shape with m design parameters α has k ≪ m properties φ(α) (natural frequencies, centre of
mass …) that should reach targets φ*. The problem is heavily underdetermined, so instead of
optimizing all of α, each outer iteration builds a local basis B (m × k) from the least-norm
solution of (∂φ/∂α) B̃ = I_k, B = B̃ diag(γ), and optimizes k parameters β with α = α₀ + Bβ.
Each β_i then steers one property φ_i. The inner loop stops at a minimum, or when the diagonal
dominance of G = ∂φ/∂β drops below τ (the β's no longer act independently); B is rebuilt there.
With BFGS on a general objective f(φ) the inverse Hessian is carried into the new subspace
(re-expressed in its β, see ``_transport``) instead of restarting from a scaled identity: where a
minimum is approached only asymptotically (shape walls saturating at their bounds) every
subspace decorrelates after a step or two, and restarts would throw the curvature away each
time. Least squares restart (a fresh subspace's Gauss–Newton Hessian is isotropic in β).

:func:`minimize_properties` runs it (``subspace=True``) or a plain full-space method for
comparison (``subspace=False``), with Levenberg–Marquardt (``method="lm"``, least squares only) or
BFGS quasi-Newton (``method="qn"``). Evaluations are counted the way the paper's tables do:
``n_full`` evaluations of φ with its Jacobian in the full space, ``n_sub`` in the subspace.

Gradients come from autograd: ``properties`` is any differentiable torch function. With
reverse-mode autograd a Jacobian costs k backward passes whichever space it is taken in, so the
gain here is in the number of iterations, not the cost of one (the paper's forward differentiation
made full-space gradients m/k times dearer).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import torch

from ..errors import TorchFEMError

__all__ = [
    "SubspaceResult",
    "diagonal_dominance",
    "least_norm_basis",
    "minimize_properties",
]


@dataclass(frozen=True)
class SubspaceResult:
    """Outcome of :func:`minimize_properties`.

    Attributes
    ----------
    x : (m,) final design parameters (in the parameterization current at the end, see
        ``recentre``).
    properties : (k,) property values φ at ``x``.
    objective : final objective value.
    converged : whether the stopping tolerance was met (not just a stall or the budget).
    reason : why it stopped.
    outer_iterations : number of subspace projections (B computations); 0 for full-space runs.
    iterations : accepted steps in total.
    n_full, n_sub : evaluations of φ (with Jacobian) in the full space and in subspaces.
    seconds : wall time.
    history : per accepted step: ``objective``, ``space`` ("full"/"sub"), ``time``.
    """

    x: torch.Tensor
    properties: torch.Tensor
    objective: float
    converged: bool
    reason: str
    outer_iterations: int
    iterations: int
    n_full: int
    n_sub: int
    seconds: float
    history: dict = field(default_factory=dict)


def least_norm_basis(jacobian: torch.Tensor, gamma: torch.Tensor) -> torch.Tensor:
    """B = B̃ diag(γ) with B̃ the least-norm solution of J B̃ = I_k (paper eq. 5).

    Parameters
    ----------
    jacobian : (k, m) ∂φ/∂α, k ≤ m.
    gamma : (k,) scales: a unit step in β_i changes φ_i by γ_i (to first order).

    Returns
    -------
    (m, k) basis. B̃ = Jᵀ(JJᵀ)⁻¹, computed by a QR factorization of Jᵀ for stability. A
    property whose gradient is exactly zero (e.g. the split of a locked pair of repeated
    eigenvalues, which is identically zero while they coincide) gets a zero column: it is inactive
    until its gradient appears.
    """
    k, m = jacobian.shape
    if k > m:
        raise TorchFEMError(f"the subspace needs k <= m properties, got k={k} > m={m}")
    active = _active_rows(jacobian)
    Ja = jacobian[active]
    Q, R = torch.linalg.qr(Ja.T)  # Jᵀ = QR, J = RᵀQᵀ → B̃ = Q R⁻ᵀ
    diag = torch.diagonal(R).abs()
    if len(diag) == 0 or float(diag.min()) <= 1e-10 * float(diag.max()):
        raise TorchFEMError(
            "the property Jacobian is rank-deficient: some properties do not depend on the design "
            "parameters (or two depend on them identically); drop or merge them"
        )
    Bt = jacobian.new_zeros(m, k)
    Bt[:, active] = torch.linalg.solve_triangular(R, Q.T, upper=True).T
    return Bt * gamma


def _active_rows(J: torch.Tensor) -> torch.Tensor:
    norms = J.norm(dim=1)
    return norms > 1e-12 * float(norms.max().clamp_min(1e-300))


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


# ---------------------------------------------------------------------------------------------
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
        of the graph has a batching rule (10–20 % faster for the mass properties), else row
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


def minimize_properties(
    properties: Callable[[torch.Tensor], torch.Tensor],
    x0: torch.Tensor,
    *,
    targets=None,
    weights=None,
    scales=None,
    objective: Callable[[torch.Tensor], torch.Tensor] | None = None,
    method: str = "lm",
    subspace: bool = True,
    tau: float = 0.75,
    tol: float = 1e-4,
    gtol: float = 1e-10,
    max_outer: int = 50,
    max_inner: int = 30,
    max_evals: int = 400,
    recentre: Callable[[torch.Tensor], torch.Tensor] | None = None,
    callback: Callable[[dict], None] | None = None,
) -> SubspaceResult:
    """Drive properties φ(x) to targets, in local subspaces (paper §4.3) or the full space.

    Parameters
    ----------
    properties : differentiable function x (m,) -> φ (k,).
    x0 : (m,) start.
    targets : (k,) φ*; with it the objective is Σ_i ω_i ((φ_i − φ*_i)/s_i)² (paper eq. 11 with
        s = φ*).
    weights : (k,) ω (default 1).
    scales : (k,) s, the size of a unit of each property (default |φ*|; needed where φ* = 0 or
        for a general ``objective``). The subspace uses γ_i = ω_i s_i.
    objective : optional scalar function of φ (k,) replacing the least squares (e.g. eq. 12);
        only with ``method="qn"``.
    method : ``"lm"`` (Levenberg–Marquardt, least squares) or ``"qn"`` (BFGS with Armijo
        backtracking).
    subspace : project to local k-dimensional subspaces (True) or optimize all of x (False).
    tau : diagonal-dominance threshold of G = ∂φ/∂β below which B is recomputed (0.5 < τ < 1).
    tol : convergence: every scaled residual |φ_i − φ*_i|/s_i ≤ tol (least squares), or a
        relative objective decrease below ``tol`` over an outer iteration, however it ended
        (general objective; over one step in the full space).
    gtol : convergence at a stationary point: ‖∇f‖ ≤ gtol.
    max_outer, max_inner, max_evals : budgets (outer iterations, steps per subspace, total
        evaluations of φ).
    recentre : optional ``x -> x'`` called at the start of every outer iteration (subspace) or
        once (full space) to re-express the current shape in a re-centred parameterization
        (the constraint mapping of paper §5.3); it must return the parameters of the same shape.
    callback : called after every accepted step with a dict (``x``, ``properties``,
        ``objective``, ``space``).

    Returns
    -------
    :class:`SubspaceResult`.

    Example
    -------
    Two properties of five parameters, φ = (Σx², x₀ + x₁), to targets (1, 1):

    >>> import torch
    >>> phi = lambda x: torch.stack([(x * x).sum(), x[0] + x[1]])
    >>> r = minimize_properties(phi, torch.full((5,), 0.3, dtype=torch.float64),
    ...                         targets=[1.0, 1.0], tol=1e-10)
    >>> r.converged, [round(float(v), 8) for v in r.properties]
    (True, [1.0, 1.0])
    """
    if method not in ("lm", "qn"):
        raise TorchFEMError(f"method must be 'lm' or 'qn', got {method!r}")
    if not 0.0 < tau < 1.0:
        raise TorchFEMError(f"tau must be in (0, 1), got {tau}")
    x = torch.as_tensor(x0).detach().clone()
    if not torch.is_floating_point(x):
        x = x.double()
    if x.dim() != 1:
        raise TorchFEMError(f"x0 must be a 1-D tensor (m,), got shape {tuple(x.shape)}")
    opts = dict(dtype=x.dtype, device=x.device)
    if objective is None and targets is None:
        raise TorchFEMError("give targets (least squares) or an objective function of φ")
    if objective is not None and method == "lm":
        raise TorchFEMError("Levenberg–Marquardt needs a least-squares objective: use method='qn'")
    t0 = time.perf_counter()
    if recentre is not None:
        x = torch.as_tensor(recentre(x), **opts).detach().clone()
    ev = _Evaluator(properties)
    phi, J = ev(x)
    k = len(phi)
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
    obj = _Objective(tgt, w, s, objective)
    if J is None:
        raise TorchFEMError("properties are not finite at the start point x0")
    state = _State(x, phi, J, obj, t0, callback)
    if subspace:
        _run_subspace(
            state,
            ev,
            obj,
            method,
            tau,
            tol,
            gtol,
            max_outer,
            max_inner,
            max_evals,
            recentre,
            s,
            w,
            opts,
        )
    else:
        step = _lm if method == "lm" else _bfgs
        state.reason = step(
            state, ev, obj, tol, gtol, max_evals, space="full", tau=None, max_steps=max_evals
        )
    return SubspaceResult(
        x=state.x,
        properties=state.phi,
        objective=state.f,
        converged=state.reason in ("tolerance", "stationary"),
        reason=state.reason,
        outer_iterations=state.outer,
        iterations=state.steps,
        n_full=ev.n_full,
        n_sub=ev.n_sub,
        seconds=time.perf_counter() - t0,
        history=state.history,
    )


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


def _run_subspace(
    state, ev, obj, method, tau, tol, gtol, max_outer, max_inner, max_evals, recentre, s, w, opts
):
    gamma = w * s
    sub = _SubState(state)
    f_outer = state.f
    H = None  # BFGS inverse Hessian of the last subspace, in its β coordinates
    for outer in range(max_outer):
        why = state.done(tol, gtol)
        if why:
            state.reason = why
            return
        if outer > 0:
            if recentre is not None:
                x = torch.as_tensor(recentre(state.x), **opts).detach().clone()
                phi, J = ev(x)
                state.x, state.phi, state.J = x, phi, J
                state.f, state.df = obj.value_and_grad(phi)
            else:
                phi, J = ev(state.x)  # the full Jacobian at the new point: one full evaluation
                state.J = J
        if ev.n_full + ev.n_sub >= max_evals:
            state.reason = "budget"
            return
        try:
            B = least_norm_basis(state.J, gamma)
        except TorchFEMError:
            if outer == 0:
                raise
            state.reason = "rank-deficient"  # the properties became locally dependent
            return
        state.outer += 1
        G_end = sub.J if H is not None else None
        sub.start(state, B)
        if method == "qn":
            sub.H = None if H is None else _transport(H, G_end, sub.J)
            inner = _bfgs(sub, ev, obj, tol, gtol, max_evals, "sub", tau, max_inner)
            # least squares restart from a scaled identity: in a fresh subspace G = diag(γ),
            # so the Gauss–Newton Hessian 2 GᵀWG/s² is isotropic and a stale model only hurts
            # (the 64-harmonic bar needed 39 evaluations with it, 16 without); a general
            # objective's curvature in φ is unknown and worth keeping
            keep = obj.user is not None and inner != "stalled"
            H = sub.H if keep else None
        else:
            inner = _lm(sub, ev, obj, tol, gtol, max_evals, "sub", tau, max_inner)
        state.x = sub.origin + B @ sub.x
        state.phi, state.f, state.df = sub.phi, sub.f, sub.df
        if inner in ("tolerance",):
            state.reason = inner
            return
        if inner == "budget":
            state.reason = "budget"
            return
        progress = f_outer - state.f
        if obj.user is not None and progress <= tol * max(abs(f_outer), 1e-300):
            # a general objective has converged when an outer iteration, however it ended,
            # lowers f by less than tol relative (the function tolerance of quasi-Newton
            # codes): its minimum may lie where the properties stop being independently
            # controllable (walls saturated at their bounds), where ∇f → 0 only in the limit
            # and every subspace decorrelates after a step or two
            stalled = inner == "stalled" and progress <= 0
            state.reason = state.done(tol, gtol) or ("stalled" if stalled else "tolerance")
            return
        if obj.user is None and inner != "decorrelated" and progress <= 1e-12 * abs(f_outer):
            # a subspace minimum without progress: stop
            state.reason = state.done(tol, gtol) or "stalled"
            return
        f_outer = state.f
    state.reason = "budget"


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
