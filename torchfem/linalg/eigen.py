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
  returned, so such functions get exact gradients. :func:`cluster_means` builds them. A
  symmetric function sends the same gradient to every member of the cluster; a backward pass
  whose incoming gradient differs across a cluster's members (λ₁ alone of a repeated pair), or
  reaches a cluster cut by k, raises :class:`ClusterGradientError`.
* eigenvectors (simple eigenvalues only): the bordered system
  [[K − λM, Mv], [(Mv)ᵀ, 0]] [z; μ] = [∂L/∂v; 0] gives the adjoint z (Nelson's normalisation
  vᵀMv = 1 enters through −½ (∂L/∂v · v) v dM v). The gradient of an eigenvector in a repeated
  cluster raises :class:`ClusterGradientError` too.

Both are first-order only (see :mod:`torchfem.linalg.autograd`).

Eigenvector signs are fixed by a deterministic reference vector (vᵀw > 0), so they vary smoothly
with the parameters.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import torch

from ..errors import TorchFEMError
from .autograd import once_differentiable
from .pattern import SparsePattern
from .shift_invert import ARPACK_MAXITER, default_shift, sign_reference, solve_pairs

#: Default relative tolerance below which neighbouring eigenvalues count as one repeated cluster.
CLUSTER_RTOL = 1e-6

#: What :func:`eigsh` and :meth:`torchfem.Modal.modes` do when the k-th eigenvalue's repeated
#: cluster continues beyond k.
CUT_CLUSTER_POLICIES = ("warn", "drop", "raise")


class ClusterCutWarning(UserWarning):
    """The last requested eigenvalue belongs to a repeated cluster that continues beyond it.

    ``cut_cluster="drop"`` returns whole clusters only (the cut members are left out) and
    ``cut_cluster="raise"`` refuses; both replace this warning."""


class ClusterGradientError(TorchFEMError):
    """A backward pass asked for the gradient of one member of a repeated eigenvalue cluster
    (or of its eigenvector), which does not exist; symmetric functions of the whole cluster
    (sum, mean, :func:`cluster_means`) have one."""


@dataclass(frozen=True)
class Eigenpairs:
    """Result of :func:`eigsh`.

    Attributes
    ----------
    eigenvalues : (k,) ascending; carries gradients to K's and M's values.
    eigenvectors : (n, k) M-orthonormal (VᵀMV = I); carries gradients (simple eigenvalues).
    clusters : index tuples of repeated eigenvalues among the returned ones (two or more
        members each; see :func:`eigenvalue_clusters`).
    cut : indices, in the requested numbering 0 … k−1, of the members of the last cluster when
        it continues beyond the k requested; () when every cluster is whole. With
        ``cut_cluster="drop"`` these are the pairs left out, so ``len(eigenvalues) = k −
        len(cut)``.
    backend : factorization of K − σM (``"splu"``, ``"pardiso"`` …, or ``"dense"`` for tiny
        problems solved by LAPACK).
    sigma : the shift used (None for a dense solve).
    iterations : shift-invert solves (K − σM)⁻¹ b ARPACK made (its Lanczos steps; 0 dense).
    residual : largest relative residual ‖Kv − λMv‖ / (‖Kv‖ + (|λ| + |σ|) ‖Mv‖) of the
        returned pairs (checked ≤ 1e-6).

    Unpacks as ``eigenvalues, eigenvectors = eigsh(...)``.
    """

    eigenvalues: torch.Tensor
    eigenvectors: torch.Tensor
    clusters: tuple[tuple[int, ...], ...] = ()
    cut: tuple[int, ...] = ()
    backend: str = ""
    sigma: float | None = None
    iterations: int = 0
    residual: float = 0.0

    def __iter__(self):
        return iter((self.eigenvalues, self.eigenvectors))


@dataclass(frozen=True)
class _Spectrum:
    """What the forward pass learnt besides the tensors (clusters in the requested k)."""

    clusters: tuple[tuple[int, ...], ...]
    cut: tuple[int, ...]
    backend: str
    sigma: float | None
    iterations: int
    residual: float


