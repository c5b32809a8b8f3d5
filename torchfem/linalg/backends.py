"""Linear solver backends behind one interface.

``factorize(pattern, values, backend, **context)`` returns a :class:`Solver` whose ``solve(b)``
accepts (n,) or (n, k) tensors and may be called many times (forward and adjoint). Direct backends
factorize once; iterative ones keep their preconditioner. ``context`` carries optional structure
that some backends exploit (``near_nullspace`` rigid-body modes for AMG, a ``multigrid`` hierarchy
for structured grids); backends ignore what they do not use.
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from ..errors import ConvergenceError, TorchFEMError, UnderConstrainedError
from .pattern import SparsePattern

_BACKENDS: dict[str, Callable[..., Solver]] = {}


def register_backend(name: str, requires: str | Callable[[], object] | None = None):
    """Decorator: register ``factory(pattern, values, **context) -> Solver`` under ``name``.

    ``requires`` is what the backend needs at run time: a module name to import, or a callable
    that loads it (and raises if it cannot). The backend is available only if that succeeds
    (checked once per process); asking for an unavailable backend by name raises a
    :class:`~torchfem.TorchFEMError` that names the missing piece.
    """

    def wrap(factory):
        _BACKENDS[name] = factory
        if requires is not None:
            _REQUIRES[name] = requires
        _load_error.cache_clear()
        return factory

    return wrap


def available_backends() -> list[str]:
    """Backends that load on this machine (their libraries import and link)."""
    return [name for name in _BACKENDS if _load_error(name) is None]


def backend_names() -> list[str]:
    """Every registered backend name, whether or not its library loads here (cheap: loads
    nothing; for validating a name before :func:`available_backends` is needed)."""
    return list(_BACKENDS)


def _mkl_pardiso():
    from .pardiso import _mkl

    return _mkl()


_REQUIRES: dict[str, str | Callable[[], object]] = {}  # filled by register_backend
_INSTALL_HINT = {
    "pardiso": "pip install pypardiso (it brings MKL's libmkl_rt), or set PYPARDISO_MKL_RT to "
    "the path of libmkl_rt",
    "amg": "pip install pyamg",
    "cholmod": "apt-get install libsuitesparse-dev; pip install scikit-sparse==0.4.16",
}


@functools.cache
def _load_error(name: str) -> str | None:
    """Why backend ``name`` cannot run here (None when it loads), found by loading what it
    needs once per process."""
    need = _REQUIRES.get(name)
    if need is None:
        return None
    try:
        importlib.import_module(need) if isinstance(need, str) else need()
    except Exception as exc:  # ImportError, OSError from ctypes, a missing symbol …
        what = f"the module {need!r}" if isinstance(need, str) else "its library"
        hint = _INSTALL_HINT.get(name, "")
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return f"{what} does not load ({reason}){': ' + hint if hint else ''}"
    return None


@dataclass(frozen=True)
class SolverDiagnostics:
    """How a linear solve went.

    Attributes
    ----------
    backend : the backend that ran (``"pardiso"``, ``"splu"``, ``"multigrid"`` …).
    requested : what the caller asked for (``"auto"`` or a backend name).
    iterations : CG iterations of an iterative backend (all load cases iterate together);
        None for direct solves.
    residual : the final true relative residual ‖b − K x‖ / ‖b‖, the largest over the load
        cases, measured by iterative backends; None for direct solves (backward stable, not
        measured).
    matrix_free : the grid multigrid path that assembles no matrix
        (:meth:`torchfem.Elasticity.solve` on a Grid with one material).
    """

    backend: str
    requested: str
    iterations: int | None = None
    residual: float | None = None
    matrix_free: bool = False


@dataclass
class Solver:
    """A prepared solver for one matrix. ``info`` collects statistics (iterations, residuals).

    ``iterative`` solvers take a start ``x0`` (``apply(b, x0=x0)``): a design loop passes the
    previous displacements, which differ little from the new ones. Direct solvers ignore it.
    """

    apply: Callable[..., torch.Tensor]
    name: str
    info: dict = field(default_factory=dict)
    iterative: bool = False
    requested: str = ""

    def diagnostics(self) -> SolverDiagnostics:
        """The :class:`SolverDiagnostics` of the last :meth:`solve`."""
        its, res = self.info.get("iterations"), self.info.get("residual")
        return SolverDiagnostics(
            self.name,
            self.requested or self.name,
            None if its is None else int(its),
            None if res is None else float(res),
        )

    def solve(self, b: torch.Tensor, x0: torch.Tensor | None = None) -> torch.Tensor:
        """x = A⁻¹ b for (n,) or (n, k) ``b``; ``x0`` (same shape) starts an iterative solver."""
        if x0 is not None and self.iterative:
            if x0.shape != b.shape:
                raise TorchFEMError(f"x0 has shape {tuple(x0.shape)}, b has {tuple(b.shape)}")
            x = self.apply(b, x0=x0.to(b))
        else:
            x = self.apply(b)
        if not torch.isfinite(x).all():
            raise UnderConstrainedError(
                f"{self.name} solve produced non-finite values: the stiffness matrix is singular "
                "(free rigid-body modes, or cells with zero stiffness)"
            )
        return x


# Thresholds measured by benchmarks/bench_core.py on the 2-core reference machine; the tables
# and the reasoning are in docs/performance.md.
MULTIGRID_MIN_DOFS_3D = 20_000  # structured 3D grids: matrix-free multigrid beats PARDISO above
AMG_MIN_DOFS_3D = 300_000  # unstructured 3D: AMG-CG beats PARDISO's fill-in above


def default_backend(n: int, *, dim: int, device, structured: bool = False) -> str:
    """The backend ``"auto"`` picks for ``n`` unknowns.

    Parameters
    ----------
    n : number of unknowns (free dofs).
    dim : spatial dimension (2 or 3).
    device : where the matrix lives; off the CPU only the torch backends run.
    structured : whether a geometric multigrid hierarchy is available (a :class:`Grid`).
    """
    if torch.device(device).type != "cpu":
        return "multigrid" if structured else "pcg"
    if structured and dim == 3 and n >= MULTIGRID_MIN_DOFS_3D:
        return "multigrid"
    if dim == 3 and n >= AMG_MIN_DOFS_3D and _load_error("amg") is None:
        return "amg"
    return "pardiso" if _load_error("pardiso") is None else "splu"


def choose_backend(pattern: SparsePattern, values: torch.Tensor, **context) -> str:
    """The default backend for an assembled matrix: :func:`default_backend` with the pattern's
    size, the values' device, ``context["dim"]`` and whether ``context`` carries a multigrid
    hierarchy (see docs/performance.md for the timings behind the thresholds)."""
    structured = context.get("multigrid") is not None and "multigrid" in _BACKENDS
    return default_backend(
        pattern.n, dim=context.get("dim", 2), device=values.device, structured=structured
    )


def factorize(pattern: SparsePattern, values: torch.Tensor, backend: str = "auto", **context):
    """Prepare a solver for the matrix (pattern, values). ``backend`` is a name from
    :func:`available_backends` or ``"auto"``."""
    if not torch.isfinite(values).all():
        raise TorchFEMError("stiffness matrix has NaN or inf entries: check the design parameters")
    name = choose_backend(pattern, values, **context) if backend == "auto" else backend
    check_backend(name)
    solver = _BACKENDS[name](pattern, values.detach(), **context)
    solver.requested = backend
    return solver


def check_backend(name: str) -> None:
    """Raise :class:`~torchfem.TorchFEMError` unless ``name`` is a registered backend that loads
    here; the message names what is missing and how to install it."""
    if name not in _BACKENDS:
        raise TorchFEMError(
            f"unknown solver backend {name!r}; choose 'auto' or one of {available_backends()}"
        )
    error = _load_error(name)
    if error is not None:
        raise TorchFEMError(f"solver backend {name!r} is not available: {error}")


def _to_numpy(b: torch.Tensor) -> np.ndarray:
    return b.detach().cpu().double().numpy()


def _from_numpy(x: np.ndarray, like: torch.Tensor) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(x)).to(dtype=like.dtype, device=like.device)


# ---------------------------------------------------------------------------- direct backends
@register_backend("pardiso", requires=_mkl_pardiso)
def _pardiso(pattern, values, **context):
    """Intel MKL PARDISO, symmetric positive definite mode on the upper triangle. The symbolic
    analysis (fill-reducing ordering) is kept per pattern and reused by the next factorization
    once this solver is released (:func:`torchfem.linalg.pardiso.pooled`): a design loop pays
    it once."""
    from .pardiso import pooled

    # factorize() has checked the values for NaN/inf (6.5M entries at 640x320: 3-5 ms a check)
    lease = pooled(pattern, values, check=False)
    return Solver(lease.solve, "pardiso")  # the bound method keeps the lease


@register_backend("splu")
def _splu(pattern, values, **context):
    """SciPy's SuperLU, always available; slower than PARDISO on large systems."""
    from scipy.sparse.linalg import splu

    try:
        lu = splu(pattern.scipy(values).tocsc(), permc_spec="MMD_AT_PLUS_A")
    except RuntimeError as exc:
        raise UnderConstrainedError(
            f"SuperLU factorization failed ({exc}): singular matrix"
        ) from None
    return Solver(lambda b: _from_numpy(lu.solve(_to_numpy(b)), b), "splu")


