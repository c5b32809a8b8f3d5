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

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import torch

from ..errors import TorchFEMError
from .local_steps import _bfgs, _Evaluator, _lm, _Objective, _State, diagonal_dominance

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
    """B = B̃ diag(γ) with B̃ the least-norm solution of J B̃ = I_k (Musialski et al. 2016, eq. 5).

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


def minimize_properties(
    properties: Callable[[torch.Tensor], torch.Tensor], x0: torch.Tensor, *,
    targets=None, weights=None, scales=None,
    objective: Callable[[torch.Tensor], torch.Tensor] | None = None,
    method: str = "lm", subspace: bool = True, tau: float = 0.75, tol: float = 1e-4,
    gtol: float = 1e-10, max_outer: int = 50, max_inner: int = 30, max_evals: int = 400,
    recentre: Callable[[torch.Tensor], torch.Tensor] | None = None,
    callback: Callable[[dict], None] | None = None,
) -> SubspaceResult:  # fmt: skip
    """Drive properties φ(x) to targets, in local subspaces (Musialski et al. 2016, §4.3) or
    the full space.

    Parameters
    ----------
    properties : differentiable function x (m,) -> φ (k,); ``x0`` (m,): the start.
    targets, weights, scales : (k,) φ*, ω (default 1) and s (default |φ*|; needed where φ* = 0
        or for a general ``objective``): the objective is Σ_i ω_i ((φ_i − φ*_i)/s_i)² (their
        eq. 11 with s = φ*); the subspace uses γ_i = ω_i s_i.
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
        (the constraint mapping of their §5.3); it must return the parameters of the same shape.
    callback : called after every accepted step with a dict (``x``, ``properties``,
        ``objective``, ``space``).

    Returns
    -------
    :class:`SubspaceResult`.

    Example
    -------
    Two properties of five parameters, φ = (Σx², x₀ + x₁), to targets (1, 1):

    >>> phi = lambda x: torch.stack([(x * x).sum(), x[0] + x[1]])
    >>> r = minimize_properties(phi, torch.full((5,), 0.3, dtype=torch.float64),
    ...                         targets=[1.0, 1.0], tol=1e-10)
    >>> r.converged, [round(float(v), 8) for v in r.properties]
    (True, [1.0, 1.0])
    """
    x = _start(x0, method, tau, targets, objective)
    opts = dict(dtype=x.dtype, device=x.device)
    t0 = time.perf_counter()
    if recentre is not None:
        x = torch.as_tensor(recentre(x), **opts).detach().clone()
    ev = _Evaluator(properties)
    phi, J = ev(x)
    obj = _objective(len(phi), targets, weights, scales, objective, opts)
    s, w = obj.scales, obj.weights
    if J is None:
        raise TorchFEMError("properties are not finite at the start point x0")
    state = _State(x, phi, J, obj, t0, callback)
    if subspace:
        _run_subspace(
            state, ev, obj, method, tau, tol, gtol, max_outer, max_inner, max_evals, recentre,
            s, w, opts,
        )  # fmt: skip
    else:
        step = _lm if method == "lm" else _bfgs
        state.reason = step(
            state, ev, obj, tol, gtol, max_evals, space="full", tau=None, max_steps=max_evals
        )
    return SubspaceResult(
        x=state.x, properties=state.phi, objective=state.f,
        converged=state.reason in ("tolerance", "stationary"), reason=state.reason,
        outer_iterations=state.outer, iterations=state.steps, n_full=ev.n_full, n_sub=ev.n_sub,
        seconds=time.perf_counter() - t0, history=state.history,
    )  # fmt: skip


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
