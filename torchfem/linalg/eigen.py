"""Smallest eigenpairs of the sparse generalized problem K v = λ M v, with autograd.

K (stiffness, symmetric positive semi-definite) and M (mass, symmetric positive definite) are CSR
values on one :class:`~torchfem.linalg.SparsePattern`. The forward pass runs ARPACK
(:func:`scipy.sparse.linalg.eigsh`) in shift-invert mode around a shift σ below the spectrum,
with (K − σM)⁻¹ applied by a factorization from :func:`~torchfem.linalg.factorize`; a negative
shift keeps K − σM positive definite even when K is singular (free-free structures, rigid-body
modes), so the default Cholesky-type backends apply. A final Rayleigh–Ritz step makes the
eigenvectors exactly M-orthonormal.

Gradients (Seyranian, Lund & Olhoff 1994, Struct. Optim. 8:207, for the repeated case):

* eigenvalues: dλ_i = v_iᵀ (dK − λ_i dM) v_i. For a cluster of equal eigenvalues the individual
  λ_i are not differentiable (only directionally), but any *symmetric* function of the cluster
  (its sum, its mean) is, and the formula above summed over the cluster equals the trace of the
  cluster's projected perturbation: it does not depend on which basis of the eigenspace the solver
  returned, so such functions get exact gradients. :func:`cluster_means` builds them.
* eigenvectors (simple eigenvalues only): the bordered system
  [[K − λM, Mv], [(Mv)ᵀ, 0]] [z; μ] = [∂L/∂v; 0] gives the adjoint z (Nelson's normalisation
  vᵀMv = 1 enters through −½ (∂L/∂v · v) v dM v). Asking for the gradient of an eigenvector in a
  repeated cluster raises :class:`~torchfem.TorchFEMError`.

Eigenvector signs are fixed by a deterministic reference vector (vᵀw > 0), so they vary smoothly
with the parameters.
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np
import torch

from ..errors import ConvergenceError, TorchFEMError
from .backends import choose_backend, factorize
from .pattern import SparsePattern

#: Up to this many unknowns ``backend="auto"`` factorizes K − σM with SuperLU (see _solve_pairs).
EIGEN_SPLU_DOFS = 10_000

#: Default relative tolerance below which neighbouring eigenvalues count as one repeated cluster.
CLUSTER_RTOL = 1e-6


class ClusterCutWarning(UserWarning):
    """The last requested eigenvalue belongs to a repeated cluster that continues beyond it.

    A caller that handles clusters itself (requests spare eigenpairs and drops a cut trailing
    cluster) can silence exactly this warning with ``warnings.simplefilter("ignore",
    ClusterCutWarning)``."""


class Eigenpairs(NamedTuple):
    """Result of :func:`eigsh`: ``eigenvalues`` (k,) ascending, ``eigenvectors`` (n, k)
    M-orthonormal (VᵀMV = I)."""

    eigenvalues: torch.Tensor
    eigenvectors: torch.Tensor


def eigsh(
    pattern: SparsePattern,
    K: torch.Tensor,
    M: torch.Tensor,
    k: int,
    *,
    sigma: float | None = None,
    backend: str = "auto",
    tol: float = 0.0,
    cluster_rtol: float = CLUSTER_RTOL,
    mass_block: int = 1,
    **context,
) -> Eigenpairs:
    """The ``k`` smallest eigenpairs of K v = λ M v, differentiable in K's and M's values.

    Parameters
    ----------
    pattern : CSR structure shared by K and M (n × n).
    K : (nnz,) stiffness values; symmetric positive semi-definite.
    M : (nnz,) mass values; symmetric positive definite.
    k : number of eigenpairs, 1 ≤ k < n.
    sigma : shift of the shift-invert transformation. The default is a small negative multiple
        of max(diag K / diag M), below every eigenvalue, so that K − σM is positive definite even
        for singular K. A shift inside the spectrum finds the k eigenvalues nearest σ instead and
        needs an indefinite solver (``backend="auto"`` then uses ``"splu"``).
    backend : factorization backend for K − σM (see :func:`torchfem.linalg.available_backends`).
    tol : ARPACK's relative tolerance (0 = machine precision).
    cluster_rtol : relative gap below which eigenvalues count as repeated (see
        :func:`eigenvalue_clusters`); used to warn when the k-th eigenvalue's cluster continues
        beyond k, and to refuse eigenvector gradients in clusters.
    mass_block : b > 1 declares M = M₁ ⊗ I_b (one scalar mass matrix per displacement component,
        dofs interleaved node·b + axis, as for any element mass ρ∫NᵀN with isotropic density):
        ARPACK's M-products, ~4 per solve, then use the b²-times smaller M₁ (2–3× faster on a
        quadratic-wedge bar). Checked on a random vector; a mismatch raises
        :class:`~torchfem.TorchFEMError`.
    context : passed to the backend (e.g. ``near_nullspace`` for ``"amg"``).

    Returns
    -------
    Eigenpairs
        ``eigenvalues`` (k,) ascending (rad²/s² for stiffness in N/m and mass in kg) and
        ``eigenvectors`` (n, k) with VᵀMV = I. Both carry gradients to ``K`` and ``M``.

    Notes
    -----
    Individual members of a repeated cluster are not differentiable: use symmetric functions of
    the whole cluster (sum, mean, :func:`cluster_means`). Request enough eigenpairs to contain
    whole clusters; a warning says when the k-th eigenvalue's cluster is cut.

    Example
    -------
    >>> import torch
    >>> from torchfem.linalg import SparsePattern, eigsh
    >>> crow, col = torch.tensor([0, 2, 4]), torch.tensor([0, 1, 0, 1])
    >>> pattern = SparsePattern(crow, col, torch.tensor([0, 0, 1, 1]), 2)
    >>> K = torch.tensor([2.0, -1.0, -1.0, 2.0], dtype=torch.float64)
    >>> M = torch.tensor([1.0, 0.0, 0.0, 1.0], dtype=torch.float64)
    >>> round(float(eigsh(pattern, K, M, 1).eigenvalues[0]), 6)
    1.0
    """
    n = pattern.n
    if not isinstance(k, int | np.integer) or isinstance(k, bool) or not 1 <= k < n:
        raise TorchFEMError(f"k must be an integer in [1, {n - 1}] for an {n}×{n} matrix, got {k}")
    for name, v in (("K", K), ("M", M)):
        if v.shape != (pattern.nnz,):
            raise TorchFEMError(
                f"{name} must hold the pattern's {pattern.nnz} values, got {tuple(v.shape)}"
            )
        if not torch.isfinite(v).all():
            raise TorchFEMError(f"{name} has NaN or inf entries: check the design parameters")
    if sigma is not None and not np.isfinite(sigma):
        raise TorchFEMError(f"sigma must be a finite number, got {sigma}")
    if cluster_rtol < 0:
        raise TorchFEMError(f"cluster_rtol must be non-negative, got {cluster_rtol}")
    if not isinstance(mass_block, int | np.integer) or mass_block < 1 or n % mass_block:
        raise TorchFEMError(
            f"mass_block must be a positive integer dividing n = {n}, got {mass_block!r}"
        )
    pairs, info = _eigsh(
        pattern, K, M, int(k), sigma, backend, tol, cluster_rtol, context, int(mass_block)
    )
    if info["cut_cluster"]:
        warnings.warn(
            f"eigenvalue {k - 1} belongs to a repeated cluster that continues beyond the {k} "
            "requested: request more eigenpairs so that whole clusters are returned",
            ClusterCutWarning,
            stacklevel=2,
        )
    return pairs


def _eigsh(pattern, K, M, k, sigma, backend, tol, cluster_rtol, context, mass_block=1):
    """:func:`eigsh` without input checks or warnings; also returns the forward's ``info``
    (``cut_cluster``, ``clusters`` among the k, ``backend``, ``sigma``)."""
    info: dict = {}
    opts = {"sigma": sigma, "backend": backend, "tol": tol, "cluster_rtol": cluster_rtol}
    opts["mass_block"] = mass_block
    lam, V = _Eigsh.apply(K, M.to(K.dtype), pattern, k, opts, context, info)
    return Eigenpairs(lam, V), info


def eigenvalue_clusters(
    eigenvalues: torch.Tensor, rtol: float = CLUSTER_RTOL, atol: float = 0.0
) -> tuple[tuple[int, ...], ...]:
    """Groups of repeated eigenvalues, as tuples of indices (only groups of two or more).

    ``eigenvalues`` (k,) ascending; neighbours i, i+1 belong to one cluster when
    λ_{i+1} − λ_i ≤ rtol · max(|λ_i|, |λ_{i+1}|) + atol (a chain of such neighbours is one
    cluster). ``atol`` matters only near zero (rigid-body modes).

    Example
    -------
    >>> import torch
    >>> eigenvalue_clusters(torch.tensor([1.0, 2.0, 2.0 + 1e-9, 3.0]))
    ((1, 2),)
    """
    lam = eigenvalues.detach().cpu().double().numpy().reshape(-1)
    if len(lam) and np.any(np.diff(lam) < -max(atol, 1e-12 * np.abs(lam).max())):
        raise TorchFEMError("eigenvalues must be sorted ascending to find clusters")
    gap = np.diff(lam)
    close = gap <= rtol * np.maximum(np.abs(lam[:-1]), np.abs(lam[1:])) + atol
    groups, start = [], 0
    for i in range(1, len(lam) + 1):
        if i == len(lam) or not close[i - 1]:
            if i - start > 1:
                groups.append(tuple(range(start, i)))
            start = i
    return tuple(groups)


def cluster_means(
    eigenvalues: torch.Tensor,
    clusters: tuple[tuple[int, ...], ...] | None = None,
    rtol: float = CLUSTER_RTOL,
    atol: float = 0.0,
) -> torch.Tensor:
    """Eigenvalues with every repeated cluster replaced by its mean, shape (k,).

    The mean is a symmetric function of the cluster, so its gradient is exact even where the
    members are equal (the members themselves are not differentiable there). ``clusters``
    defaults to :func:`eigenvalue_clusters` ``(eigenvalues, rtol, atol)``.
    """
    if clusters is None:
        clusters = eigenvalue_clusters(eigenvalues, rtol, atol)
    if not clusters:
        return eigenvalues
    out = eigenvalues.clone()
    for group in clusters:
        idx = torch.as_tensor(group, device=eigenvalues.device)
        out = out.index_copy(0, idx, eigenvalues[idx].mean().expand(len(group)))
    return out


# ---------------------------------------------------------------------------- forward helpers
def default_shift(pattern: SparsePattern, K: torch.Tensor, M: torch.Tensor) -> float:
    """A shift just below zero, scaled by max(diag K / diag M) (the order of the largest
    eigenvalue): K − σM is then positive definite with a condition number near 10⁵ · cond(M),
    and the eigenvalues nearest σ are the smallest ones. A shift of −1e-8 · scale left rigid-body
    residuals of free-free quadratic-wedge meshes just above the 1e-6 check."""
    dK = pattern.diagonal(K).detach().double()
    dM = pattern.diagonal(M).detach().double()
    if (dM <= 0).any():
        raise TorchFEMError("the mass matrix has non-positive diagonal entries: it must be PD")
    scale = float((dK.abs() / dM).max())
    return -1e-5 * (scale if scale > 0 else 1.0)


def _sign_reference(n: int) -> np.ndarray:
    # A fixed generic vector: vᵀw = 0 happens on a measure-zero set of parameters only.
    return np.random.default_rng(20240613).standard_normal(n)


def _block_mass(Ms, b):
    """M x through M₁ = M[::b, ::b] when M = M₁ ⊗ I_b, as a LinearOperator (see ``mass_block``)."""
    import scipy.sparse.linalg as ssl

    M1 = Ms[::b, ::b].tocsr()
    probe = np.random.default_rng(1).standard_normal(Ms.shape[0])
    full, blocked = Ms @ probe, (M1 @ probe.reshape(-1, b)).reshape(-1)
    if np.linalg.norm(full - blocked) > 1e-12 * np.linalg.norm(full):
        raise TorchFEMError(
            f"mass_block={b}: M is not a scalar mass matrix times I_{b} with interleaved dofs"
        )

    def matvec(x):
        return (M1 @ x.reshape(-1, b)).reshape(x.shape)

    return ssl.LinearOperator(Ms.shape, matvec=matvec, dtype=np.float64)


def _solve_pairs(pattern, K, M, k, sigma, backend, tol, context, mass_block=1):
    """Eigenvalues (k,) ascending and M-orthonormal eigenvectors (n, k), numpy float64."""
    import scipy.linalg as sla
    import scipy.sparse.linalg as ssl

    n = pattern.n
    Ks, Ms = pattern.scipy(K), pattern.scipy(M)
    if k >= n - 1:  # ARPACK needs k < n − 1 (here k may include the cluster probe): go dense
        lam, V = sla.eigh(Ks.toarray(), Ms.toarray())
        return lam[:k], V[:, :k], "dense", None
    if sigma is None:
        sigma = default_shift(pattern, K, M)
    if backend == "auto":
        # ARPACK makes ~40 single-vector solves: below ~10k dofs SuperLU's solve latency beats
        # PARDISO's threaded one (measured on 2 loaded cores: 2 ms vs 50 ms at 3k dofs; even at
        # 17k dofs). PARDISO here runs in SPD mode, so a shift inside the spectrum needs an LU.
        small = pattern.n <= EIGEN_SPLU_DOFS
        backend = "splu" if sigma > 0 or small else choose_backend(pattern, K, **context)
    solver = factorize(pattern, K - sigma * M, backend, **context)
    like = K.detach()

    def op(b):
        return solver.solve(torch.from_numpy(np.ascontiguousarray(b)).to(like)).cpu().numpy()

    opinv = ssl.LinearOperator((n, n), matvec=op, dtype=np.float64)
    v0 = np.random.default_rng(0).standard_normal(n)  # deterministic: reproducible modes
    Mop = Ms if mass_block == 1 else _block_mass(Ms, mass_block)
    try:
        lam, V = ssl.eigsh(Ks, k=k, M=Mop, sigma=sigma, which="LM", OPinv=opinv, tol=tol, v0=v0)
    except ssl.ArpackNoConvergence as exc:
        raise ConvergenceError(
            f"ARPACK found only {len(exc.eigenvalues)} of {k} eigenpairs; raise tol or change sigma"
        ) from None
    # Rayleigh–Ritz on the computed subspace: exact M-orthonormality, best eigenvalues in it.
    KV, MV = Ks @ V, Ms @ V
    Kr, Mr = V.T @ KV, V.T @ MV
    lam, Q = sla.eigh(0.5 * (Kr + Kr.T), 0.5 * (Mr + Mr.T))
    V = V @ Q
    res = np.linalg.norm(KV @ Q - (MV @ Q) * lam, axis=0)
    ref = np.linalg.norm(KV @ Q, axis=0) + (np.abs(lam) + abs(sigma)) * np.linalg.norm(
        MV @ Q, axis=0
    )
    worst = float((res / ref).max())
    if not np.isfinite(worst) or worst > 1e-6:
        raise ConvergenceError(
            f"eigenpairs not converged: relative residual {worst:.1e} (backend {solver.name})"
        )
    return lam, V, solver.name, sigma


class _Eigsh(torch.autograd.Function):
    """Forward: shift-invert ARPACK + Rayleigh–Ritz. Backward: first-order perturbation theory
    on the pattern's nonzeros (see the module docstring)."""

    @staticmethod
    def forward(ctx, K, M, pattern, k, opts, context, info):
        n = pattern.n
        probe = min(k + 1, n)  # one extra pair tells whether the k-th cluster is cut
        solve_opts = (opts["sigma"], opts["backend"], opts["tol"], context)
        lam, V, name, sigma_used = _solve_pairs(
            pattern, K, M, probe, *solve_opts, opts.get("mass_block", 1)
        )
        V = V * np.where(_sign_reference(n) @ V < 0, -1.0, 1.0)
        rtol = opts["cluster_rtol"]
        # Rigid-body modes come out at round-off level (~1e-16 of the largest eigenvalue, whose
        # order is s = max diag K / diag M), not exactly zero: a floor of 1e-12 s groups them.
        atol = 1e-4 * abs(default_shift(pattern, K, M))
        clusters = eigenvalue_clusters(torch.from_numpy(lam), rtol, atol)
        info["cut_cluster"] = probe > k and any(k - 1 in c and k in c for c in clusters)
        lam_t = torch.from_numpy(lam[:k]).to(dtype=K.dtype, device=K.device)
        V_t = torch.from_numpy(np.ascontiguousarray(V[:, :k])).to(dtype=K.dtype, device=K.device)
        ctx.pattern, ctx.backend_name = pattern, name
        ctx.clusters = tuple(tuple(i for i in c if i < k) for c in clusters if c[0] < k)
        info.update(
            clusters=tuple(c for c in ctx.clusters if len(c) > 1), backend=name, sigma=sigma_used
        )
        ctx.save_for_backward(K, M, lam_t, V_t)
        ctx.set_materialize_grads(False)
        return lam_t, V_t

    @staticmethod
    def backward(ctx, grad_lam, grad_V):
        K, M, lam, V = ctx.saved_tensors
        pattern: SparsePattern = ctx.pattern
        row, col = pattern.row, pattern.col
        gK = torch.zeros_like(K)
        gM = torch.zeros_like(M)
        if grad_lam is not None:
            for i in torch.nonzero(grad_lam).reshape(-1).tolist():
                vv = V[row, i] * V[col, i]
                gK = gK + grad_lam[i] * vv
                gM = gM - (grad_lam[i] * lam[i]) * vv
        if grad_V is not None:
            active = torch.nonzero(grad_V.abs().amax(0) > 0).reshape(-1).tolist()
            for i in active:
                cluster = next((c for c in ctx.clusters if i in c), None)
                if cluster is not None:
                    raise TorchFEMError(
                        f"eigenvector {i} belongs to the repeated cluster {cluster}: its "
                        "eigenvectors are not unique and have no gradient; use functions that do "
                        "not depend on the basis of the eigenspace"
                    )
                dK, dM = _eigenvector_adjoint(pattern, K, M, lam[i], V[:, i], grad_V[:, i])
                gK, gM = gK + dK, gM + dM
        return (
            gK if ctx.needs_input_grad[0] else None,
            gM if ctx.needs_input_grad[1] else None,
            None,
            None,
            None,
            None,
            None,
        )


def _eigenvector_adjoint(pattern, K, M, lam, v, g):
    """Gradients on K's and M's values of L(v) for a simple eigenpair (λ, v), vᵀMv = 1."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    A = pattern.scipy(K - lam * M)
    Mv = pattern.scipy(M) @ v.detach().cpu().double().numpy()
    B = sp.bmat([[A, sp.csr_matrix(Mv[:, None])], [sp.csr_matrix(Mv[None, :]), None]], "csc")
    rhs = np.concatenate([g.detach().cpu().double().numpy(), [0.0]])
    try:
        z = splu(B).solve(rhs)[:-1]
    except RuntimeError:
        raise TorchFEMError(
            "eigenvector gradient: the bordered system is singular (the eigenvalue is repeated)"
        ) from None
    z = torch.from_numpy(z).to(v)
    row, col = pattern.row, pattern.col
    zv = 0.5 * (z[row] * v[col] + v[row] * z[col])
    vv = v[row] * v[col]
    return -zv, lam * zv - 0.5 * torch.dot(g, v) * vv
