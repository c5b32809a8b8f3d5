"""The optimizers of material design in the scaled variable x = E / E_ref: L0 by ADMM in the paper's
order (Li & Zheng 2022, §3.3), L2 smoothing by one L-BFGS-B run, and the region refit after ADMM.

E-step solver: SciPy's L-BFGS-B (Byrd, Lu, Nocedal and Zhu 1995, the paper's own choice [31])
fed by the fidelity's value and adjoint gradient. It handles the box constraints exactly through
its generalized Cauchy point and subspace minimization, which a projected L-BFGS only
approximates, and its cost is negligible beside the factorization of K(E) each evaluation needs.

Both loops keep their whole state in plain arrays and numbers (:meth:`Admm.state_dict`), so a run
can be checkpointed after any iteration and resumed to the same iterates.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import Bounds, minimize

from .fidelity import Fidelity
from .settings import Settings

__all__ = ["Admm", "Difference", "hard_threshold", "merge_small_regions", "refit_regions", "run_l2"]


class Difference:
    """The difference operator D x = (x_i − x_j) over face-adjacent pairs and its transpose."""

    def __init__(self, pairs, n: int):
        p = pairs.cpu().numpy()
        self.i, self.j, self.n = p[:, 0], p[:, 1], n

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return x[self.i] - x[self.j]

    def T(self, v: np.ndarray) -> np.ndarray:
        return np.bincount(self.i, v, self.n) - np.bincount(self.j, v, self.n)


def hard_threshold(v: np.ndarray, mu: float, r_p: float) -> np.ndarray:
    """The P-step, eq. (12): keep v = D x + λ/r_p where v² > 2μ/r_p, else 0."""
    return np.where(v * v > 2.0 * mu / r_p, v, 0.0)


def projected_norm(x: np.ndarray, g: np.ndarray, bounds: Bounds) -> float:
    """‖x − Π(x − g)‖_∞, the projected gradient on the box (0 at a KKT point)."""
    return float(np.abs(x - np.clip(x - g, bounds.lb, bounds.ub)).max())


def _lbfgsb(fun, x, bounds, maxiter: int, gtol: float, callback=None):
    return minimize(
        fun,
        x,
        jac=True,
        method="L-BFGS-B",
        bounds=bounds,
        callback=callback,
        options={"maxiter": maxiter, "gtol": gtol, "ftol": 1e-15},
    )


HISTORY = (
    "objective",
    "fidelity",
    "primal",
    "dual",
    "eps_pri",
    "eps_dual",
    "stationarity",
    "nonzeros",
    "r_p",
)


class Admm:
    """The L0 problem by ADMM in the paper's order: P-step (hard threshold, eq. 12), E-step
    (L-BFGS-B on eq. 13), λ-step (eq. 14), one :meth:`step` per iteration.

    Parameters
    ----------
    fid : the fidelity.
    D : the pair differences.
    x : (n_cells,) start.
    bounds : the box on x.
    mu, r_p : the weights of the summed form (eq. 8).
    settings : tolerances and iteration counts.
    state : a :meth:`state_dict` to continue from (then ``x`` is ignored).

    Attributes
    ----------
    x, lam, P : the iterate, the multipliers (n_pairs,) and the auxiliary differences.
    it : iterations done. ``stop`` : None while running, ``"converged"`` or ``"plateau"``.
    history : per-iteration lists (:data:`HISTORY`).
    """

    def __init__(
        self,
        fid: Fidelity,
        D: Difference,
        x,
        bounds,
        mu,
        r_p,
        settings,
        state=None,
        *,
        discrepancy: float | None = None,
    ):
        self.fid, self.D, self.bounds, self.settings = fid, D, bounds, settings
        self.mu, self.r_p, self.r_p0, self.discrepancy = mu, r_p, r_p, discrepancy
        if state is not None:
            self.load_state_dict(state)
            return
        self.x = np.asarray(x, dtype=np.float64)
        self.lam = np.zeros(len(D.i))
        self.P = D(self.x)
        self.it, self.best, self.since_best, self.stop = 0, np.inf, 0, None
        self.pg0 = max(projected_norm(self.x, fid.value_and_grad(self.x)[1], bounds), 1e-300)
        self.history = {k: [] for k in HISTORY}

    _STATE = ("x", "lam", "P", "it", "best", "since_best", "stop", "pg0", "history", "r_p")

    def state_dict(self) -> dict:
        return {k: getattr(self, k) for k in self._STATE}

    def load_state_dict(self, state: dict) -> None:
        for k in self._STATE:
            if k in state:  # checkpoints before the penalty adaptation hold no r_p
                setattr(self, k, state[k])

    @property
    def finished(self) -> bool:
        return self.stop is not None or self.it >= self.settings.max_iterations

    @property
    def converged(self) -> bool:
        return self.stop == "converged"

    def step(self) -> dict:
        """One ADMM iteration; returns its entries of the history."""
        fid, D, s, mu, r_p = self.fid, self.D, self.settings, self.mu, self.r_p
        x, lam = self.x, self.lam
        # 1. P-step: closed-form hard threshold (eq. 12)
        Dx_old = D(x)
        P = hard_threshold(Dx_old + lam / r_p, mu, r_p)

        # 2. E-step: bound-constrained smooth minimization of eq. (13)
        def fun(z):
            f, g = fid.value_and_grad(z)
            r = D(z) - P
            return f + 0.5 * r_p * float(r @ r) + float(lam @ r), g + D.T(r_p * r + lam)

        res = _lbfgsb(fun, x, self.bounds, s.inner_iterations, s.gtol)
        x = res.x
        # 3. λ-step (eq. 14)
        Dx = D(x)
        r = Dx - P
        lam = lam + r_p * r
        # residuals and tolerances (Boyd et al. 2011, §3.3) for the paper's order: P is updated
        # first (A = −I), x second (B = D), so the dual residual is r_p Aᵀ B (x − x_old) =
        # −r_p D Δx and its tolerance scales with ‖Aᵀλ‖ = ‖λ‖ in the p-dimensional space of P.
        n_pairs = len(D.i)
        primal = float(np.linalg.norm(r))
        dual = float(r_p * np.linalg.norm(Dx - Dx_old))
        eps_pri = np.sqrt(n_pairs) * s.eps_abs + s.eps_rel * max(
            float(np.linalg.norm(Dx)), float(np.linalg.norm(P))
        )
        eps_dual = np.sqrt(n_pairs) * s.eps_abs + s.eps_rel * float(np.linalg.norm(lam))
        # Boyd's residuals presume an exact E-step; ours stops after inner_iterations, so also
        # ask for stationarity of the Lagrangian in x: res.jac = ∇f + Dᵀλ_new at the new x,
        # projected on the box, relative to the fidelity's projected gradient at the start.
        stationarity = projected_norm(x, res.jac, self.bounds) / self.pg0
        f_val = float(res.fun) - 0.5 * r_p * float(r @ r) - float((lam - r_p * r) @ r)
        nonzeros = int(np.count_nonzero(P))
        entry = {
            "objective": f_val + mu * nonzeros,
            "fidelity": f_val,
            "primal": primal,
            "dual": dual,
            "eps_pri": float(eps_pri),
            "eps_dual": float(eps_dual),
            "stationarity": stationarity,
            "nonzeros": nonzeros,
            "r_p": r_p,
        }
        for k, v in entry.items():
            self.history[k].append(v)
        self.x, self.lam, self.P = x, lam, P
        self.it += 1
        stationary = stationarity <= s.stationarity
        # with a known noise level, a fit at the discrepancy level is fit enough: fitting the
        # data further fits their noise (Morozov's principle as a stopping rule)
        if self.discrepancy is not None and f_val <= self.discrepancy:
            stationary = True
        # residual balancing (Boyd et al. 2011, §3.4.1): a primal residual far above the dual
        # one means the ties D x = P are not enforced; a larger r_p enforces them, and the
        # threshold 2μ/r_p then keeps the support of the pairs that stay tied (P_ij = 0)
        growth = s.penalty_growth
        if growth is None:  # on with a stated noise level (see Settings.penalty_growth)
            growth = 2.0 if self.discrepancy is not None else 1.0
        if growth > 1 and primal / eps_pri > s.penalty_balance * dual / eps_dual:
            self.r_p = min(self.r_p * growth, self.r_p0 * s.penalty_max)
        if self.it >= s.min_iterations and primal <= eps_pri and dual <= eps_dual and stationary:
            self.stop = "converged"
            return entry
        score = max(primal / eps_pri, dual / eps_dual, stationarity / s.stationarity)
        if score < self.best * (1 - 1e-3):
            self.best, self.since_best = score, 0
        else:
            self.since_best += 1
            if self.since_best >= s.patience:
                self.stop = "plateau"
        return entry


def run_l2(
    fid: Fidelity,
    D: Difference,
    x,
    bounds,
    mu: float,
    settings: Settings,
    state=None,
    on_iteration=None,
):
    """min ½‖(Su − ū)/u_ref‖² + μ Σ (x_i − x_j)² on the box by L-BFGS-B (μ: the weight of the
    summed form), up to ``settings.l2_iterations`` iterations in all.

    ``state`` (``{"x", "it", "history", "done", "converged"}``, what ``on_iteration(state)``
    receives after each iteration) continues an earlier run from its x; L-BFGS-B's curvature
    pairs are not kept, so a resumed run agrees with an uninterrupted one to the optimizer's
    tolerance, not bit for bit. Returns the final state."""
    if state is None:
        state = {
            "x": np.asarray(x, dtype=np.float64),
            "it": 0,
            "history": {"objective": []},
            "done": False,
            "converged": False,
        }
    state = dict(state)
    if state["done"] or state["it"] >= settings.l2_iterations:
        return state

    def fun(z):
        f, g = fid.value_and_grad(z)
        d = D(z)
        return f + mu * float(d @ d), g + 2.0 * mu * D.T(d)

    def callback(intermediate_result):
        state["x"] = np.array(intermediate_result.x)
        state["it"] += 1
        state["history"]["objective"].append(float(intermediate_result.fun))
        if on_iteration is not None:
            on_iteration(state)

    maxiter = settings.l2_iterations - state["it"]
    res = _lbfgsb(fun, state["x"], bounds, maxiter, settings.gtol, callback)
    state["x"], state["done"], state["converged"] = res.x, True, bool(res.success)
    return state


def merge_small_regions(
    labels: np.ndarray, pairs: np.ndarray, x: np.ndarray, min_cells: int
) -> tuple[np.ndarray, int]:
    """Merge regions of fewer than ``min_cells`` cells, smallest first, into the face-adjacent
    region whose mean of ``x`` is closest.

    Parameters
    ----------
    labels : (n_cells,) region index per cell, 0 … n_regions − 1.
    pairs : (n_pairs, 2) face-adjacent cells.
    x : (n_cells,) the values whose region means decide the partner.
    min_cells : smallest region kept as it is.

    Returns
    -------
    labels (n_cells,) renumbered 0 … n − 1, and the number of regions merged away. A region
    without neighbours (a separate component of the mesh) is kept.
    """
    labels = np.unique(labels, return_inverse=True)[1]
    lone = set()
    merged = 0
    while True:
        count = np.bincount(labels)
        small = [r for r in np.argsort(count, kind="stable") if count[r] < min_cells]
        small = [r for r in small if r not in lone]
        if not small:
            break
        r = small[0]
        a, b = labels[pairs[:, 0]], labels[pairs[:, 1]]
        neighbours = np.unique(np.concatenate([b[(a == r) & (b != r)], a[(b == r) & (a != r)]]))
        if len(neighbours) == 0:
            lone.add(r)
            continue
        mean = np.bincount(labels, x) / count
        partner = neighbours[np.argmin(np.abs(mean[neighbours] - mean[r]))]
        labels = np.where(labels == r, partner, labels)
        labels = np.unique(labels, return_inverse=True)[1]
        lone = set()  # renumbered; lone regions are re-detected (rare: several components)
        merged += 1
    return labels, merged


def refit_regions(fid: Fidelity, D: Difference, P, x, bounds, settings: Settings):
    """Fit one value per region (components of the pairs with P = 0, small ones merged) to the
    data alone. Returns x, the refitted fidelity and the number of regions merged away."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    n = len(x)
    tied = P == 0
    graph = sp.coo_matrix((np.ones(int(tied.sum())), (D.i[tied], D.j[tied])), shape=(n, n))
    n_regions, labels = connected_components(graph, directed=False)
    merged = 0
    min_cells = int(np.ceil(settings.min_region * n))
    if min_cells > 1:
        labels, merged = merge_small_regions(labels, np.stack([D.i, D.j], axis=1), x, min_cells)
        n_regions = int(labels.max()) + 1
    count = np.bincount(labels, minlength=n_regions)
    z0 = np.bincount(labels, x, n_regions) / count

    def fun(z):
        f, g = fid.value_and_grad(z[labels])
        return f, np.bincount(labels, g, n_regions)

    box = Bounds(np.full(n_regions, bounds.lb[0]), np.full(n_regions, bounds.ub[0]))
    res = _lbfgsb(fun, z0, box, settings.refit_iterations, settings.gtol)
    return res.x[labels], float(res.fun), merged