def eigsh(
    pattern: SparsePattern,
    K: torch.Tensor,
    M: torch.Tensor,
    k: int,
    *,
    sigma: float | None = None,
    backend: str = "auto",
    tol: float = 0.0,
    maxiter: int = ARPACK_MAXITER,
    cluster_rtol: float = CLUSTER_RTOL,
    cut_cluster: str = "warn",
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
    maxiter : ARPACK's restarts before it gives up with :class:`~torchfem.ConvergenceError`.
    cluster_rtol : relative gap below which eigenvalues count as repeated (see
        :func:`eigenvalue_clusters`); used for ``cut_cluster`` and to refuse gradients of single
        cluster members.
    cut_cluster : when the k-th eigenvalue's cluster continues beyond k: ``"warn"``
        (:class:`ClusterCutWarning`, the k pairs are returned), ``"drop"`` (the cut members are
        left out: every returned cluster is whole, fewer than k pairs come back) or ``"raise"``
        (:class:`~torchfem.TorchFEMError`).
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
        ``eigenvectors`` (n, k) with VᵀMV = I, both carrying gradients to ``K`` and ``M``, with
        the clusters, the cut and the solver's statistics.

    Notes
    -----
    Individual members of a repeated cluster are not differentiable: use symmetric functions of
    the whole cluster (sum, mean, :func:`cluster_means`); a backward pass through one member
    raises :class:`ClusterGradientError`. Request enough eigenpairs to contain whole clusters.

    Examples
    --------
    >>> import torch
    >>> from torchfem.linalg import SparsePattern, eigsh
    >>> crow, col = torch.tensor([0, 2, 4]), torch.tensor([0, 1, 0, 1])
    >>> pattern = SparsePattern(crow, col, torch.tensor([0, 0, 1, 1]), 2)
    >>> K = torch.tensor([2.0, -1.0, -1.0, 2.0], dtype=torch.float64)
    >>> M = torch.tensor([1.0, 0.0, 0.0, 1.0], dtype=torch.float64)
    >>> pairs = eigsh(pattern, K, M, 1)
    >>> round(float(pairs.eigenvalues[0]), 6), pairs.backend
    (1.0, 'dense')
    """
    opts = _options(pattern, K, M, k, sigma, backend, tol, maxiter, cluster_rtol, mass_block)
    check_cut_policy(cut_cluster)
    pairs = _eigsh(pattern, K, M, int(k), opts, context)
    label = f"eigenvalue {k - 1} belongs to a repeated cluster that continues beyond the {k}"
    return apply_cut_policy(pairs, cut_cluster, label, "request more eigenpairs")


def _options(pattern, K, M, k, sigma, backend, tol, maxiter, cluster_rtol, mass_block) -> dict:
    """The checked options of :func:`eigsh` as the dict its forward pass reads."""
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
    if not (np.isfinite(tol) and 0 <= tol < 1):
        raise TorchFEMError(f"tol must be in [0, 1) (0: machine precision), got {tol}")
    if not isinstance(maxiter, int | np.integer) or isinstance(maxiter, bool) or maxiter < 1:
        raise TorchFEMError(f"maxiter must be a positive integer, got {maxiter!r}")
    if cluster_rtol < 0:
        raise TorchFEMError(f"cluster_rtol must be non-negative, got {cluster_rtol}")
    if not isinstance(mass_block, int | np.integer) or mass_block < 1 or n % mass_block:
        raise TorchFEMError(
            f"mass_block must be a positive integer dividing n = {n}, got {mass_block!r}"
        )
    return {
        "sigma": None if sigma is None else float(sigma),
        "backend": backend,
        "tol": float(tol),
        "maxiter": int(maxiter),
        "cluster_rtol": float(cluster_rtol),
        "mass_block": int(mass_block),
    }


def _eigsh(pattern, K, M, k, opts, context) -> Eigenpairs:
    """:func:`eigsh` without input checks and without the cut-cluster policy."""
    lam, V, spectrum = _Eigsh.apply(K, M.to(K.dtype), pattern, k, opts, context)
    return Eigenpairs(lam, V, **vars(spectrum))


def check_cut_policy(policy: str) -> None:
    if policy not in CUT_CLUSTER_POLICIES:
        raise TorchFEMError(
            f"cut_cluster must be one of {', '.join(map(repr, CUT_CLUSTER_POLICIES))}, "
            f"got {policy!r}"
        )


def apply_cut_policy(pairs: Eigenpairs, policy: str, what: str, advice: str) -> Eigenpairs:
    """``pairs`` after the ``cut_cluster`` policy: unchanged (with a :class:`ClusterCutWarning`
    for ``"warn"``), without the cut members (``"drop"``), or an error (``"raise"``). ``what``
    and ``advice`` make the message (e.g. "mode 3 belongs to …", "ask for more modes")."""
    if not pairs.cut:
        return pairs
    if policy == "raise":
        raise TorchFEMError(f"{what} requested: {advice}, or pass cut_cluster='drop'")
    if policy == "warn":
        warnings.warn(
            f"{what} requested: {advice} so that whole clusters are returned, or pass "
            "cut_cluster='drop'",
            ClusterCutWarning,
            stacklevel=3,
        )
        return pairs
    keep = pairs.cut[0]
    clusters = tuple(c for c in pairs.clusters if c[-1] < keep)
    return Eigenpairs(
        pairs.eigenvalues[:keep],
        pairs.eigenvectors[:, :keep],
        clusters,
        pairs.cut,
        pairs.backend,
        pairs.sigma,
        pairs.iterations,
        pairs.residual,
    )


def eigenvalue_clusters(
    eigenvalues: torch.Tensor, rtol: float = CLUSTER_RTOL, atol: float = 0.0
) -> tuple[tuple[int, ...], ...]:
    """Groups of repeated eigenvalues, as tuples of indices (only groups of two or more).

    ``eigenvalues`` (k,) ascending; neighbours i, i+1 belong to one cluster when
    λ_{i+1} − λ_i ≤ rtol · max(|λ_i|, |λ_{i+1}|) + atol (a chain of such neighbours is one
    cluster). ``atol`` matters only near zero (rigid-body modes).

    Examples
    --------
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


def _cluster_tolerance(cluster_rtol: float) -> float:
    """Relative spread of the incoming gradient over a cluster still taken as symmetric: a
    symmetric function of eigenvalues that differ by up to cluster_rtol sends gradients that
    differ by about as much (λ₁² + λ₂² sends 2λ₁, 2λ₂)."""
    return max(10.0 * cluster_rtol, 1e-10)


def _check_cluster_gradient(grad_lam, clusters, cut, rtol) -> None:
    """Raise :class:`ClusterGradientError` unless ``grad_lam`` (k,) is the gradient of a
    symmetric function on every cluster: equal on the members of a whole cluster, zero on a
    cut one (whose missing members the caller cannot see)."""
    for c in clusters:
        g = grad_lam[list(c)]
        if cut and c == cut:
            if (g != 0).any():
                raise ClusterGradientError(
                    f"eigenvalue {c[0] if len(c) == 1 else c} belongs to a repeated cluster that "
                    "continues beyond the eigenpairs computed: it has no gradient; request more "
                    "eigenpairs and differentiate a symmetric function of the whole cluster (its "
                    "sum or mean, cluster_means)"
                )
            continue
        scale = float(g.abs().max())
        if scale > 0 and float(g.max() - g.min()) > rtol * scale:
            raise ClusterGradientError(
                f"the gradient reaches the repeated eigenvalues {c} unequally "
                f"({', '.join(f'{float(v):.3g}' for v in g)}): a single member of a cluster "
                "has no gradient; differentiate a symmetric function of the whole cluster "
                "(its sum or mean, cluster_means / Modes.cluster_means)"
            )


class _Eigsh(torch.autograd.Function):
    """Forward: shift-invert ARPACK + Rayleigh–Ritz. Backward: first-order perturbation theory
    on the pattern's nonzeros (see the module docstring)."""

    @staticmethod
    def forward(ctx, K, M, pattern, k, opts, context):
        n = pattern.n
        probe = min(k + 1, n)  # one extra pair tells whether the k-th cluster is cut
        lam, V, name, sigma_used, solves, residual = solve_pairs(
            pattern, K, M, probe, opts, context
        )
        V = V * np.where(sign_reference(n) @ V < 0, -1.0, 1.0)
        # Rigid-body modes come out at round-off level (~1e-16 of the largest eigenvalue, whose
        # order is s = max diag K / diag M), not exactly zero: a floor of 1e-9 s groups them.
        atol = 1e-4 * abs(default_shift(pattern, K, M))
        clusters = eigenvalue_clusters(torch.from_numpy(lam), opts["cluster_rtol"], atol)
        cut_group = next((c for c in clusters if k - 1 in c and k in c), ()) if probe > k else ()
        cut = tuple(i for i in cut_group if i < k)
        # every cluster among the k, cut ones truncated (a truncated one may be a single index)
        in_k = tuple(tuple(i for i in c if i < k) for c in clusters if c[0] < k)
        lam_t = torch.from_numpy(lam[:k]).to(dtype=K.dtype, device=K.device)
        V_t = torch.from_numpy(np.ascontiguousarray(V[:, :k])).to(dtype=K.dtype, device=K.device)
        ctx.pattern, ctx.clusters, ctx.cut = pattern, in_k, cut
        ctx.rtol = _cluster_tolerance(opts["cluster_rtol"])
        ctx.save_for_backward(K, M, lam_t, V_t)
        ctx.set_materialize_grads(False)
        spectrum = _Spectrum(
            tuple(c for c in in_k if len(c) > 1), cut, name, sigma_used, solves, residual
        )
        return lam_t, V_t, spectrum

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_lam, grad_V, _):
        K, M, lam, V = ctx.saved_tensors
        pattern: SparsePattern = ctx.pattern
        row, col = pattern.row, pattern.col
        gK = torch.zeros_like(K)
        gM = torch.zeros_like(M)
        if grad_lam is not None:
            _check_cluster_gradient(grad_lam, ctx.clusters, ctx.cut, ctx.rtol)
            for i in torch.nonzero(grad_lam).reshape(-1).tolist():
                vv = V[row, i] * V[col, i]
                gK = gK + grad_lam[i] * vv
                gM = gM - (grad_lam[i] * lam[i]) * vv
        if grad_V is not None:
            active = torch.nonzero(grad_V.abs().amax(0) > 0).reshape(-1).tolist()
            for i in active:
                cluster = next((c for c in ctx.clusters if i in c), None)
                if cluster is not None:
                    raise ClusterGradientError(
                        f"eigenvector {i} belongs to the repeated cluster {cluster}"
                        f"{' (cut by k)' if i in ctx.cut else ''}: its eigenvectors are not "
                        "unique and have no gradient; use functions that do not depend on the "
                        "basis of the eigenspace"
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
