"""The forward pass of :func:`torchfem.linalg.eigsh`: ARPACK in shift-invert mode.

K v = λ M v is solved for the eigenvalues nearest a shift σ by Lanczos on (K − σM)⁻¹ M
(:func:`scipy.sparse.linalg.eigsh`), with (K − σM)⁻¹ applied by a factorization from
:func:`~torchfem.linalg.factorize`. A shift below the spectrum keeps K − σM positive definite
even for singular K (free structures), so the Cholesky-type backends apply. A Rayleigh–Ritz step
on the computed subspace then makes the eigenvectors exactly M-orthonormal, and the residuals
are checked.
"""

from __future__ import annotations

import numpy as np
import torch

from ..errors import ConvergenceError, TorchFEMError
from .backends import choose_backend, factorize
from .pattern import SparsePattern

__all__ = ["ARPACK_MAXITER", "EIGEN_SPLU_DOFS", "default_shift", "sign_reference", "solve_pairs"]

#: Up to this many unknowns ``backend="auto"`` factorizes K − σM with SuperLU (see solve_pairs).
EIGEN_SPLU_DOFS = 10_000

#: Default cap on ARPACK's restarts. A well-posed problem converges in a few (30–130 shift-invert
#: solves in the tests); a spectrum that starts with thousands of near-equal spurious eigenvalues
#: (near-void SIMP cells) never does, and scipy's own default (10 n restarts) runs for hours.
ARPACK_MAXITER = 300


def default_shift(pattern: SparsePattern, K: torch.Tensor, M: torch.Tensor) -> float:
    """A shift just below zero, scaled by max(diag K / diag M) (the order of the largest
    eigenvalue): K − σM is then positive definite with a condition number near 10⁵ · cond(M),
    and the eigenvalues nearest σ are the smallest ones. A shift of −1e-8 · scale left rigid-body
    residuals of free-free quadratic-wedge meshes just above the 1e-6 check."""
    dK = pattern.diagonal(K).detach().double()
    dM = pattern.diagonal(M).detach().double()
    if (dM <= 0).any():
        raise TorchFEMError(
            f"the mass matrix has {int((dM <= 0).sum())} dofs without mass (non-positive diagonal "
            "entries; cells with mass_scale or density 0 around them): give every cell a positive "
            "mass, e.g. mass_scale=x.clamp_min(1e-3) with a low-density stiffness law such as "
            "torchfem.interpolation.pedersen (docs/modal.md), or fix those dofs"
        )
    scale = float((dK.abs() / dM).max())
    return -1e-5 * (scale if scale > 0 else 1.0)


def sign_reference(n: int) -> np.ndarray:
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


def solve_pairs(pattern, K, M, k, opts, context):
    """Eigenvalues (k,) ascending and M-orthonormal eigenvectors (n, k), numpy float64, with
    the backend, the shift, the number of shift-invert solves and the largest residual."""
    import scipy.linalg as sla
    import scipy.sparse.linalg as ssl

    n = pattern.n
    Ks, Ms = pattern.scipy(K), pattern.scipy(M)
    if k >= n - 1:  # ARPACK needs k < n − 1 (here k may include the cluster probe): go dense
        lam, V = sla.eigh(Ks.toarray(), Ms.toarray())
        return lam[:k], V[:, :k], "dense", None, 0, 0.0
    sigma = opts["sigma"]
    if sigma is None:
        sigma = default_shift(pattern, K, M)
    backend = opts["backend"]
    if backend == "auto":
        # ARPACK makes ~40 single-vector solves: below ~10k dofs SuperLU's solve latency beats
        # PARDISO's threaded one (measured on 2 loaded cores: 2 ms vs 50 ms at 3k dofs; even at
        # 17k dofs). PARDISO here runs in SPD mode, so a shift inside the spectrum needs an LU.
        small = pattern.n <= EIGEN_SPLU_DOFS
        backend = "splu" if sigma > 0 or small else choose_backend(pattern, K, **context)
    solver = factorize(pattern, K - sigma * M, backend, **context)
    like = K.detach()
    solves = [0]

    def op(b):
        solves[0] += 1
        return solver.solve(torch.from_numpy(np.ascontiguousarray(b)).to(like)).cpu().numpy()

    opinv = ssl.LinearOperator((n, n), matvec=op, dtype=np.float64)
    v0 = np.random.default_rng(0).standard_normal(n)  # deterministic: reproducible modes
    mass_block = opts["mass_block"]
    Mop = Ms if mass_block == 1 else _block_mass(Ms, mass_block)
    try:
        lam, V = ssl.eigsh(
            Ks,
            k=k,
            M=Mop,
            sigma=sigma,
            which="LM",
            OPinv=opinv,
            tol=opts["tol"],
            v0=v0,
            maxiter=opts["maxiter"],
        )
    except ssl.ArpackNoConvergence as exc:
        raise ConvergenceError(
            f"ARPACK found only {len(exc.eigenvalues)} of {k} eigenpairs in {opts['maxiter']} "
            f"restarts ({solves[0]} solves, tol={opts['tol']:g}, sigma={sigma:.3g}): the lowest "
            "eigenvalues are too close together to separate, as with the spurious local modes "
            "of near-void cells (stiffness scale x**p with mass_scale x: use a low-density law "
            "such as torchfem.interpolation.pedersen, docs/modal.md); otherwise pass a looser "
            "tol (e.g. 1e-8), a larger maxiter, or a sigma nearer the wanted eigenvalues"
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
            f"eigenpairs not converged: relative residual {worst:.1e} (backend {solver.name}, "
            f"tol={opts['tol']:g}): pass tol=0 (machine precision) or a sigma nearer the wanted "
            "eigenvalues"
        )
    return lam, V, solver.name, sigma, solves[0], worst