@register_backend("cholmod", requires="sksparse.cholmod")
def _cholmod(pattern, values, **context):
    """CHOLMOD supernodal Cholesky through scikit-sparse (needs libsuitesparse)."""
    from sksparse.cholmod import CholmodNotPositiveDefiniteError, cholesky

    try:
        f = cholesky(pattern.scipy(values).tocsc())
    except CholmodNotPositiveDefiniteError as exc:
        raise UnderConstrainedError(f"CHOLMOD: matrix not positive definite ({exc})") from None
    return Solver(lambda b: _from_numpy(f(_to_numpy(b)), b), "cholmod")


# ---------------------------------------------------------------------------- iterative
def pcg(
    matvec,
    b,
    precond,
    *,
    rtol=1e-10,
    max_iter=None,
    x0=None,
    name="pcg",
    info=None,
    flexible=False,
):
    """Preconditioned conjugate gradients on torch tensors, batched over right-hand sides.

    ``b`` is (n,) or (n, k); columns iterate together with their own step sizes. Stops when every
    column's recursive residual is below ``rtol`` · ‖b‖, then checks the *true* residual
    ‖b − A x‖ and raises :class:`ConvergenceError` if it is above 10 · rtol · ‖b‖ (a recursive
    residual can drift below tolerance while the true one does not).

    ``flexible``: the Polak–Ribière step β = rₖ₊₁ᵀ(zₖ₊₁ − zₖ) / rₖᵀzₖ (Notay 2000, "Flexible
    conjugate gradients"), equal to the usual one for a fixed SPD preconditioner but robust when
    the preconditioner varies slightly between calls, as a float32 multigrid cycle on a
    high-contrast (E_min = 1e-9) operator does.
    """
    vec = b.dim() == 1
    B = b[:, None] if vec else b
    n = B.shape[0]
    max_iter = max_iter or max(100, 10 * int(n**0.5))
    bnorm = torch.linalg.vector_norm(B, dim=0)
    bnorm = torch.where(bnorm > 0, bnorm, torch.ones_like(bnorm))
    X = torch.zeros_like(B) if x0 is None else (x0[:, None] if vec else x0).clone()
    R = B - matvec(X) if x0 is not None else B.clone()
    Z = precond(R)
    P = Z.clone()
    rz = (R * Z).sum(0)
    it = 0
    rel = torch.linalg.vector_norm(R, dim=0) / bnorm
    restarts = 0
    while it < max_iter and (rel > rtol).any():
        AP = matvec(P)
        pAp = (P * AP).sum(0)
        live = rel > rtol  # converged columns (e.g. a zero right-hand side) stay frozen
        if (live & (pAp <= 0)).any():
            raise UnderConstrainedError(
                f"{name}: matrix is not positive definite (pᵀAp ≤ 0 at iteration {it}); "
                "the structure may be under-constrained"
            )
        alpha = torch.where(live, rz / torch.where(live, pAp, 1.0), 0.0)
        X = X + alpha * P
        R = R - alpha * AP
        Z_old = Z if flexible else None
        Z = precond(R)
        rz_new = (R * Z).sum(0)
        num = (R * (Z - Z_old)).sum(0) if flexible else rz_new
        P = Z + torch.where(live, num / torch.where(live, rz, 1.0), 0.0) * P
        rz = rz_new
        it += 1
        rel = torch.linalg.vector_norm(R, dim=0) / bnorm
        if not (rel > rtol).any() and restarts < 3:
            # residual replacement: on high-contrast operators the recursive residual drifts
            # from the true one; when it claims convergence but the true one is not there,
            # restart CG from the true residual (at most three times)
            R_true = B - matvec(X)
            true = torch.linalg.vector_norm(R_true, dim=0) / bnorm
            if (true > 10 * rtol).any() and torch.isfinite(true).all():
                restarts += 1
                R, rel = R_true, true
                Z = precond(R)
                P = Z.clone()
                rz = (R * Z).sum(0)
    true = torch.linalg.vector_norm(B - matvec(X), dim=0) / bnorm
    if info is not None:
        info.update(iterations=it, residual=float(true.max()), restarts=restarts)
    if not torch.isfinite(true).all() or (true > 10 * rtol).any():
        raise ConvergenceError(
            f"{name} did not converge: true relative residual {float(true.max()):.2e} after {it} "
            f"iterations (tolerance {rtol:.0e}); raise max_iter or use a direct backend"
        )
    return X[:, 0] if vec else X


