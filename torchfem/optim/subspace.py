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
:class:`PropertyMinimizer` is the same loop one iteration at a time, with a ``state_dict()`` to
checkpoint a long run at its iteration boundaries and ``load_state_dict()`` to continue it
exactly.

Gradients come from autograd: ``properties`` is any differentiable torch function. With
reverse-mode autograd a Jacobian costs k backward passes whichever space it is taken in, so the
gain here is in the number of iterations, not the cost of one (the paper's forward differentiation
made full-space gradients m/k times dearer).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import torch

from ..errors import TorchFEMError
from .local_steps import (
    _bfgs,
    _bfgs_step,
    _BfgsMemory,
    _clone,
    _Evaluator,
    _lm,
    _lm_step,
    _objective,
    _start,
    _State,
    _SubState,
    _transport,
    diagonal_dominance,
)

__all__ = [
    "PropertyMinimizer",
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
    state: dict | None = None,
    on_iteration: Callable[[PropertyMinimizer], None] | None = None,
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
    state : a :meth:`PropertyMinimizer.state_dict` to continue from (a checkpoint of a run
        with the same properties and options); the run then ends exactly where the saved one
        would have.
    on_iteration : called with the :class:`PropertyMinimizer` after every iteration (an outer
        iteration with subspaces, a step in the full space), e.g. to save its ``state_dict()``.

    Returns
    -------
    :class:`SubspaceResult`.

    Examples
    --------
    Two properties of five parameters, φ = (Σx², x₀ + x₁), to targets (1, 1):

    >>> phi = lambda x: torch.stack([(x * x).sum(), x[0] + x[1]])
    >>> r = minimize_properties(phi, torch.full((5,), 0.3, dtype=torch.float64),
    ...                         targets=[1.0, 1.0], tol=1e-10)
    >>> r.converged, [round(float(v), 8) for v in r.properties]
    (True, [1.0, 1.0])
    """
    opt = PropertyMinimizer(
        properties, x0, targets=targets, weights=weights, scales=scales, objective=objective,
        method=method, subspace=subspace, tau=tau, tol=tol, gtol=gtol, max_outer=max_outer,
        max_inner=max_inner, max_evals=max_evals, recentre=recentre, callback=callback,
    )  # fmt: skip
    if state is not None:
        opt.load_state_dict(state)
    while not opt.finished:
        opt.step()
        if on_iteration is not None:
            on_iteration(opt)
    return opt.result()


#: Options a saved state must agree on to be continued (budgets may differ).
_RESUME_OPTIONS = ("method", "subspace", "tau", "tol", "gtol", "max_inner")


class PropertyMinimizer:
    """:func:`minimize_properties` as a resumable loop: :meth:`step` runs one iteration — an
    outer iteration (a new basis B and the inner steps in its subspace) with ``subspace=True``,
    one accepted step (or the trials that stop the run) in the full space — and
    :meth:`state_dict` / :meth:`load_state_dict` save and restore everything the next
    iterations depend on: x, φ and its Jacobian, the objective and its gradient, the
    Levenberg–Marquardt damping and the BFGS inverse Hessian (full space), the subspace
    curvature carried to the next basis and the last subspace Jacobian G (subspaces), the
    evaluation counters, the history and the elapsed time. A minimizer that loads a state and
    steps on ends bit for bit where the saved one would have (same thread count), provided the
    property function itself restarts in the same state (``recentre`` may change it: save
    that state beside this one).

    Parameters are those of :func:`minimize_properties`. Nothing is evaluated before the first
    :meth:`step` (which evaluates φ at ``x0``).

    Examples
    --------
    Three outer iterations, checkpointed after the first and continued by a new minimizer:

    >>> phi = lambda x: torch.stack([(x * x).sum(), x[0] + torch.sin(x[1])])
    >>> x0 = torch.full((5,), 2.0, dtype=torch.float64)
    >>> opt = PropertyMinimizer(phi, x0, targets=[1.0, 1.0], tol=1e-10)
    >>> opt.step()
    >>> saved = opt.state_dict()            # e.g. torch.save(saved, "checkpoint.pt")
    >>> again = PropertyMinimizer(phi, x0, targets=[1.0, 1.0], tol=1e-10)
    >>> again.load_state_dict(saved)
    >>> while not again.finished:
    ...     again.step()
    >>> again.result().converged, again.iteration, again.result().n_full
    (True, 3, 3)
    """

    def __init__(
        self, properties, x0, *, targets=None, weights=None, scales=None, objective=None,
        method="lm", subspace=True, tau=0.75, tol=1e-4, gtol=1e-10, max_outer=50,
        max_inner=30, max_evals=400, recentre=None, callback=None,
    ):  # fmt: skip
        self._x0 = _start(x0, method, tau, targets, objective)
        self._goal = (targets, weights, scales, objective)
        self.options = {
            "method": method, "subspace": bool(subspace), "tau": float(tau), "tol": float(tol),
            "gtol": float(gtol), "max_outer": int(max_outer), "max_inner": int(max_inner),
            "max_evals": int(max_evals),
        }  # fmt: skip
        self.recentre, self.callback = recentre, callback
        self.ev = _Evaluator(properties)
        self.iteration = 0
        self.finished = False
        self.state: _State | None = None
        self._sub: _SubState | None = None
        self._outer_f = math.nan  # f at the start of the current outer iteration
        self._H = None  # BFGS inverse Hessian of the last subspace, in its β coordinates
        self._mu = 1e-3  # Levenberg–Marquardt damping (full space)
        self._memory: _BfgsMemory | None = None  # BFGS memory (full space)

    # ------------------------------------------------------------------ the loop
    def step(self) -> None:
        """One iteration; sets :attr:`finished` (and the stop reason) when the run is over."""
        if self.finished:
            raise TorchFEMError("the minimizer has finished: read result()")
        if self.state is None and not self._begin():
            return
        self.iteration += 1
        if self.options["subspace"]:
            self._outer_step()
        else:
            self._full_step()

    def _begin(self) -> bool:
        """Evaluate the start; False when it already meets the tolerance."""
        x, opts = self._x0, dict(dtype=self._x0.dtype, device=self._x0.device)
        t0 = time.perf_counter()
        if self.recentre is not None:
            x = torch.as_tensor(self.recentre(x), **opts).detach().clone()
        phi, J = self.ev(x)
        self.obj = _objective(len(phi), *self._goal, opts)
        if J is None:
            raise TorchFEMError("properties are not finite at the start point x0")
        self.state = _State(x, phi, J, self.obj, t0, self.callback)
        self._sub = _SubState(self.state)
        self._outer_f = self.state.f
        if not self.options["subspace"]:
            self._memory = _BfgsMemory(self.state)
        why = self.state.done(self.options["tol"], self.options["gtol"])
        if why:
            self._finish(why)
        return not why

    def _finish(self, reason: str) -> None:
        self.state.reason = reason
        self.finished = True

    def _outer_step(self) -> None:
        """An outer iteration: the full Jacobian at the (re-centred) point, the basis B and the
        inner loop in its subspace; then the stop tests the next iteration would begin with."""
        st, ev, obj, o = self.state, self.ev, self.obj, self.options
        opts = dict(dtype=st.x.dtype, device=st.x.device)
        first = self.iteration == 1
        if not first:
            if self.recentre is not None:
                x = torch.as_tensor(self.recentre(st.x), **opts).detach().clone()
                phi, J = ev(x)
                st.x, st.phi, st.J = x, phi, J
                st.f, st.df = obj.value_and_grad(phi)
            else:
                _, st.J = ev(st.x)  # the full Jacobian at the new point: one full evaluation
        if ev.n_full + ev.n_sub >= o["max_evals"]:
            return self._finish("budget")
        try:
            B = least_norm_basis(st.J, obj.weights * obj.scales)
        except TorchFEMError:
            if first:
                raise
            return self._finish("rank-deficient")  # the properties became locally dependent
        st.outer += 1
        sub = self._sub
        G_end = sub.J if self._H is not None else None
        sub.start(st, B)
        args = (sub, ev, obj, o["tol"], o["gtol"], o["max_evals"], "sub", o["tau"], o["max_inner"])
        if o["method"] == "qn":
            sub.H = None if self._H is None else _transport(self._H, G_end, sub.J)
            inner = _bfgs(*args)
            # least squares restart from a scaled identity: in a fresh subspace G = diag(γ),
            # so the Gauss–Newton Hessian 2 GᵀWG/s² is isotropic and a stale model only hurts
            # (the 64-harmonic bar takes 2.4× the evaluations with it); a general objective's
            # curvature in φ is unknown and worth keeping
            keep = obj.user is not None and inner != "stalled"
            self._H = sub.H if keep else None
        else:
            inner = _lm(*args)
        st.x = sub.origin + B @ sub.x
        st.phi, st.f, st.df = sub.phi, sub.f, sub.df
        why = self._outer_verdict(inner)
        if why:
            return self._finish(why)
        self._outer_f = st.f
        if self.iteration >= o["max_outer"]:
            return self._finish("budget")
        why = st.done(o["tol"], o["gtol"])
        if why:
            self._finish(why)

    def _outer_verdict(self, inner: str) -> str | None:
        """Whether an outer iteration whose inner loop ended with ``inner`` ends the run."""
        st, tol, f_outer = self.state, self.options["tol"], self._outer_f
        if inner in ("tolerance", "budget"):
            return inner
        progress = f_outer - st.f
        if self.obj.user is not None and progress <= tol * max(abs(f_outer), 1e-300):
            # a general objective has converged when an outer iteration, however it ended,
            # lowers f by less than tol relative (the function tolerance of quasi-Newton
            # codes): its minimum may lie where the properties stop being independently
            # controllable (walls saturated at their bounds), where ∇f → 0 only in the limit
            # and every subspace decorrelates after a step or two
            stalled = inner == "stalled" and progress <= 0
            return st.done(tol, self.options["gtol"]) or ("stalled" if stalled else "tolerance")
        if self.obj.user is None and inner != "decorrelated" and progress <= 1e-12 * abs(f_outer):
            # a subspace minimum without progress: stop
            return st.done(tol, self.options["gtol"]) or "stalled"
        return None

    def _full_step(self) -> None:
        """One step in the full space (LM or BFGS), then the stop tests of the next one."""
        st, o = self.state, self.options
        args = (self.ev, self.obj, o["tol"], o["gtol"], o["max_evals"], "full", None)
        if o["method"] == "lm":
            why, self._mu = _lm_step(st, *args, self._mu)
        else:
            why = _bfgs_step(st, self._memory, *args)
        if why:
            return self._finish(why)
        if st.steps >= o["max_evals"]:
            return self._finish("steps")
        why = st.done(o["tol"], o["gtol"])
        if why:
            self._finish(why)

    # ------------------------------------------------------------------ results and state
    def result(self) -> SubspaceResult:
        """The outcome so far (final once :attr:`finished`)."""
        st = self._started()
        return SubspaceResult(
            x=st.x, properties=st.phi, objective=st.f,
            converged=st.reason in ("tolerance", "stationary"), reason=st.reason,
            outer_iterations=st.outer, iterations=st.steps, n_full=self.ev.n_full,
            n_sub=self.ev.n_sub, seconds=time.perf_counter() - st.t0, history=st.history,
        )  # fmt: skip

    def _started(self) -> _State:
        if self.state is None:
            raise TorchFEMError("the minimizer has not started: call step() first")
        return self.state

    def state_dict(self) -> dict:
        """Everything the next iterations depend on, as tensors and plain data (torch.save)."""
        st = self._started()
        subspace = self.options["subspace"]
        return {
            "options": {k: self.options[k] for k in _RESUME_OPTIONS},
            "iteration": self.iteration, "finished": self.finished, "reason": st.reason,
            "x": st.x.clone(), "phi": st.phi.clone(), "J": st.J.clone(), "f": st.f,
            "df": st.df.clone(), "steps": st.steps, "outer": st.outer,
            "history": {k: list(v) for k, v in st.history.items()},
            "elapsed": time.perf_counter() - st.t0,
            "n_full": self.ev.n_full, "n_sub": self.ev.n_sub, "batched": self.ev.batched,
            "outer_f": self._outer_f,
            "H": _clone(self._H),
            "G": _clone(self._sub.J) if subspace and self._H is not None else None,
            "mu": self._mu,
            "bfgs": None if subspace else self._memory.state_dict(),
        }  # fmt: skip

    def load_state_dict(self, saved: dict) -> None:
        """Continue from :meth:`state_dict` (instead of evaluating the start)."""
        mine = {k: self.options[k] for k in _RESUME_OPTIONS}
        if saved.get("options") != mine:
            raise TorchFEMError(
                f"the saved state belongs to other options ({saved.get('options')}, here {mine})"
            )
        x = saved["x"].to(self._x0)
        self.obj = _objective(len(saved["phi"]), *self._goal, dict(dtype=x.dtype, device=x.device))
        st = _State(x, saved["phi"], saved["J"], self.obj, time.perf_counter(), self.callback)
        st.f, st.df = saved["f"], saved["df"].clone()
        st.t0 -= saved["elapsed"]
        st.reason, st.steps, st.outer = saved["reason"], saved["steps"], saved["outer"]
        st.history = {k: list(v) for k, v in saved["history"].items()}
        self.state, self._sub = st, _SubState(st)
        self.iteration, self.finished = saved["iteration"], saved["finished"]
        self.ev.n_full, self.ev.n_sub = saved["n_full"], saved["n_sub"]
        self.ev.batched = saved["batched"]
        self._outer_f, self._H, self._mu = saved["outer_f"], _clone(saved["H"]), saved["mu"]
        if saved["G"] is not None:
            self._sub.J = saved["G"].clone()
        if not self.options["subspace"]:
            self._memory = _BfgsMemory(st)
            self._memory.load_state_dict(saved["bfgs"])
