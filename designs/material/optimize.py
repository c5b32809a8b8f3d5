"""Material design by L0-regularized ADMM (Li & Zheng 2022, §3.3) or L2 smoothing.

Everything works in the scaled variable x = E / E_ref (bounds, residuals, tolerances, weights).

E-step solver: SciPy's L-BFGS-B (Byrd–Lu–Nocedal–Zhu, the paper's own choice [31]) fed by the
torch value and adjoint gradient. It handles the box constraints exactly through its generalized
Cauchy point and subspace minimization, which a projected L-BFGS only approximates, and its cost
is negligible beside the factorization of K(E) that each evaluation needs.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from scipy.optimize import Bounds, minimize

from .adjacency import face_adjacency
from .fidelity import Fidelity
from .metrics import Quantization, displacement_errors, modulus_error, quantize
from .problem import Problem


@dataclass(frozen=True)
class Settings:
    """Optimizer settings.

    Attributes
    ----------
    max_iterations : ADMM iterations (L0).
    inner_iterations : L-BFGS-B iterations per E-step (L0), warm-started from the last E.
    l2_iterations : L-BFGS-B iterations of the L2 problem.
    eps_abs, eps_rel : Boyd et al.'s absolute and relative residual tolerances (the paper's
        1e-2 and 1e-3), on the scaled variable.
    stationarity : beyond Boyd's residuals, ADMM stops only when the projected gradient of the
        Lagrangian in x is below this fraction of the fidelity's projected gradient at the start
        (the E-step is inexact, so small residuals alone can stop ADMM before the data are fit).
    patience : stop after this many ADMM iterations without a new best of
        max(‖r‖/ε_pri, ‖s‖/ε_dual, stationarity ratio) (the paper's "long plateau").
    min_iterations : ADMM iterations before the residual test may stop the run.
    gtol : L-BFGS-B projected-gradient tolerance.
    refit_iterations : L0 only, beyond the paper: after ADMM, fix the regions (the components of
        the pairs with P_ij = 0) and refit one modulus per region to the data alone with this many
        L-BFGS-B iterations (0: off). It removes the bias of the penalty terms (like refitting a
        sparse support) and makes E exactly piecewise constant.
    min_region : L0 only, beyond the paper: before the refit, regions with fewer cells than this
        fraction of all cells are merged, smallest first, into the face-adjacent region of the
        closest mean modulus (0: off). Ill-posed data leave many specks of a few cells next to
        the observed vertices; a printer cannot make them, and merging them costs little fit
        (docs/material.md).
    region_tol : equality tolerance of the quantization report, relative to E_ref.
    palette : optional printable moduli (Pa) to snap to after the run.
    backend : linear solver backend (``"default"``: the direct PARDISO path on the CPU, see
        :mod:`designs.material.direct`).
    """

    max_iterations: int = 300
    inner_iterations: int = 30
    l2_iterations: int = 1000
    eps_abs: float = 1e-2
    eps_rel: float = 1e-3
    stationarity: float = 0.05
    patience: int = 30
    min_iterations: int = 2
    gtol: float = 1e-12
    refit_iterations: int = 30
    min_region: float = 0.01
    region_tol: float = 1e-2
    palette: tuple[float, ...] | None = None
    backend: str = "default"


@dataclass(frozen=True)
class Result:
    """Outcome of :func:`run`.

    Attributes
    ----------
    E : (n_cells,) Young's modulus per element in Pa.
    u : (n_cases, n_nodes, 3) displacements under each load case.
    eps_u : ε_u per load case, eq. (15); ``eps_u_max`` the overall (max) value.
    eps_E : ε_E, eq. (16), when the problem has a ground truth, else None.
    quantization : distinct values and regions (and palette snap).
    iterations : ADMM iterations (L0) or L-BFGS-B iterations (L2).
    evaluations : fidelity evaluations (each a forward and an adjoint multi-rhs solve, by a new
        factorization or by CG on an earlier one).
    factorizations : numeric factorizations of the direct path (0 when it is off).
    cg_iterations : preconditioned CG iterations of the direct path's factorization reuse
        (each one solve with an existing factor); ``cg_solves`` the systems CG solved.
    converged : the residual tolerances (L0) or L-BFGS-B's own test (L2) were met.
    history : per-iteration lists (``objective``, ``fidelity``, ``primal``, ``dual``, …).
    time_s : wall-clock seconds.
    """

    problem: Problem
    settings: Settings
    E: torch.Tensor
    u: torch.Tensor
    eps_u: tuple[float, ...]
    eps_E: float | None
    quantization: Quantization
    iterations: int
    evaluations: int
    factorizations: int
    converged: bool
    history: dict = field(repr=False)
    time_s: float = 0.0
    cg_iterations: int = 0
    cg_solves: int = 0

    @property
    def eps_u_max(self) -> float:
        return max(self.eps_u)

    @property
    def n_regions(self) -> int:
        return self.quantization.n_regions

    def summary(self) -> dict:
        """Scalars for reports and ``--json`` (``mu_sum``, ``r_p_sum``: the weights of the
        summed objective, eq. 8, after :meth:`Problem.weight_scale`)."""
        q = self.quantization
        out = {
            "problem": self.problem.name,
            "regularization": self.problem.regularization,
            "n_cells": self.problem.mesh.n_cells,
            "eps_u": self.eps_u_max,
            "eps_u_cases": list(self.eps_u),
            "eps_E": self.eps_E,
            "n_regions": q.n_regions,
            "n_values": q.n_values,
            "iterations": self.iterations,
            "evaluations": self.evaluations,
            "factorizations": self.factorizations,
            "cg_iterations": self.cg_iterations,
            "cg_solves": self.cg_solves,
            "converged": self.converged,
            "time_s": self.time_s,
            "mu_sum": self.history.get("mu_sum", [None])[0],
            "r_p_sum": self.history.get("r_p_sum", [None])[0],
        }
        if q.eps_u_snapped is not None:
            out["eps_u_snapped"] = max(q.eps_u_snapped)
        return out


class _Difference:
    """The difference operator D x = (x_i − x_j) over face-adjacent pairs and its transpose."""

    def __init__(self, pairs: torch.Tensor, n: int):
        p = pairs.cpu().numpy()
        self.i, self.j, self.n = p[:, 0], p[:, 1], n

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return x[self.i] - x[self.j]

    def T(self, v: np.ndarray) -> np.ndarray:
        return np.bincount(self.i, v, self.n) - np.bincount(self.j, v, self.n)


def hard_threshold(v: np.ndarray, mu: float, r_p: float) -> np.ndarray:
    """The P-step, eq. (12): keep v = D x + λ/r_p where v² > 2μ/r_p, else 0."""
    return np.where(v * v > 2.0 * mu / r_p, v, 0.0)


def run(problem: Problem, settings: Settings | None = None, *, callback=None) -> Result:
    """Solve the material-design problem with the problem's regularization.

    Parameters
    ----------
    problem : the :class:`Problem` (with targets).
    settings : optimizer :class:`Settings`.
    callback : optional ``f(iteration, x, info_dict)`` after each ADMM iteration.

    Returns
    -------
    Result
    """
    settings = settings or Settings()
    t0 = time.perf_counter()
    fid = Fidelity(problem, backend=settings.backend)
    pairs = face_adjacency(problem.mesh)
    D = _Difference(pairs, problem.mesh.n_cells)
    lo, hi = problem.E_min / problem.e_ref, problem.E_max / problem.e_ref
    x0 = problem.E_init / problem.e_ref if problem.E_init is not None else fid.best_uniform()
    x = np.full(problem.mesh.n_cells, float(np.clip(x0, lo, hi)))
    bounds = Bounds(np.full_like(x, lo), np.full_like(x, hi))
    # the weights of the summed objective (eq. 8) from the problem's (by default mean) weights
    scale = problem.weight_scale(len(D.i))
    mu, r_p = problem.mu * scale, problem.r_p * scale
    if problem.regularization == "l2":
        x, iterations, converged, history = _run_l2(fid, D, x, bounds, mu, settings)
    else:
        x, iterations, converged, history = _run_l0(fid, D, x, bounds, mu, r_p, settings, callback)
    history["mu_sum"], history["r_p_sum"] = [mu], [r_p]
    dtype, device = problem.mesh.dtype, problem.mesh.device
    xt = torch.as_tensor(x, dtype=dtype, device=device)
    with torch.no_grad():
        u = fid.displacements(xt)
    E = xt * problem.e_ref
    eps_u = tuple(displacement_errors(fid.observed(u), fid.targets))
    eps_E = None if problem.E_true is None else modulus_error(E, problem.E_true.to(E))
    q = quantize(E, pairs, settings.region_tol * problem.e_ref, settings.palette, fid)
    fact = fid.factorizations
    return Result(
        problem=problem,
        settings=settings,
        E=E,
        u=u,
        eps_u=eps_u,
        eps_E=eps_E,
        quantization=q,
        iterations=iterations,
        evaluations=fid.evaluations,
        factorizations=fact,
        converged=converged,
        cg_iterations=fid.cg_iterations,
        cg_solves=fid.cg_solves,
        history=history,
        time_s=time.perf_counter() - t0,
    )


def _run_l2(fid, D, x, bounds, mu, settings):
    """min ½‖(Su − ū)/u_ref‖² + μ Σ (x_i − x_j)² on the box, one L-BFGS-B run (μ: the weight
    of the summed form)."""
    history = {"objective": [], "fidelity": []}

    def fun(z):
        f, g = fid.value_and_grad(z)
        d = D(z)
        return f + mu * float(d @ d), g + 2.0 * mu * D.T(d)

    res = minimize(
        fun,
        x,
        jac=True,
        method="L-BFGS-B",
        bounds=bounds,
        options={"maxiter": settings.l2_iterations, "gtol": settings.gtol, "ftol": 1e-15},
    )
    # history from the optimizer's final state (per-iteration values cost extra solves)
    history["objective"].append(float(res.fun))
    history["fidelity"].append(float(fid.value_and_grad(res.x)[0]))
    return res.x, int(res.nit), bool(res.success), history


def _run_l0(fid, D, x, bounds, mu, r_p, settings, callback):
    """ADMM in the paper's order: P-step (hard threshold), E-step (L-BFGS-B), λ-step (μ, r_p:
    the weights of the summed form)."""
    n_pairs = len(D.i)
    lam = np.zeros(n_pairs)
    P = D(x)
    history = {
        k: []
        for k in (
            "objective",
            "fidelity",
            "primal",
            "dual",
            "eps_pri",
            "eps_dual",
            "stationarity",
            "nonzeros",
        )
    }
    best, since_best, converged, it = np.inf, 0, False, 0
    pg0 = max(_projected_norm(x, fid.value_and_grad(x)[1], bounds), 1e-300)
    for it in range(1, settings.max_iterations + 1):
        # 1. P-step: closed-form hard threshold (eq. 12)
        Dx_old = D(x)
        P = hard_threshold(D(x) + lam / r_p, mu, r_p)

        # 2. E-step: bound-constrained smooth minimization of eq. (13)
        def fun(z, P=P, lam=lam):
            f, g = fid.value_and_grad(z)
            r = D(z) - P
            val = f + 0.5 * r_p * float(r @ r) + float(lam @ r)
            return val, g + D.T(r_p * r + lam)

        res = minimize(
            fun,
            x,
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"maxiter": settings.inner_iterations, "gtol": settings.gtol, "ftol": 1e-15},
        )
        x = res.x

        # 3. λ-step (eq. 14)
        Dx = D(x)
        r = Dx - P
        lam = lam + r_p * r

        # residuals and tolerances (Boyd et al. §3.3) for the paper's order: P is updated first
        # (A = −I), x second (B = D), so the dual residual is r_p Aᵀ B (x − x_old) = −r_p D Δx and
        # its tolerance scales with ‖Aᵀλ‖ = ‖λ‖ in the p-dimensional space of P.
        primal = float(np.linalg.norm(r))
        dual = float(r_p * np.linalg.norm(Dx - Dx_old))
        eps_pri = np.sqrt(n_pairs) * settings.eps_abs + settings.eps_rel * max(
            float(np.linalg.norm(Dx)), float(np.linalg.norm(P))
        )
        eps_dual = np.sqrt(n_pairs) * settings.eps_abs + settings.eps_rel * float(
            np.linalg.norm(lam)
        )
        # Boyd's residuals presume an exact E-step; ours stops after inner_iterations, so also
        # ask for stationarity of the Lagrangian in x: res.jac = ∇f + Dᵀλ_new at the new x,
        # projected on the box, relative to the fidelity's projected gradient at the start.
        stationarity = _projected_norm(x, res.jac, bounds) / pg0
        f_val = float(res.fun) - 0.5 * r_p * float(r @ r) - float((lam - r_p * r) @ r)
        history["fidelity"].append(f_val)
        history["objective"].append(f_val + mu * int(np.count_nonzero(P)))
        history["primal"].append(primal)
        history["dual"].append(dual)
        history["eps_pri"].append(float(eps_pri))
        history["eps_dual"].append(float(eps_dual))
        history["stationarity"].append(stationarity)
        history["nonzeros"].append(int(np.count_nonzero(P)))
        if callback is not None:
            callback(it, x, {k: v[-1] for k, v in history.items()})
        stationary = stationarity <= settings.stationarity
        if it >= settings.min_iterations and primal <= eps_pri and dual <= eps_dual and stationary:
            converged = True
            break
        score = max(primal / eps_pri, dual / eps_dual, stationarity / settings.stationarity)
        if score < best * (1 - 1e-3):
            best, since_best = score, 0
        else:
            since_best += 1
            if since_best >= settings.patience:
                break
    history["fidelity_admm"] = [history["fidelity"][-1]] if history["fidelity"] else []
    if settings.refit_iterations > 0:
        x, f_refit, n_merged = _refit_regions(fid, D, P, x, bounds, settings)
        history["fidelity_refit"] = [f_refit]
        history["regions_merged"] = [n_merged]
    return x, it, converged, history


def _projected_norm(x: np.ndarray, g: np.ndarray, bounds: Bounds) -> float:
    """‖x − Π(x − g)‖_∞, the projected gradient on the box (0 at a KKT point)."""
    return float(np.abs(x - np.clip(x - g, bounds.lb, bounds.ub)).max())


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


def _refit_regions(fid, D, P, x, bounds, settings):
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

    res = minimize(
        fun,
        z0,
        jac=True,
        method="L-BFGS-B",
        bounds=Bounds(np.full(n_regions, bounds.lb[0]), np.full(n_regions, bounds.ub[0])),
        options={"maxiter": settings.refit_iterations, "gtol": settings.gtol, "ftol": 1e-15},
    )
    return res.x[labels], float(res.fun), merged


def settings_dict(settings: Settings) -> dict:
    """Settings as plain data for result.json."""
    d = asdict(settings)
    d["palette"] = None if settings.palette is None else list(settings.palette)
    return d
