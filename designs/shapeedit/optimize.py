"""Scaling optimization: the least shape change that brings the stress under a limit (paper 004
§7, eqs. 20–28).

The unknowns are the cross-section scale factors (axes 1 and 2 of the frame) of the scalable
domains near the overstressed vertices (𝒟_opt: a scalable domain above the limit, or one next to
a blending domain above it). Each SQP step solves the QP

    min ‖v(s + Δ) − v(s₀)‖²   s.t.   σ_v + ∂σ_v/∂s Δ ≤ σ_limit  for v in 𝒱,

where the vertex coordinates v are linear in s (so the objective is exactly quadratic) and 𝒱
starts with the most stressed vertex and gains every vertex that becomes the maximum (the
paper's constrained-vertex set). ∂σ_v/∂s comes from the sensitivities K ∂u/∂s = ∂f/∂s −
(∂K/∂s) u (eq. 28): ∂K/∂s of a scalable domain from its closed form, of the blending domains
around it and of the self-weight by central differences (as in the paper), and ∂σ_v/∂(x, u)
by autograd through the vertex stress. Differences from the paper: the QP (solved by
Clarabel) carries one slack per constraint with a large penalty, so a step that cannot reach
the limit within the trust region still moves towards it, and each step stays within
``step`` of the last.
Converged when 𝒱 stops growing, the objective changes by less than ``tol`` (relative) and the
maximum is at the limit (within ``limit_tol``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import torch

from torchfem.errors import TorchFEMError
from torchfem.quantities import von_mises

from .editor import Analysis, ShapeEditor, _cell_node_stress

__all__ = ["ScalingResult", "optimize_scaling"]


@dataclass(frozen=True)
class ScalingResult:
    """What :func:`optimize_scaling` did.

    Attributes
    ----------
    scales : (n_domains, 3) the final scale factors (also left in the editor).
    max_von_mises_before, max_von_mises_after : the monitored maximum at the start and at the
        end (the editor's analysis; :meth:`ShapeEditor.check` confirms it from scratch).
    iterations : SQP steps taken.
    constrained_vertices : the vertices of 𝒱 at the end.
    domains_optimized : names of the domains in 𝒟_opt.
    converged : whether the convergence test passed within ``max_iter``.
    history : per step: ``max_von_mises``, ``objective`` (m²), ``constraints``, ``seconds``.
    seconds : wall time of the whole optimization.
    """

    scales: torch.Tensor
    max_von_mises_before: float
    max_von_mises_after: float
    iterations: int
    constrained_vertices: list[int]
    domains_optimized: list[str]
    converged: bool
    history: list[dict] = field(default_factory=list)
    seconds: float = 0.0


def _domains_to_optimize(editor: ShapeEditor, analysis: Analysis, limit: float) -> list[int]:
    over = (analysis.von_mises > limit) & editor.monitor
    hot = set()
    for d in range(editor.domains.n_domains):
        if bool(over[editor._domain_nodes[d]].any()):
            hot.add(d)
    chosen = {d for d in hot if editor.domains.kinds[d] == "R"}
    for f in hot:
        if editor.domains.kinds[f] == "F":
            chosen |= set(editor._blend[f]["weights"])
    return sorted(chosen)


def _domain_peaks(editor: ShapeEditor, analysis: Analysis, limit: float) -> list[int]:
    """The most stressed monitored vertex of every domain whose peak is over the limit."""
    vm = torch.where(editor.monitor, analysis.von_mises, torch.zeros_like(analysis.von_mises))
    out = []
    for nodes in editor._domain_nodes:
        i = int(torch.argmax(vm[nodes]))
        if float(vm[nodes[i]]) > limit:
            out.append(int(nodes[i]))
    return out


def _vertex_cells(mesh, vertices: list[int]):
    """For each vertex, the cells around it and the vertex's local index in each."""
    out = []
    cells = mesh.cells
    for v in vertices:
        where = torch.nonzero(cells == v)
        out.append((where[:, 0], where[:, 1]))
    return out


def _sensitivity_rhs(editor: ShapeEditor, variables, u: torch.Tensor, h: float = 1e-6):
    """(∂f/∂s − ∂K/∂s u) restricted to the free dofs, (n_free, n_vars)."""
    ds, st = editor.stiffness, editor.state
    cols = []
    u3 = u.view(-1, 3, 1)
    for d, axis in variables:
        y = ds.block_matvec(d, ds.derivative_blocks(d, st.scales, axis, st.rotations), u3)[..., 0]
        r = -y.reshape(-1)
        if editor.density:
            dvol = st.scales[d].prod() / st.scales[d, axis] * editor._node_volume0[d]
            r = r + (editor.density * dvol[:, None] * editor.gravity).reshape(-1)
        blends = [f for f, info in editor._blend.items() if d in info["weights"]]
        if blends:
            plus, minus = st.scales.clone(), st.scales.clone()
            step = h * float(st.scales[d, axis])
            plus[d, axis] += step
            minus[d, axis] -= step
            xp, xm = editor.nodes(scales=plus), editor.nodes(scales=minus)
            for f in blends:
                dK = (
                    ds.domain_blocks(f, xp, straight=True) - ds.domain_blocks(f, xm, straight=True)
                ) / (2 * step)
                r = r - ds.block_matvec(f, dK, u3)[..., 0].reshape(-1)
                if editor.density:
                    dvol = (editor._node_volumes(f, xp) - editor._node_volumes(f, xm)) / (2 * step)
                    r = r + (editor.density * dvol[:, None] * editor.gravity).reshape(-1)
        cols.append(r[editor.free])
    return torch.stack(cols, 1)


def _stress_jacobian(editor, variables, vertices, u, du_full):
    """σ_v at ``vertices`` (|V|,) and ∂σ_v/∂s (|V|, n_vars)."""
    mesh, st = editor.mesh, editor.state
    around = _vertex_cells(mesh, vertices)
    cells = torch.unique(torch.cat([c for c, _ in around]))
    local_of = torch.full((mesh.n_cells,), -1, dtype=torch.long)
    local_of[cells] = torch.arange(len(cells))
    d_idx = torch.tensor([d for d, _ in variables])
    a_idx = torch.tensor([a for _, a in variables])

    def stress(delta):
        S = st.scales.index_put((d_idx, a_idx), st.scales[d_idx, a_idx] + delta)
        x = editor.nodes(scales=S)
        uu = u + (du_full @ delta).view(-1, 3)
        sig = _cell_node_stress(
            mesh.element, x[mesh.cells[cells]], uu[mesh.cells[cells]], editor.material
        )
        out = [sig[local_of[c], k].mean(0) for c, k in around]
        return von_mises(torch.stack(out))

    zero = torch.zeros(len(variables), dtype=torch.float64)
    with torch.no_grad():
        value = stress(zero)
    J = torch.autograd.functional.jacobian(stress, zero)
    return value, J


def _linear_constraints(J, sigma, limit, linearization):
    """Rows (G, h) of G Δ ≤ h: the stress limit linearized at σ, for ``"stress"`` (the
    paper's σ + JΔ ≤ limit) or ``"inverse-sqrt"`` (r = (σ/limit)^-½ linearized, r ≥ 1: exact
    for a bending stress ∝ s⁻², so a step is not cut short by the curvature of σ(s))."""
    ratio = sigma / limit
    if linearization == "stress":
        return J / limit, 1 - ratio
    # r(Δ) ≈ ratio^-½ − ½ ratio^-3/2 (J/limit) Δ ≥ 1
    return 0.5 * ratio[:, None] ** -1.5 * (J / limit), ratio**-0.5 - 1


def _qp(H, g, G, h, lower, upper, penalty=1e4):
    """Solve min ½ΔᵀHΔ + gᵀΔ + penalty·Σt s.t. GΔ − t ≤ h, t ≥ 0, lower ≤ Δ ≤ upper with
    Clarabel (an interior-point QP solver: a handful of iterations whatever the scaling)."""
    import clarabel

    n, m = H.shape[0], G.shape[0]
    scale = float(np.mean(np.diag(H))) or 1.0
    P = sp.block_diag([sp.csc_matrix(H / scale + 1e-9 * np.eye(n)), sp.csc_matrix((m, m))])
    q = np.concatenate([g / scale, np.full(m, penalty)])
    eye_n, eye_m = sp.eye(n), sp.eye(m)
    A = sp.vstack(
        [
            sp.hstack([sp.csc_matrix(G), -eye_m]),  # linearized stress limit, with slack
            sp.hstack([sp.csc_matrix((m, n)), -eye_m]),  # slack >= 0
            sp.hstack([eye_n, sp.csc_matrix((n, m))]),  # Δ <= upper
            sp.hstack([-eye_n, sp.csc_matrix((n, m))]),  # Δ >= lower
        ]
    ).tocsc()
    b = np.concatenate([h, np.zeros(m), upper, -lower])
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    solution = clarabel.DefaultSolver(
        sp.triu(P).tocsc(), q, A, b, [clarabel.NonnegativeConeT(A.shape[0])], settings
    ).solve()
    if str(solution.status) not in ("Solved", "AlmostSolved"):
        raise TorchFEMError(f"the scaling QP failed: Clarabel status {solution.status}")
    return np.asarray(solution.x)[:n]


def optimize_scaling(
    editor: ShapeEditor,
    limit: float = 55e6,
    *,
    max_iter: int = 10,
    tol: float = 1e-4,
    limit_tol: float = 2e-3,
    bounds: tuple[float, float] = (0.5, 4.0),
    step: float = 1.0,
    linearization: str = "inverse-sqrt",
    grow: str = "domain-peaks",
    callback=None,
) -> ScalingResult:
    """Bring the editor's monitored von Mises maximum under ``limit`` (Pa) by scaling the
    cross-sections of the domains near the peak, changing the shape as little as possible.

    ``bounds`` limit every scale factor, ``step`` each SQP step's change of one;
    ``linearization`` is how the stress limit enters each QP: ``"stress"`` linearizes σ (the
    paper, eq. 24), ``"inverse-sqrt"`` (default) linearizes (σ/σ_limit)^-½, the same limit
    but nearly linear in a bending part's scale, so fewer steps reach it; ``grow`` is how
    the constrained-vertex set grows: ``"peak"`` adds the new maximum (the paper),
    ``"domain-peaks"`` (default) also the peak of every domain over the limit, so a peak that
    a step moves to a neighbouring domain is constrained before it appears; ``callback``
    is called with each step's record (a dict, also kept in ``history``). The editor keeps the
    optimized scales (``editor.undo()`` returns to the shape before).
    """
    if not limit > 0:
        raise TorchFEMError(f"limit must be > 0, got {limit}")
    if max_iter < 1:
        raise TorchFEMError(f"max_iter must be >= 1, got {max_iter}")
    if grow not in ("peak", "domain-peaks"):
        raise TorchFEMError(f"grow must be 'peak' or 'domain-peaks', got {grow!r}")
    if linearization not in ("stress", "inverse-sqrt"):
        raise TorchFEMError(
            f"linearization must be 'stress' or 'inverse-sqrt', got {linearization!r}"
        )
    t0 = time.perf_counter()
    # every step needs 1 + n_vars solves with the new matrix: factorize it (no CG reuse)
    mode, editor.solver = editor.solver, "direct"
    try:
        return _optimize(
            editor, limit, max_iter, tol, limit_tol, bounds, step, linearization, grow, callback, t0
        )
    finally:
        editor.solver = mode


def _optimize(
    editor, limit, max_iter, tol, limit_tol, bounds, step, linearization, grow, callback, t0
):
    a = editor.analyse()
    before = a.max_von_mises
    optimized = _domains_to_optimize(editor, a, limit)
    names = [editor.domains.names[d] for d in optimized]
    if not optimized:
        return ScalingResult(
            editor.state.scales.clone(),
            before,
            before,
            0,
            [],
            [],
            True,
            [],
            time.perf_counter() - t0,
        )
    variables = [(d, axis) for d in optimized for axis in (1, 2)]
    d_idx = torch.tensor([d for d, _ in variables])
    a_idx = torch.tensor([k for _, k in variables])
    S0 = editor.state.scales.clone()
    x_ref = editor.nodes()
    vertices = [a.argmax]
    if grow == "domain-peaks":
        vertices += [v for v in _domain_peaks(editor, a, limit) if v not in vertices]
    history, objective_prev, converged = [], None, False
    editor.set_scales(S0)  # one undo step for the whole optimization
    it = 0
    for it in range(1, max_iter + 1):
        ts = time.perf_counter()
        S = editor.state.scales.clone()
        x = editor.nodes()
        # the coordinates are linear in s: their Jacobian is exact from unit steps
        cols = []
        for d, k in variables:
            E = S.clone()
            E[d, k] += 1.0
            cols.append((editor.nodes(scales=E) - x).reshape(-1))
        A = torch.stack(cols, 1).numpy()
        r = (x - x_ref).reshape(-1).numpy()
        H, g = 2 * A.T @ A, 2 * A.T @ r
        u = a.displacements.reshape(-1)
        rhs = _sensitivity_rhs(editor, variables, u)
        du = editor.solve_many(rhs)
        du_full = torch.zeros(editor.mesh.n_dofs, len(variables), dtype=torch.float64)
        du_full[editor.free] = du
        sigma, J = _stress_jacobian(editor, variables, vertices, a.displacements, du_full)
        current = S[d_idx, a_idx].numpy()
        lower = np.maximum(bounds[0] - current, -step)
        upper = np.minimum(bounds[1] - current, step)
        G, h = _linear_constraints(J.numpy(), sigma.numpy(), limit, linearization)
        delta = _qp(H, g, G, h, lower, upper)
        S_new = S.clone()
        S_new[d_idx, a_idx] += torch.as_tensor(delta)
        halvings = 0
        while editor.inverted_cells(S_new) and halvings <= 8:  # the blend would fold
            halvings += 1
            S_new[d_idx, a_idx] = S[d_idx, a_idx] + torch.as_tensor(delta) / 2**halvings
        if halvings > 8:  # no step keeps the blends unfolded: stop at the last good shape
            break
        editor._replace_scales(S_new)
        a = editor.analyse()
        added = [a.argmax] if grow == "peak" else [a.argmax, *_domain_peaks(editor, a, limit)]
        added = list(dict.fromkeys(v for v in added if v not in vertices))
        new_vertex = bool(added)
        vertices += added
        objective = float(((editor.nodes() - x_ref) ** 2).sum())
        record = {
            "iteration": it,
            "max_von_mises": a.max_von_mises,
            "objective": objective,
            "constraints": len(vertices),
            "seconds": time.perf_counter() - ts,
        }
        history.append(record)
        if callback is not None:
            callback(record)
        settled = objective_prev is not None and abs(objective - objective_prev) <= tol * max(
            objective, 1e-300
        )
        if not new_vertex and settled and a.max_von_mises <= limit * (1 + limit_tol):
            converged = True
            break
        objective_prev = objective
    return ScalingResult(
        editor.state.scales.clone(),
        before,
        a.max_von_mises,
        it,
        vertices,
        names,
        converged,
        history,
        time.perf_counter() - t0,
    )
