"""Modal analysis: natural frequencies and mode shapes of an elastic model, differentiable in the
design parameters.

:class:`Modal` wraps an :class:`~torchfem.Elasticity` model and reuses its mesh, material, fixed
dofs and assembly pattern (the consistent mass matrix has the stiffness matrix's sparsity). The
generalized eigenproblem K v = ω² M v is solved by :func:`torchfem.linalg.eigsh`
(shift-invert below zero, so unconstrained structures work: their rigid-body modes are counted
from the boundary conditions and skipped).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import torch

from . import quantities
from .assembly import Assembler
from .elasticity import Elasticity
from .errors import TorchFEMError, UnderConstrainedError
from .linalg.eigen import (
    CLUSTER_RTOL,
    ClusterCutWarning,
    Eigenpairs,
    _eigsh,
    _options,
    apply_cut_policy,
    check_cut_policy,
    cluster_means,
)
from .linalg.shift_invert import ARPACK_MAXITER
from .materials import Isotropic
from .mesh import Grid

#: Cells whose stiffness-to-mass ratio (scale / mass_scale) is below this fraction of the
#: largest count as soft for :class:`LocalModeWarning`: a law linear at low density keeps the
#: void's ratio at μ^(p−1) (0.0625 for Pedersen's law with μ = 0.25, p = 3), SIMP's x^(p−1)
#: falls to 1e-6 at x = 1e-3.
SOFT_RATIO = 0.1


class LocalModeWarning(UserWarning):
    """A returned mode vibrates mostly in soft (near-void) cells: a spurious local mode of a
    density design rather than a mode of the structure (see :meth:`Modal.modes`)."""


@dataclass(frozen=True)
class Modes:
    """Natural modes of a structure, lowest first (rigid-body modes excluded unless asked for).

    Attributes
    ----------
    eigenvalues : (k,) ω² in (rad/s)² (for stiffness in N/m and mass in kg, or any consistent
        units: ``E`` in Pa, lengths in m, ``density`` in kg/m³).
    frequencies : (k,) natural frequencies √λ / 2π in Hz.
    shapes : (k, n_nodes, dim) mode shapes, mass-normalized (φᵀ M φ = 1), zero on fixed dofs.
    clusters : index tuples of repeated eigenvalues (e.g. the y and z bending pair of a square
        beam). Members of a cluster are not individually differentiable; use symmetric functions
        such as :meth:`cluster_means` or their sum.
    n_rigid : number of rigid-body modes the boundary conditions leave free (6 for a free solid,
        3 for a free 2D body); skipped unless ``skip_rigid=False``.
    rigid_eigenvalues : (n_rigid,) their computed eigenvalues (round-off level) when skipped.
    cut : indices of the modes in a repeated cluster that continues beyond the k asked for
        (left out with ``cut_cluster="drop"``); () when every cluster is whole.
    eigenpairs : the :class:`~torchfem.linalg.Eigenpairs` on the free dofs, rigid-body modes
        included, with the eigen-solver's backend, shift, solves and residual.
    """

    eigenvalues: torch.Tensor
    frequencies: torch.Tensor
    shapes: torch.Tensor
    clusters: tuple[tuple[int, ...], ...]
    n_rigid: int
    rigid_eigenvalues: torch.Tensor
    cut: tuple[int, ...] = ()
    eigenpairs: Eigenpairs | None = None

    def cluster_means(self, values: torch.Tensor | None = None) -> torch.Tensor:
        """``values`` (k,) (default: the eigenvalues; e.g. ``modes.frequencies``) with each
        repeated cluster replaced by its mean: differentiable everywhere."""
        return cluster_means(self.eigenvalues if values is None else values, self.clusters)


class Modal:
    """Free vibration of a linear elastic model.

    Parameters
    ----------
    model : the :class:`~torchfem.Elasticity` model whose mesh, material (its ``density``),
        thickness and fixed dofs define the structure. Loads are ignored. Dofs fixed later on the
        model are picked up at the next :meth:`modes` call.

    Examples
    --------
    >>> from torchfem import Elasticity, Grid, Isotropic, Modal
    >>> beam = Elasticity(Grid((20, 2, 2), cell_size=0.5), Isotropic(E=1000.0, nu=0.3))
    >>> modes = Modal(beam).modes(4)       # free-free: 6 rigid-body modes skipped
    >>> modes.n_rigid, modes.clusters      # bending in y and z: two repeated pairs
    (6, ((0, 1), (2, 3)))
    """

    def __init__(self, model: Elasticity):
        if not isinstance(model, Elasticity):
            raise TorchFEMError(f"Modal needs an Elasticity model, got {type(model).__name__}")
        self.model = model
        self._state: tuple | None = None

    @property
    def mesh(self):
        return self.model.mesh

    @property
    def dim(self) -> int:
        return self.model.dim

    # ------------------------------------------------------------------ constraints
    @property
    def assembler(self) -> Assembler:
        """The model's assembler (free dofs); for an under-constrained model, whose own
        assembler refuses to exist, one on the same free dofs."""
        return self._constraints()[0]

    @property
    def n_rigid(self) -> int:
        """Rigid-body modes left free by the fixed dofs, summed over the mesh's parts."""
        return self._constraints()[1]

    def _constraints(self) -> tuple[Assembler, int]:
        fixed = self.model.fixed
        if self._state is None or not torch.equal(self._state[0], fixed):
            try:  # the model's assembler exists only once its constraint check passes
                asm, n_rigid = self.model.assembler, 0
            except UnderConstrainedError:
                asm = Assembler(self.mesh.cell_dofs, ~fixed)
                n_rigid = free_rigid_modes(self.model)
            self._state = (fixed.clone(), asm, n_rigid)
        return self._state[1], self._state[2]

    # ------------------------------------------------------------------ mass
    @cached_property
    def _reference_mass(self) -> torch.Tensor:
        """Unit-density mass matrix shared by every cell of a Grid, (1, kd, kd)."""
        return self.mesh.element.mass(self.mesh.reference_cell(), 1.0, self._scalar_thickness())

    def _scalar_thickness(self):
        t = self.model.thickness
        return t if not (isinstance(t, torch.Tensor) and t.dim() > 0) else 1.0

    def element_mass(self, mass_scale=None, *, nodes=None, density=None) -> torch.Tensor:
        """Consistent element mass matrices ∫ ρ Nᵀ N dV, (n_cells, kd, kd).

        ``density`` (scalar or (n_cells,), mass per volume) replaces the material's;
        ``mass_scale`` (n_cells,) multiplies each cell's matrix (e.g. the design density of a
        topology optimization); ``nodes`` (n_nodes, dim) replaces the coordinates. Each may
        carry gradients.
        """
        mesh = self.mesh
        rho = self._per_cell(
            self.model.material.density if density is None else density, "density", strict=True
        )
        factor = rho
        if mass_scale is not None:
            factor = factor * self._per_cell(mass_scale, "mass_scale", strict=False)
        t = self.model.thickness
        if isinstance(t, torch.Tensor) and t.dim() > 0:
            factor = factor * t.to(mesh.dtype).reshape(-1)
        if isinstance(mesh, Grid) and nodes is None:
            Me = self._reference_mass.expand(mesh.n_cells, -1, -1)
        else:
            Me = mesh.element.mass(mesh.cell_coords(nodes), 1.0, self._scalar_thickness())
        return Me * factor.expand(mesh.n_cells)[:, None, None]

    def _per_cell(self, value, name: str, strict: bool) -> torch.Tensor:
        mesh = self.mesh
        v = torch.as_tensor(value, dtype=mesh.dtype, device=mesh.device).reshape(-1)
        if v.shape not in ((1,), (mesh.n_cells,)):
            raise TorchFEMError(
                f"{name} must be a scalar or have shape ({mesh.n_cells},), got {tuple(v.shape)}"
            )
        if not torch.isfinite(v).all():
            raise TorchFEMError(f"{name} contains NaN or inf")
        if (v <= 0).any() if strict else (v < 0).any():
            bound = "positive" if strict else "non-negative"
            raise TorchFEMError(f"{name} must be {bound}, got min {float(v.min()):.3g}")
        return v

    # ------------------------------------------------------------------ eigen-solve
    def modes(
        self,
        k: int,
        scale=None,
        mass_scale=None,
        *,
        C=None,
        nodes=None,
        density=None,
        skip_rigid: bool = True,
        sigma: float | None = None,
        backend: str | None = None,
        tol: float = 0.0,
        maxiter: int = ARPACK_MAXITER,
        cluster_rtol: float = CLUSTER_RTOL,
        cut_cluster: str = "warn",
    ) -> Modes:
        """The ``k`` lowest natural modes.

        Parameters
        ----------
        k : number of modes (not counting skipped rigid-body modes).
        scale : (n_cells,) stiffness multipliers, as in :meth:`Elasticity.element_stiffness`.
            For densities x with void regions use a law that is linear at low density,
            ``torchfem.interpolation.pedersen(x)`` with ``mass_scale=x.clamp_min(1e-3)``: a
            law whose stiffness falls faster than the mass (``x**p``, ``simp(x)``) gives
            spurious local modes in the void (see docs/modal.md).
        mass_scale : (n_cells,) mass multipliers (non-negative; every free dof needs mass).
        C : (n_cells, nv, nv) material tensors replacing the model's.
        nodes : (n_nodes, dim) node coordinates replacing the mesh's (shape derivatives).
        density : scalar or (n_cells,) mass density replacing the material's.
        skip_rigid : drop the rigid-body modes the boundary conditions leave free.
        sigma, backend, tol, maxiter : passed to :func:`torchfem.linalg.eigsh` (shift,
            factorization backend (default: the model's), ARPACK's tolerance and restarts).
        cluster_rtol : relative gap below which eigenvalues form a repeated cluster.
        cut_cluster : ``"warn"``, ``"drop"`` or ``"raise"`` when mode k−1's cluster continues
            beyond k (see :func:`torchfem.linalg.eigsh`); ``"drop"`` returns whole clusters
            only, so fewer than k modes.

        Returns
        -------
        Modes
            Eigenvalues, frequencies (Hz), mass-normalized shapes and repeated clusters, all
            differentiable in ``scale``, ``mass_scale``, ``C``, ``nodes`` and ``density``
            (symmetric functions only across a cluster).
        """
        if not isinstance(k, int | np.integer) or isinstance(k, bool) or k < 1:
            raise TorchFEMError(f"k must be a positive integer, got {k!r}")
        check_cut_policy(cut_cluster)
        asm, n_rigid = self._constraints()
        skip = n_rigid if skip_rigid else 0
        total = _mode_total(k, skip, asm.n_free)
        Kv = asm.values(self.model.element_stiffness(scale, C=C, nodes=nodes))
        Me = self.element_mass(mass_scale, nodes=nodes, density=density)
        Mv = asm.values(Me)
        backend = backend or self.model.backend
        pairs = self._eigenpairs(asm, Kv, Mv, total, sigma, backend, tol, maxiter, cluster_rtol)
        what = f"mode {k - 1} belongs to a repeated cluster that continues beyond the {k}"
        pairs = apply_cut_policy(pairs, cut_cluster, what, "ask for more modes")
        modes = self._modes(pairs, asm, skip, n_rigid)
        if scale is not None or mass_scale is not None:
            self._warn_local_modes(modes, Me, scale, mass_scale)
        return modes

    def _eigenpairs(
        self, asm: Assembler, Kv, Mv, total: int, sigma, backend, tol, maxiter, cluster_rtol
    ) -> Eigenpairs:
        """The ``total`` lowest eigenpairs of the reduced K, M values, with the rigid-body modes
        as the near-nullspace for AMG and the node-block mass when the free dofs allow it."""
        opts = _options(
            asm.pattern,
            Kv,
            Mv,
            total,
            sigma,
            backend,
            tol,
            maxiter,
            cluster_rtol,
            self._mass_block(asm),
        )
        context = {
            "dim": self.dim,
            "near_nullspace": asm.reduce(quantities.rigid_body_modes(self.mesh.nodes).T).T,
        }
        return _eigsh(asm.pattern, Kv, Mv, total, opts, context)

    def _warn_local_modes(self, modes: Modes, Me, scale, mass_scale) -> None:
        """:class:`LocalModeWarning` for modes whose kinetic energy sits mostly in soft cells
        (stiffness-to-mass ratio scale / mass_scale below :data:`SOFT_RATIO` of the largest):
        local vibrations of near-void material, not modes of the structure."""
        if len(modes.eigenvalues) == 0:
            return
        n = self.mesh.n_cells
        s = torch.ones(n, dtype=self.mesh.dtype) if scale is None else scale.detach().reshape(-1)
        m = torch.ones(n, dtype=s.dtype) if mass_scale is None else mass_scale.detach()
        m = torch.as_tensor(m, dtype=s.dtype, device=s.device).expand(n)
        ratio = torch.where(m > 0, s.to(m) / m.clamp_min(1e-300), torch.inf)
        soft = ratio < SOFT_RATIO * ratio[torch.isfinite(ratio)].max()
        if not soft.any():
            return
        phi = modes.shapes.detach().reshape(len(modes.eigenvalues), -1)[:, self.mesh.cell_dofs]
        kinetic = torch.einsum("kci,cij,kcj->kc", phi, Me.detach(), phi)  # (modes, cells)
        share = kinetic[:, soft].sum(1) / kinetic.sum(1)
        local = torch.nonzero(share > 0.5).reshape(-1).tolist()
        if local:
            warnings.warn(
                f"mode(s) {local} carry more than half their kinetic energy (at least "
                f"{float(share[local].min()):.0%}) in cells whose stiffness-to-mass ratio "
                f"scale/mass_scale is below {SOFT_RATIO:g} of the largest: local vibrations of "
                "near-void material, not modes of the structure; interpolate the stiffness "
                "with a law linear at low density, torchfem.interpolation.pedersen(x) "
                "(mu >= 0.25), with mass_scale=x.clamp_min(1e-3) (docs/modal.md)",
                LocalModeWarning,
                stacklevel=3,
            )

    def _mass_block(self, asm: Assembler) -> int:
        """``dim`` when the free dofs are whole nodes (every node fixed in all or none of its
        axes), so that the reduced consistent mass is M₁ ⊗ I_dim (see ``eigsh(mass_block=)``);
        else 1."""
        per_node = self.model.fixed.reshape(-1, self.dim)
        whole = bool((per_node.all(1) | ~per_node.any(1)).all())
        return self.dim if whole and asm.n_free % self.dim == 0 else 1

    def _modes(self, pairs: Eigenpairs, asm: Assembler, skip: int, n_rigid: int) -> Modes:
        """:class:`Modes` from the eigenpairs on the free dofs, the first ``skip`` (rigid-body
        modes) set apart."""
        lam, V = pairs.eigenvalues, pairs.eigenvectors
        n = len(lam) - skip  # fewer than k when cut_cluster="drop" left a cluster out
        eigenvalues = lam[skip:]
        shapes = asm.expand(V[:, skip:].T.contiguous()).reshape(n, self.mesh.n_nodes, self.dim)
        clusters = tuple(tuple(i - skip for i in c) for c in pairs.clusters if min(c) >= skip)
        frequencies = torch.sqrt(eigenvalues.clamp_min(0)) / (2 * math.pi)
        cut = tuple(i - skip for i in pairs.cut if i >= skip)
        return Modes(eigenvalues, frequencies, shapes, clusters, n_rigid, lam[:skip], cut, pairs)


