"""The fidelity's hot path on the CPU: K(x) = Σ_e x_e K_e⁰ assembled by one sparse product (the
core's linear scale map) and factorized by PARDISO with its symbolic analysis done once.

Material design evaluates the fidelity hundreds of times on one mesh, and only the per-element
scale x changes. The element matrices K_e⁰ (unit modulus) are therefore computed once and folded
into the sparse map ``P`` (nnz_upper, n_cells) from x to the upper-triangle CSR values of K on the
free dofs (:meth:`torchfem.assembly.Assembler.scale_map`), so assembly is ``P @ x``, and the
gradient of λᵀK(x)u is λ_eᵀ K_e⁰ u_e per cell (:meth:`torchfem.assembly.Assembler.cell_bilinear`).
PARDISO's fill-reducing ordering depends on the pattern only, so it is computed once (phase 11)
and every new x costs one numeric factorization (phase 22).

On large meshes a factorization is also reused: between L-BFGS-B steps and ADMM iterations K(x)
changes little, so K(x) u = b is solved by CG preconditioned with the factor of an earlier, nearby
x (its error is bounded by the contrast of x against that x), started from the energy-optimal
combination of the last solutions, and the adjoint the same way; a new factorization is made when
the contrast bound is exceeded, CG does not converge in a few iterations, or CG has become
costlier than the factor's average evaluation (:meth:`DirectFidelity._prepare`).

The torch path (:meth:`Fidelity.__call__`, the core's differentiable solve) gives the same
numbers with a fresh assembly, analysis and graph per call, and runs off the CPU.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
import torch

from torchfem import Elasticity
from torchfem.linalg import PardisoCholesky


class StiffnessMap:
    """K(x) = Σ_e x_e K_e⁰ on the free dofs as upper-triangle CSR values ``P @ x``, from the core's
    linear scale map (:meth:`torchfem.assembly.Assembler.scale_map`) restricted to the rows of
    the upper triangle (the triangle PARDISO reads).

    Parameters
    ----------
    model : the :class:`~torchfem.Elasticity` model with unit scale (its material is E_ref) and
        its supports set.

    Attributes
    ----------
    n : number of free dofs; ``free_dofs`` (n,) their global indices.
    indptr, indices : CSR structure (sorted) of the upper triangle of K on free dofs.
    P : (nnz_upper, n_cells) scipy CSR map from the scale x to those values.
    Ke0 : (1, kd, kd) element matrix shared by all cells (equal cells: a Grid, or a mesh cut
        from one) or (n_cells, kd, kd).
    """

    def __init__(self, model: Elasticity):
        self.assembler = asm = model.assembler
        self.free_dofs = asm.free_dofs.cpu().numpy()
        self.n = asm.n_free
        self.n_dofs = int(asm.free.shape[0])
        Ke0 = model.element_stiffness().detach().cpu()  # (m, kd, kd) at unit scale
        shared = bool(torch.equal(Ke0, Ke0[:1].expand_as(Ke0)))
        self.Ke0 = Ke0[:1].contiguous() if shared else Ke0.contiguous()
        fmap = asm.scale_map(self.Ke0)  # (nnz, n_cells) torch CSR
        full = sp.csr_matrix(
            (fmap.values().numpy(), fmap.col_indices().numpy(), fmap.crow_indices().numpy()),
            shape=tuple(fmap.shape),
        )
        indptr, indices, upper = asm.pattern.upper_triangle
        self.indptr, self.indices = indptr.astype(np.int32), indices.astype(np.int32)
        self.P = full[upper]
        self.nnz = len(upper)

    def matrix(self, x: np.ndarray) -> sp.csr_matrix:
        """The upper triangle of K(x) on free dofs, (n, n) CSR with sorted indices."""
        A = sp.csr_matrix((self.P @ x, self.indices, self.indptr), shape=(self.n, self.n))
        A.has_sorted_indices = True
        return A

    def bilinear_grad(self, lam: np.ndarray, u: np.ndarray) -> np.ndarray:
        """∂/∂x of Σ_k λ_kᵀ K(x) u_k, i.e. (Σ_k λ_{k,e}ᵀ K_e⁰ u_{k,e})_e, for (n, k) ``lam``, ``u``
        on free dofs (:meth:`torchfem.assembly.Assembler.cell_bilinear`)."""
        g = self.assembler.cell_bilinear(self.Ke0, torch.from_numpy(lam), torch.from_numpy(u))
        return g.numpy()


class PardisoFactor:
    """PARDISO (symmetric positive definite) for the matrices of one :class:`StiffnessMap`:
    the core's :class:`~torchfem.linalg.PardisoCholesky` on its upper-triangle structure, so the
    symbolic analysis runs once and every new matrix is one numeric factorization (single-
    threaded with minimum-degree ordering below :data:`torchfem.linalg.pardiso.SERIAL_BELOW`
    unknowns, where PARDISO's threads wait longer than they compute; nested dissection above).
    """

    def __init__(self, K: StiffnessMap):
        self.chol = PardisoCholesky(K.indptr, K.indices)

    @property
    def factorizations(self) -> int:
        return self.chol.factorizations

    def factor(self, A: sp.csr_matrix) -> None:
        self.chol.factor(A.data)

    def solve(self, b: np.ndarray) -> np.ndarray:
        """K⁻¹ b for (n, k) ``b`` with the current factor."""
        return self.chol.solve(b)


# Factorization reuse (DirectFidelity._solve) from this many unknowns. Measured on the loaded
# 2-core machine: on the figure (44k dofs) a factorization took 2.0 s against 0.12 s per solve and
# 6 ms per product with K, so CG's ~3-5 iterations per system pay (figure run 177 s against
# 245 s); on the bar (2.4k dofs) 23-80 ms against 1.4-5 ms and 2.6 ms, and a full bar run took
# 4.5 s with reuse against 5.0 s without: too little for giving up its exact path.
REUSE_ABOVE = 20_000
MAX_CONTRAST = 2.0  # κ(K_f⁻¹K) ≤ 2: CG's error falls by ≥ 5.8× per iteration
MAX_CG = 15  # ~ the cost of one factorization in preconditioner solves on the figure
CG_TOL = 1e-10  # the error of u, value and gradient is ≈ this (measured), 100× below 1e-8
ADAPTIVE = True
RECYCLE = 8  # on a 1.3k-hex figure: 4.7 CG iterations per system against 7.2 with 1


class DirectFidelity:
    """½ Σ_k ‖(S_k u_k − ū_k)/u_ref‖² and its gradient in x for numpy ``x`` (n_cells,): one
    numeric factorization, one forward and one adjoint solve with all load cases as columns.

    Parameters
    ----------
    model : the :class:`~torchfem.Elasticity` model (unit scale = E_ref, forces per case).
    vertices : per case (c_k,) observed vertex indices.
    targets : per case (c_k, 3) target displacements, or None (displacements only).
    u_ref : the fidelity's length scale.
    reuse : solve at a new x by CG preconditioned with the factor of a nearby x (see
        :meth:`_solve`); None: on from :data:`REUSE_ABOVE` unknowns.
    max_contrast : largest max(x/x_f) / min(x/x_f) for which the factor of x_f is reused.
    max_cg : CG iterations after which CG gives up and K(x) is factorized.
    cg_tol : CG's relative error target (preconditioned residual / solution norm).
    adaptive : also refactorize when CG costs more than a factor's average evaluation (see
        :meth:`_prepare`); None: :data:`ADAPTIVE`.
    recycle : how many earlier solutions (forward and adjoint, each) span CG's start.
    """

    def __init__(
        self,
        model: Elasticity,
        vertices,
        targets,
        u_ref: float,
        *,
        reuse: bool | None = None,
        max_contrast: float = MAX_CONTRAST,
        max_cg: int = MAX_CG,
        cg_tol: float = CG_TOL,
        adaptive: bool | None = None,
        recycle: int = RECYCLE,
    ):
        # rigid-body modes left free give a singular K that PARDISO need not detect (it depends
        # on the pivot order), so check the supports up front, as the core's solve does
        model.check_constraints_once()
        self.K = StiffnessMap(model)
        self.factor = PardisoFactor(self.K)
        self.dim = model.dim
        self.n_nodes = model.mesh.n_nodes
        F = model.forces.detach().cpu().numpy()  # (n_cases, n_dofs)
        self.b = np.asfortranarray(F[:, self.K.free_dofs].T)  # (n, n_cases)
        index = np.full(self.K.n_dofs, -1)
        index[self.K.free_dofs] = np.arange(self.K.n)
        d = self.dim
        self.obs = []  # per case: (c_k·d,) reduced dof (−1: fixed, displacement 0)
        for v in vertices:
            dofs = v.cpu().numpy()[:, None] * d + np.arange(d)
            self.obs.append(index[dofs.reshape(-1)])
        self.targets = (
            None if targets is None else [t.detach().cpu().numpy().reshape(-1) for t in targets]
        )
        self.u_ref = u_ref
        self.reuse = self.K.n >= REUSE_ABOVE if reuse is None else bool(reuse)
        self.max_contrast = max_contrast
        self.max_cg = max_cg
        self.cg_tol = cg_tol
        self.cg_iterations = 0  # preconditioned CG iterations (each one multi-rhs factor solve)
        self.cg_solves = 0  # systems solved by CG instead of a new factorization
        self.adaptive = ADAPTIVE if adaptive is None else bool(adaptive)
        # wall time of the solves of the evaluation in progress, and of the evaluations since
        # the last factorization (that one included): the amortization rule of _prepare
        self._eval_time = 0.0
        self._eval_factored = False
        self._cycle_time = 0.0
        self._cycle_evals = 0
        self._xf = None  # the x whose K the factor holds
        self._x = None  # the x of the current solution
        self._u = None
        self.recycle = recycle
        self._u_history = []  # the last forward and adjoint solutions, CG's starting space
        self._lam_history = []
        self._cache = None  # (x bytes, value, gradient) of the last evaluation

    @property
    def factorizations(self) -> int:
        return self.factor.factorizations

    def _refactor(self, x: np.ndarray) -> None:
        self.factor.factor(self.K.matrix(x))
        self._xf = x.copy()
        self._eval_factored = True

    def _solve(self, x: np.ndarray, b: np.ndarray, history: list) -> np.ndarray:
        """K(x)⁻¹ b: with the current factor when it is K(x); else, when reuse is on and x is
        within ``max_contrast`` of the factor's x, by CG preconditioned with the factor (started
        from the earlier solutions in ``history``); else (or when CG needs more than ``max_cg``
        iterations) refactorize. The solution is appended to ``history``."""
        u = None
        if self._xf is not None and not np.array_equal(x, self._xf) and self.reuse:
            ratio = x / self._xf
            # the spectrum of K(x_f)⁻¹ K(x) lies in [min ratio, max ratio] (both are sums of
            # the same PSD K_e⁰ with positive weights), so this bounds CG's condition number
            if ratio.max() / ratio.min() <= self.max_contrast:
                u = self._pcg(x, b, history)
        if u is None:
            if self._xf is None or not np.array_equal(x, self._xf):
                self._refactor(x)
            u = self.factor.solve(b)
        if self.reuse:
            history.append(u)
            del history[: -self.recycle]
        return u

    def _pcg(self, x: np.ndarray, b: np.ndarray, history: list) -> np.ndarray | None:
        """Column-wise CG on K(x) u = b preconditioned by the factor; None if not converged
        in ``max_cg`` iterations. Stops when the preconditioned residual z = K_f⁻¹ r, which
        approximates the error K⁻¹ r to within the contrast, is below ``cg_tol`` ‖u‖ in every
        column. The start is the Galerkin (K(x)-energy-optimal) combination of the earlier
        solutions W in ``history`` (Fischer 1998): u₀ = W (WᵀKW)⁺ Wᵀ b, a few sparse products,
        which cost far less than the preconditioner's solves."""
        A = self.K.matrix(x)  # upper triangle: K v = A v + Aᵀ v − diag(A) v
        diag = A.diagonal()[:, None]
        AT = A.T

        def K(v):
            return A @ v + AT @ v - diag * v

        zero = ~np.any(b, axis=0)  # zero rhs: zero solution (a relative test cannot end it)
        if history:
            W = np.concatenate(history, axis=1)
            KW = K(W)
            c = np.linalg.lstsq(W.T @ KW, W.T @ b, rcond=1e-13)[0]
            u, r = W @ c, b - KW @ c
        else:
            u, r = np.zeros_like(b), b.copy()
        u[:, zero], r[:, zero] = 0.0, 0.0
        z = self.factor.solve(r)
        p = z.copy()
        rz = np.einsum("ij,ij->j", r, z)
        for it in range(self.max_cg + 1):
            active = ~zero & (np.linalg.norm(z, axis=0) > self.cg_tol * np.linalg.norm(u, axis=0))
            if not active.any():
                self.cg_solves += 1
                return u
            if it == self.max_cg:
                return None
            self.cg_iterations += 1
            q = K(p[:, active])
            alpha = rz[active] / np.einsum("ij,ij->j", p[:, active], q)
            u[:, active] += alpha * p[:, active]
            r[:, active] -= alpha * q
            z[:, active] = self.factor.solve(r[:, active])
            rz_new = np.einsum("ij,ij->j", r[:, active], z[:, active])
            p[:, active] = z[:, active] + (rz_new / rz[active]) * p[:, active]
            rz[active] = rz_new
        return None  # not reached

    def _prepare(self, x: np.ndarray) -> np.ndarray:
        """Solve the load cases at x, unless x is the current point.

        With ``adaptive``, a stale factor is dropped when the last evaluation's CG took longer
        than the average evaluation since that factor was made (its factorization included):
        the cost per evaluation of a factor's cycle is then at its minimum, as CG slows down
        while x drifts away from the factor's x. This picks the balance between factorizing
        and iterating from measured times, on any machine and mesh size."""
        if self._x is None or not np.array_equal(x, self._x):
            self._close_evaluation()
            if (
                self.reuse
                and self.adaptive
                and self._cycle_evals > 1
                and self._last_time > self._cycle_time / self._cycle_evals
            ):
                self._refactor(x)
            t0 = time.perf_counter()
            self._u = self._solve(x, self.b, self._u_history)
            self._eval_time += time.perf_counter() - t0
            self._x = x.copy()
        return self._u

    def _close_evaluation(self) -> None:
        """Book the finished evaluation's solve time into the current factor's cycle."""
        if self._eval_factored:
            self._cycle_time, self._cycle_evals = 0.0, 0
        self._cycle_time += self._eval_time
        self._cycle_evals += 1
        self._last_time = self._eval_time
        self._eval_time, self._eval_factored = 0.0, False

    def displacements(self, x: np.ndarray) -> np.ndarray:
        """Full displacements (n_cases, n_nodes, dim) for the scale ``x``."""
        u = self._prepare(np.asarray(x, dtype=np.float64))
        full = np.zeros((u.shape[1], self.K.n_dofs))
        full[:, self.K.free_dofs] = u.T
        return full.reshape(u.shape[1], self.n_nodes, self.dim)

    def value_and_grad(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        x = np.asarray(x, dtype=np.float64)
        key = x.tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1], self._cache[2].copy()
        u = self._prepare(x)
        adj = np.zeros_like(u)
        value = 0.0
        for k, (idx, t) in enumerate(zip(self.obs, self.targets, strict=True)):
            moving = idx >= 0
            s = np.zeros(len(idx))
            s[moving] = u[idx[moving], k]
            r = (s - t) / self.u_ref
            value += 0.5 * float(r @ r)
            np.add.at(adj[:, k], idx[moving], r[moving] / self.u_ref)
        t0 = time.perf_counter()
        lam = self._solve(x, adj, self._lam_history)
        self._eval_time += time.perf_counter() - t0
        grad = -self.K.bilinear_grad(lam, u)
        self._cache = (key, value, grad)
        return value, grad.copy()


def available(device: torch.device) -> bool:
    """Whether the direct path runs here: CPU tensors and pypardiso installed."""
    import importlib.util

    return device.type == "cpu" and importlib.util.find_spec("pypardiso") is not None