@register_backend("pcg")
def _pcg(pattern, values, *, rtol=1e-10, max_iter=None, **context):
    """Jacobi-preconditioned CG with torch sparse CSR products; runs on CPU and CUDA."""
    A = pattern.torch(values)
    inv_diag = 1.0 / pattern.diagonal(values)
    if (inv_diag <= 0).any() or not torch.isfinite(inv_diag).all():
        raise UnderConstrainedError("matrix has non-positive diagonal entries")
    info: dict = {}

    def apply(b, x0=None):
        return pcg(
            lambda x: A @ x,
            b,
            lambda r: inv_diag[:, None] * r,
            rtol=rtol,
            max_iter=max_iter,
            x0=x0,
            name="pcg",
            info=info,
        )

    return Solver(apply, "pcg", info, iterative=True)


@register_backend("amg", requires="pyamg")
def _amg(pattern, values, *, rtol=1e-10, max_iter=None, near_nullspace=None, **context):
    """CG preconditioned by pyamg smoothed aggregation (rigid-body modes as near-nullspace)."""
    import pyamg

    A = pattern.scipy(values)
    B = None if near_nullspace is None else _to_numpy(near_nullspace)
    ml = pyamg.smoothed_aggregation_solver(
        A, B=B, strength=("symmetric", {"theta": 0.0}), max_coarse=2000
    )
    M = ml.aspreconditioner(cycle="V")
    info: dict = {"levels": len(ml.levels)}

    def matvec(x):
        return torch.from_numpy(A @ x.numpy())

    def precond(r):
        r_np = r.numpy()
        return torch.from_numpy(np.stack([M @ r_np[:, j] for j in range(r_np.shape[1])], 1))

    def apply(b, x0=None):
        x = pcg(
            matvec,
            b.detach().cpu().double(),
            precond,
            rtol=rtol,
            max_iter=max_iter,
            x0=None if x0 is None else x0.detach().cpu().double(),
            name="amg",
            info=info,
        )
        return x.to(b)

    return Solver(apply, "amg", info, iterative=True)