def _mode_total(k: int, skip: int, n_free: int) -> int:
    """The number of eigenpairs to compute, ``k`` plus the ``skip`` rigid-body modes; raises
    TorchFEMError unless it is below ``n_free`` (the eigen-solvers need fewer than n)."""
    total = int(k) + skip
    if total >= n_free:
        raise TorchFEMError(
            f"asked for {k} modes (+{skip} rigid) but the model has only {n_free} free "
            f"dofs; k must be below {n_free - skip}"
        )
    return total


def free_rigid_modes(model: Elasticity) -> int:
    """Number of rigid-body modes that ``model``'s fixed dofs leave free, over all connected
    parts of the mesh (0 for a properly supported structure)."""
    mesh, dim = model.mesh, model.dim
    total = 0
    for nodes in quantities.connected_node_sets(mesh):
        R = quantities.rigid_body_modes(mesh.nodes[nodes])
        dofs = nodes[:, None] * dim + torch.arange(dim, device=nodes.device)
        Rf = R[model.fixed[dofs.reshape(-1)]]
        if len(Rf) == 0:
            total += R.shape[1]
            continue
        s = torch.linalg.svdvals(Rf)
        total += R.shape[1] - int((s > 1e-9 * max(1.0, float(s.max()))).sum())
    return total


# ---------------------------------------------------------------------------- closed forms
def beam_beta_l(n: int, support: str = "clamped-free") -> float:
    """n-th root βL (n ≥ 1) of the Euler–Bernoulli frequency equation: cos βL cosh βL = −1 for
    a clamped-free beam (1.8751, 4.6941, 7.8548, …), = 1 for free-free (4.7300, 7.8532, …,
    elastic modes only)."""
    if support == "clamped-free":
        sign, centre = 1.0, (n - 0.5) * math.pi
    elif support == "free-free":
        sign, centre = -1.0, (n + 0.5) * math.pi
    else:
        raise TorchFEMError(f"support must be 'clamped-free' or 'free-free', got {support!r}")
    if n < 1:
        raise TorchFEMError(f"mode number n must be >= 1, got {n}")

    def g(x):  # cos x cosh x ± 1, divided by cosh x so that it does not overflow
        return math.cos(x) + sign / math.cosh(x)

    lo, hi = centre - 0.7, centre + 0.7  # one sign change of g in this bracket for every n
    for _ in range(200):  # bisection to round-off
        mid = 0.5 * (lo + hi)
        if (g(lo) > 0) == (g(mid) > 0):
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def beam_bending_frequency(n, L, E, I, rho, A, support="clamped-free") -> float:
    """Euler–Bernoulli bending frequency f_n = (β_n L)² / (2π L²) √(EI / ρA) in Hz."""
    return beam_beta_l(n, support) ** 2 / (2 * math.pi * L**2) * math.sqrt(E * I / (rho * A))


def square_torsion_constant(a: float) -> float:
    """Saint-Venant torsion constant of an a × a square, J = β a⁴ with β = 0.14058 from the
    series β = ⅓ (1 − 192/π⁵ Σ_{n odd} tanh(nπ/2) / n⁵) (Timoshenko & Goodier, §109)."""
    s = sum(math.tanh(n * math.pi / 2) / n**5 for n in range(1, 40, 2))
    return (1 - 192 / math.pi**5 * s) / 3 * a**4


def clamped_free_rod_frequency(n: int, L: float, stiffness: float, inertia: float) -> float:
    """f_n = (2n − 1) / (4L) √(stiffness / inertia) for a clamped-free rod: axial with
    stiffness E and inertia ρ, torsion with GJ and ρ I_p."""
    return (2 * n - 1) / (4 * L) * math.sqrt(stiffness / inertia)


def classify_beam_mode(mesh, shape: torch.Tensor, axis: int = 0) -> str:
    """The dominant kind of a beam mode shape along ``axis``: ``"axial"``, ``"torsion"`` or
    ``"bending"``, from the rigid motion of each cross-section (mean axial and transverse
    displacement, twist × radius of gyration, summed over the sections)."""
    x = mesh.nodes
    sec = torch.unique(torch.round(x[:, axis] / mesh._tol()).long(), return_inverse=True)[1]
    n_sec = int(sec.max()) + 1
    count = torch.zeros(n_sec, dtype=x.dtype).index_add_(0, sec, torch.ones_like(x[:, 0]))

    def section_mean(v):
        return (
            torch.zeros(n_sec, *v.shape[1:], dtype=v.dtype).index_add_(0, sec, v)
            / count[(slice(None),) + (None,) * (v.dim() - 1)]
        )

    u = shape.detach()
    others = [a for a in range(mesh.dim) if a != axis]
    r = x[:, others] - section_mean(x[:, others])[sec]  # position in the section
    ubar = section_mean(u)
    twist_num = section_mean(r[:, 0] * u[:, others[1]] - r[:, 1] * u[:, others[0]])
    r2 = section_mean((r * r).sum(1))
    theta = twist_num / r2
    axial = float((ubar[:, axis] ** 2).sum())
    bending = float((ubar[:, others] ** 2).sum())
    torsion = float((theta**2 * r2).sum())
    kinds = {"axial": axial, "bending": bending, "torsion": torsion}
    return max(kinds, key=kinds.get)


def verification_frequencies(shape=(40, 4, 4), n_modes: int = 6, backend: str = "auto") -> dict:
    """Natural frequencies of the verification cantilever: L = 10 along x, 1 × 1 section,
    E = 1000, ν = 0.3, ρ = 1, clamped at x = 0, free at x = L, consistent mass, H8.

    Each computed mode is identified by its shape and compared with the closed form of its kind:
    Euler–Bernoulli for bending (the square section gives y/z pairs), Saint-Venant torsion
    f = (1/4L) √(GJ/ρI_p) with J = 0.1406 a⁴, and the axial rod f = (1/4L) √(E/ρ) (higher
    orders (2n − 1)/4L). Returns ``{"frequency_i": {value, reference, rel_error, mode, ...}}``
    with frequencies in Hz.
    """
    L, a, E, nu, rho = 10.0, 1.0, 1000.0, 0.3, 1.0
    nx, ny, nz = shape
    grid = Grid(shape, cell_size=(L / nx, a / ny, a / nz))
    f64 = torch.float64  # float64 parameters whatever torch's default dtype is (the CLI's)
    material = Isotropic(E=torch.tensor(E, dtype=f64), nu=torch.tensor(nu, dtype=f64), density=rho)
    model = Elasticity(grid, material, backend=backend)
    model.fix(where=lambda x: x[:, 0] < 1e-9)
    with warnings.catch_warnings():  # a cut pair at n_modes is fine for a report
        warnings.simplefilter("ignore", ClusterCutWarning)
        modes = Modal(model).modes(n_modes)
    A, I, Ip = a * a, a**4 / 12, a**4 / 6
    G = E / (2 * (1 + nu))
    J = square_torsion_constant(a)
    seen = {"bending": 0, "torsion": 0, "axial": 0}
    mesh_name = "x".join(map(str, shape)) + " H8"
    out = {}
    for i in range(n_modes):
        kind = classify_beam_mode(grid, modes.shapes[i])
        seen[kind] += 1
        if kind == "bending":
            order = (seen[kind] + 1) // 2  # square section: each order appears in y and z
            ref = beam_bending_frequency(order, L, E, I, rho, A)
            model_name = f"Euler-Bernoulli, beta L = {beam_beta_l(order):.4f}"
        elif kind == "torsion":
            order = seen[kind]
            ref = clamped_free_rod_frequency(order, L, G * J, rho * Ip)
            model_name = "Saint-Venant torsion, J = 0.1406 a^4"
        else:
            order = seen[kind]
            ref = clamped_free_rod_frequency(order, L, E, rho)
            model_name = "axial rod"
        value = float(modes.frequencies[i])
        out[f"frequency_{i + 1}"] = {
            "value": value,
            "reference": ref,
            "rel_error": abs(value - ref) / ref,
            "unit": "Hz",
            "mode": f"{kind} {order}",
            "reference_model": model_name,
            "mesh": mesh_name,
        }
    return out
