"""A posteriori error estimate in the energy norm from a recovered stress field.

Zienkiewicz and Zhu's estimator (IJNME 24, 1987, 337-357), as Xie et al. use it for their
quadratic tetrahedra (paper 004, §8): the finite-element stress σ_h = D B u jumps between
cells; a continuous stress σ* = N σ̄* interpolated from nodal values (the *recovered* stress)
is closer to the exact one, and the difference e_σ = σ* − σ_h measures the error,

    ‖e‖² = Σ_e ∫_e e_σᵀ D⁻¹ e_σ dΩ,        ‖u‖² = Σ_e ∫_e σ_hᵀ D⁻¹ σ_h dΩ = uᵀ K u,

the percentage error being η = ‖e‖ / ‖u‖ (the paper's eq. 30). The paper recovers σ̄* by the
global L2 projection of σ_h onto the shape functions (its eq. 29),

    (∫ Nᵀ N dΩ) σ̄* = ∫ Nᵀ D B u dΩ,

one scalar consistent-mass system for all stress components and load cases. The superconvergent
patch recovery (:func:`torchfem.recovery.patch_recovery`, ZZ 1992) and nodal averaging are the
alternatives of :func:`recovered_stress`.

Examples
--------
>>> import torch
>>> from torchfem import Elasticity, Grid, energy_error
>>> model = Elasticity(Grid((8, 2))).fix(box=([0, 0], [0, 2]))         # a clamped cantilever
>>> sol = model.add_force(box=([8, 0], [8, 0]), force=[0, -1]).solve()
>>> est = energy_error(sol)
>>> est.cell_eta.shape                                  # (n_cases, n_cells)
torch.Size([1, 16])
>>> round(float(est.eta[0]), 3), round(float(est.eta_zz[0]), 3)
(0.301, 0.288)
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch

from .assembly import Assembler
from .errors import TorchFEMError
from .linalg import SparsePattern, pcg, solve
from .linalg.autograd import once_differentiable

if TYPE_CHECKING:
    from .mesh import Mesh
    from .solution import Solution

__all__ = ["ErrorEstimate", "energy_error", "recovered_stress"]

#: the recoveries :func:`recovered_stress` offers
METHODS = ("projection", "patch", "average", "extrapolate")
#: relative residual of the projection's conjugate gradients (``backend="auto"``)
PROJECTION_RTOL = 1e-12


@dataclass(frozen=True)
class ErrorEstimate:
    """The energy-norm error estimate of a solution, per cell and overall, per load case.

    The norms are square roots of energies (√(force · length) in the model's units; 2D meshes
    include their thickness). Every error already carries the ``correction`` factor.

    Attributes
    ----------
    cell_error_norm : (n_cases, n_cells) ‖e‖_e = [∫_e e_σᵀ D⁻¹ e_σ dΩ]^½ times ``correction``,
        e_σ = N σ̄* − D B u (the paper's eq. 31 per cell).
    cell_energy_norm : (n_cases, n_cells) ‖u‖_e = [∫_e uᵀ Bᵀ D B u dΩ]^½ (eq. 32 per cell;
        its square is u_eᵀ K_e u_e, twice the cell's strain energy).
    error_norm : (n_cases,) ‖e‖ = (Σ_e ‖e‖_e²)^½.
    energy_norm : (n_cases,) ‖u‖ = (Σ_e ‖u‖_e²)^½ = (uᵀ K u)^½.
    eta : (n_cases,) η = ‖e‖ / ‖u‖, the relative error of the paper's eq. 30 (a fraction:
        ×100 for the percentage). The one Xie et al. report.
    eta_zz : (n_cases,) ‖e‖ / (‖u‖² + ‖e‖²)^½, Zienkiewicz and Zhu's normalization by the
        estimated exact energy norm (‖u_exact‖² = ‖u‖² + ‖e‖² for Galerkin solutions under
        loads); below ``eta`` and below 1.
    cell_eta : (n_cases, n_cells) ‖e‖_e / ‖u‖_e, the per-cell percentage of the paper's
        Fig. 9 (as a fraction); 0 where both vanish, inf where only the energy does.
    recovered : (n_cases, n_nodes, n_voigt) the nodal stresses σ̄* (the model's stress units).
    method : the recovery that gave ``recovered`` (``"given"`` when passed in).
    correction : the factor applied to the errors (1: none; Xie et al. use 1.5 for T10).
    degree : the polynomial degree of the quadrature rule of the integrals.
    """

    cell_error_norm: torch.Tensor
    cell_energy_norm: torch.Tensor
    error_norm: torch.Tensor
    energy_norm: torch.Tensor
    eta: torch.Tensor
    eta_zz: torch.Tensor
    cell_eta: torch.Tensor
    recovered: torch.Tensor
    method: str
    correction: float
    degree: int


def recovered_stress(
    solution: Solution,
    method: str = "projection",
    *,
    cells=None,
    degree: int | None = None,
    backend: str = "auto",
) -> torch.Tensor:
    """The improved nodal stresses σ̄* of a solution, (n_cases, n_nodes, n_voigt).

    Parameters
    ----------
    solution : a :class:`~torchfem.Solution` (its ``scale``, ``C`` and ``nodes`` are used: the
        stress is that of the model as solved, each cell's stress times its scale, as
        :meth:`~torchfem.Solution.stress` gives it by default).
    method : ``"projection"`` (default), the global L2 projection of Xie et al.'s eq. 29,
        (∫ Nᵀ N dΩ) σ̄* = ∫ Nᵀ D B u dΩ: the consistent scalar mass matrix, assembled with the
        element's mass quadrature (or ``degree``), solved once for every Voigt component and
        load case; ``"patch"``, Zienkiewicz–Zhu superconvergent patch recovery
        (:func:`~torchfem.recovery.patch_recovery`); ``"average"``, the mean of the centroid
        stresses of the cells at each node; ``"extrapolate"``, Gauss-point values extrapolated
        to the nodes and averaged (:func:`~torchfem.recovery.extrapolate_to_nodes`).
    cells : optional selection of the cells to recover from (a (n_cells,) bool mask or cell
        indices), ``"projection"`` only: the projection over those cells alone, nodes outside
        them 0. For a density design, its solid cells (see :func:`energy_error`).
    degree : quadrature degree of the projection's integrals (default: the element's mass
        degree, exact on affine cells).
    backend : solver of the projection's mass system: ``"auto"`` (default), Jacobi-
        preconditioned conjugate gradients to a relative residual of
        :data:`PROJECTION_RTOL` (the diagonally scaled consistent mass matrix has a condition
        number bounded independently of the mesh size, and for simplices of the cell shapes,
        Wathen 1987: some 55 iterations at any size), or a name of
        :func:`torchfem.linalg.available_backends` (through :func:`torchfem.linalg.solve`).

    Returns
    -------
    (n_cases, n_nodes, n_voigt) tensor in the model's stress units, differentiable in the
    solution's displacements and design parameters.

    Examples
    --------
    >>> from torchfem import Elasticity, Grid, recovered_stress
    >>> model = Elasticity(Grid((4, 2))).fix(box=([0, 0], [0, 2]), dofs="x")
    >>> _ = model.fix(nodes=[0], dofs="y").fix(box=([4, 0], [4, 2]), dofs="x", value=0.4)
    >>> s = recovered_stress(model.solve())           # uniaxial: σ_xx = E ε = 0.1 everywhere
    >>> s.shape, round(float(s[..., 0].min()), 12), round(float(s[..., 0].max()), 12)
    (torch.Size([1, 15, 3]), 0.1, 0.1)
    """
    _check_method(method, cells)
    if method == "patch":
        return solution.stress("nodes", method="spr")
    if method in ("average", "extrapolate"):
        return solution.stress("nodes", method=method)
    return _project(_QuadratureStress(solution, degree, cells), backend)


def _check_method(method: str, cells) -> None:
    if method not in METHODS:
        raise TorchFEMError(
            f"method must be one of {', '.join(map(repr, METHODS))}, got {method!r}"
        )
    if cells is not None and method != "projection":
        raise TorchFEMError(f"cells= needs method='projection' (or a given field), got {method!r}")


def energy_error(
    solution: Solution,
    recovered: torch.Tensor | None = None,
    *,
    method: str = "projection",
    correction: float = 1.0,
    cells=None,
    degree: int | None = None,
    backend: str = "auto",
) -> ErrorEstimate:
    """Zienkiewicz–Zhu error estimate of a solution in the energy norm (Xie et al. §8).

    Parameters
    ----------
    solution : a :class:`~torchfem.Solution`, any element type and any number of load cases;
        its ``scale`` (density designs), ``C`` and ``nodes`` are those of the model as solved.
    recovered : optional nodal stresses σ̄* (n_cases, n_nodes, n_voigt); by default
        :func:`recovered_stress` with ``method``.
    method : the recovery when ``recovered`` is not given: ``"projection"`` (the paper's
        eq. 29), ``"patch"`` (SPR), ``"average"`` or ``"extrapolate"``.
    correction : factor multiplying the estimated errors. Xie et al. multiply η by 1.5 for
        their quadratic tetrahedra, after the factors of ZZ 1987; 1 (default) applies none.
    cells : optional selection (a (n_cells,) bool mask or cell indices) of the cells the
        estimate covers: the projection recovers from them alone and the norms sum over them
        (the others' cell norms are 0). For a density design, its solid cells: across a
        solid–void interface the exact stress jumps while σ* is continuous, and a near-void
        cell's compliance (s_e D)⁻¹ turns that difference into an error as large as the
        contrast (η ≫ 1 with s_min = 1e-9).
    degree : quadrature degree of the error integrals (default: the element's mass degree,
        which integrates e_σᵀ D⁻¹ e_σ exactly on affine cells: degree 4 for T10, 2 for T4).
    backend : solver of the projection (see :func:`recovered_stress`).

    Returns
    -------
    :class:`ErrorEstimate` with per-cell and global error and energy norms, η (eq. 30), the
    ZZ-normalized η and the per-cell η_e. Differentiable like the solution.

    Notes
    -----
    With a per-cell ``scale`` s_e the cell's material law is s_e D, so both energies divide
    the stresses' quadratic form by s_e; cells with s_e = 0 carry no stress and count zero.
    The estimate is asymptotically exact when σ* converges faster than σ_h. Measured on the
    thick cylinder of docs/stresses.md, the ratio of the estimated to the exact error (the
    effectivity index) approaches 1 for T4 (0.90, 0.95, 0.98 on three meshes); for T10 the
    L2-projected stress is no more accurate in order than σ_h itself and the projection
    estimate is about half the exact error (0.58 to 0.51), which the paper's 1.5 brings to
    0.77-0.87; SPR (``method="patch"``) gives 0.91-1.0 for T10.

    Examples
    --------
    >>> import torch
    >>> from torchfem import Elasticity, Grid, energy_error
    >>> model = Elasticity(Grid((8, 2))).fix(box=([0, 0], [0, 2]))
    >>> sol = model.add_force(box=([8, 0], [8, 0]), force=[0, -1]).solve()
    >>> est = energy_error(sol, correction=1.5)
    >>> round(100 * float(est.eta[0]), 1)                 # percent, with the 1.5 factor
    45.2
    >>> bool(torch.allclose(est.energy_norm**2, 2 * sol.strain_energy().sum()))
    True
    """
    correction = float(correction)
    if not correction > 0:
        raise TorchFEMError(f"correction must be a positive factor, got {correction!r}")
    q = _QuadratureStress(solution, degree, cells)
    if recovered is None:
        _check_method(method, cells)
        if method == "projection":
            recovered = _project(q, backend)
        else:
            recovered = recovered_stress(solution, method)
    else:
        method = "given"
        recovered = torch.as_tensor(recovered, dtype=q.sigma.dtype, device=q.sigma.device)
        want = (q.sigma.shape[0], q.mesh.n_nodes, q.sigma.shape[-1])
        if tuple(recovered.shape) != want:
            raise TorchFEMError(
                f"recovered must be (n_cases, n_nodes, n_voigt) = {want}, "
                f"got {tuple(recovered.shape)}"
            )
    # σ* at the quadrature points, and the energies of e_σ and of σ_h
    star = torch.einsum("qa,lcav->lcqv", q.N, recovered[:, q.mesh.cells])
    e = star - q.sigma
    err2 = torch.einsum("lcqv,lcqv,cq->lc", e, q.compliance(e), q.dV) * q.inv_scale
    en2 = torch.einsum("lcqv,lcqv,cq->lc", q.sigma, q.strain, q.dV)
    cell_err = correction * err2.clamp_min(0).sqrt()
    cell_en = en2.clamp_min(0).sqrt()
    err = correction * err2.sum(1).clamp_min(0).sqrt()
    en = en2.sum(1).clamp_min(0).sqrt()
    return ErrorEstimate(
        cell_error_norm=cell_err,
        cell_energy_norm=cell_en,
        error_norm=err,
        energy_norm=en,
        eta=_ratio(err, en),
        eta_zz=_ratio(err, (en**2 + err**2).sqrt()),
        cell_eta=_ratio(cell_err, cell_en),
        recovered=recovered,
        method=method,
        correction=correction,
        degree=q.degree,
    )


def _ratio(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """a / b with 0 / 0 = 0 (a cell or case without strain and without error)."""
    zero = (a == 0) & (b == 0)
    return torch.where(zero, torch.zeros_like(a), a / torch.where(zero, torch.ones_like(b), b))


class _QuadratureStress:
    """Strains and stresses of a solution at the points of one quadrature rule, with what the
    integrals need: shape functions N (q, k), volume weights dV (n_cells, q) (Jacobian ×
    weight × thickness), the stresses σ_h = s D ε (n_cases, n_cells, q, nv), 1/s per cell.

    The displacement gradient is (∂u/∂ξ) J⁻¹ per point, so no (cells, points, nodes, dim)
    array of shape-function gradients is formed."""

    def __init__(self, solution: Solution, degree: int | None, cells=None):
        model = solution.model
        mesh: Mesh = model.mesh
        el = mesh.element
        self.mesh = mesh
        self.degree = int(el.mass_degree if degree is None else degree)
        pts, wts = el.rule(self.degree)
        coords = mesh.cell_coords(solution.nodes)
        dtype, device = coords.dtype, coords.device
        self.N = torch.as_tensor(el.shape(pts), dtype=dtype, device=device)
        dN = torch.as_tensor(el.shape_grad(pts), dtype=dtype, device=device)
        w = torch.as_tensor(wts, dtype=dtype, device=device)
        J = torch.einsum("qad,cai->cqid", dN, coords)  # J[i, d] = ∂x_i/∂ξ_d
        adj, det = _adjugate(J)
        dV = det * w
        t = model.thickness if mesh.dim == 2 else 1.0
        if isinstance(t, torch.Tensor) and t.dim() > 0:
            dV = dV * t.to(dV)[:, None]
        else:
            dV = dV * float(t)
        self.chosen = None
        if cells is not None:
            self.chosen = _cell_mask(mesh, cells)
            dV = dV * self.chosen[:, None].to(dV)
        self.dV = dV
        u = solution.u.to(dtype)[:, mesh.cells]  # (l, c, k, d)
        grad_ref = torch.einsum("qad,lcai->lcqid", dN, u)  # ∂u_i/∂ξ_d
        grad = (grad_ref @ adj) / det[..., None, None]  # ∂u_i/∂x_j
        self.strain = _voigt(grad)
        C = model.voigt(solution.C).to(dtype)
        self._C = C
        if C.shape[0] == 1:
            sig = torch.einsum("vw,lcqw->lcqv", C[0], self.strain)
        else:
            sig = torch.einsum("cvw,lcqw->lcqv", C, self.strain)
        s = solution.scale
        if s is None:
            self.inv_scale = torch.ones((), dtype=dtype, device=device)
        else:
            s = torch.as_tensor(s, dtype=dtype, device=device)
            sig = sig * s[None, :, None, None]
            pos = s > 0
            self.inv_scale = torch.where(pos, 1 / torch.where(pos, s, torch.ones_like(s)), 0 * s)
        self.sigma = sig

    def compliance(self, stress: torch.Tensor) -> torch.Tensor:
        """D⁻¹ σ (n_cases, n_cells, q, nv) of the unscaled material."""
        C = self._C
        if C.shape[0] == 1:
            return torch.einsum("vw,lcqw->lcqv", torch.linalg.inv(C[0]), stress)
        return torch.einsum("cvw,lcqw->lcqv", torch.linalg.inv(C), stress)


def _cell_mask(mesh: Mesh, cells) -> torch.Tensor:
    """(n_cells,) bool mask of a cell selection (a bool mask or cell indices)."""
    sel = torch.as_tensor(cells, device=mesh.device)
    if sel.dtype == torch.bool:
        if sel.shape != (mesh.n_cells,):
            raise TorchFEMError(f"cells mask must be ({mesh.n_cells},), got {tuple(sel.shape)}")
        mask = sel
    else:
        sel = sel.long().reshape(-1)
        if len(sel) and (sel.min() < 0 or sel.max() >= mesh.n_cells):
            raise TorchFEMError(f"cell index out of range [0, {mesh.n_cells - 1}]")
        mask = torch.zeros(mesh.n_cells, dtype=torch.bool, device=mesh.device)
        mask[sel] = True
    if not bool(mask.any()):
        raise TorchFEMError("cells selects no cell")
    return mask


def _adjugate(J: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """adj(J) and det(J) of (..., d, d) matrices, d = 2 or 3, by cofactors (J⁻¹ = adj / det;
    several times faster than batched LU on a million 3 × 3 matrices)."""
    if J.shape[-1] == 2:
        a, b, c, d = J[..., 0, 0], J[..., 0, 1], J[..., 1, 0], J[..., 1, 1]
        adj = torch.stack([d, -b, -c, a], dim=-1).reshape(J.shape)
        return adj, a * d - b * c
    a, b, c = J[..., 0, 0], J[..., 0, 1], J[..., 0, 2]
    d, e, f = J[..., 1, 0], J[..., 1, 1], J[..., 1, 2]
    g, h, i = J[..., 2, 0], J[..., 2, 1], J[..., 2, 2]
    cof = [e * i - f * h, c * h - b * i, b * f - c * e]
    cof += [f * g - d * i, a * i - c * g, c * d - a * f]
    cof += [d * h - e * g, b * g - a * h, a * e - b * d]
    adj = torch.stack(cof, dim=-1).reshape(J.shape)
    return adj, a * cof[0] + b * cof[3] + c * cof[6]


def _voigt(grad: torch.Tensor) -> torch.Tensor:
    """Engineering Voigt strains (..., nv) from displacement gradients (..., d, d)."""
    g = grad
    if g.shape[-1] == 2:
        return torch.stack([g[..., 0, 0], g[..., 1, 1], g[..., 0, 1] + g[..., 1, 0]], dim=-1)
    return torch.stack(
        [
            g[..., 0, 0],
            g[..., 1, 1],
            g[..., 2, 2],
            g[..., 1, 2] + g[..., 2, 1],
            g[..., 0, 2] + g[..., 2, 0],
            g[..., 0, 1] + g[..., 1, 0],
        ],
        dim=-1,
    )


_SCALAR_ASSEMBLERS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _scalar_assembler(mesh: Mesh) -> Assembler:
    """The scalar (one unknown per node) assembler of a mesh, built once per mesh."""
    asm = _SCALAR_ASSEMBLERS.get(mesh)
    if asm is None:
        free = torch.ones(mesh.n_nodes, dtype=torch.bool, device=mesh.device)
        asm = Assembler(mesh.cells, free)
        _SCALAR_ASSEMBLERS[mesh] = asm
    return asm


def _project(q: _QuadratureStress, backend: str) -> torch.Tensor:
    """Nodal σ̄* (n_cases, n_nodes, nv) of the L2 projection (∫ Nᵀ N) σ̄* = ∫ Nᵀ σ_h."""
    mesh, N, dV = q.mesh, q.N, q.dV
    asm = _scalar_assembler(mesh)
    k = N.shape[1]
    M = asm.values((dV @ (N[:, :, None] * N[:, None, :]).reshape(len(N), -1)).reshape(-1, k, k))
    if q.chosen is not None:  # nodes outside the chosen cells: the row of σ̄* = 0
        touched = torch.zeros(mesh.n_nodes, dtype=torch.bool, device=mesh.device)
        touched[mesh.cells[q.chosen].reshape(-1)] = True
        M = M.index_add(0, asm.pattern.diagonal_slots, (~touched).to(M))
    n_cases, _, _, nv = q.sigma.shape
    fe = N.T @ (q.sigma * dV[..., None])  # (l, c, k, nv); a matmul (einsum's path: 7× slower)
    rhs = fe.new_zeros(n_cases, mesh.n_nodes, nv)
    rhs = rhs.index_add(1, mesh.cells.reshape(-1), fe.reshape(n_cases, -1, nv))
    b = rhs.permute(1, 0, 2).reshape(mesh.n_nodes, n_cases * nv).contiguous()
    if backend == "auto":
        x = _MassSolve.apply(M, b, asm.pattern)
    else:
        x = solve(asm.pattern, M, b, backend)
    return x.reshape(mesh.n_nodes, n_cases, nv).permute(1, 0, 2)


def _mass_cg(pattern: SparsePattern, values: torch.Tensor):
    """x = M⁻¹ b by Jacobi-preconditioned CG for a consistent mass matrix M (CSR ``values``).

    Diagonal scaling puts the eigenvalues of a mass matrix within the extreme ones of its
    scaled element matrices (Wathen 1987), which for simplices are those of the reference
    element: the same at any mesh size and cell shape, so some 55 iterations reach
    :data:`PROJECTION_RTOL` (in float32, 100 ε) on any mesh. On the CPU the products run in
    scipy's CSR kernel (measured 8× faster than torch's sparse CSR × dense on a 55k-node T10
    mesh).
    """
    values = values.detach()
    rtol = max(PROJECTION_RTOL, 100 * torch.finfo(values.dtype).eps)
    inv_diag = (1 / pattern.diagonal(values))[:, None]
    if values.device.type == "cpu":
        S = pattern.scipy(values)

        def matvec(x):
            return torch.from_numpy(S @ x.detach().cpu().numpy()).to(x)
    else:
        A = pattern.torch(values)

        def matvec(x):
            return A @ x

    def apply(b: torch.Tensor) -> torch.Tensor:
        return pcg(matvec, b, lambda r: inv_diag * r, rtol=rtol, name="projection")

    return apply


class _MassSolve(torch.autograd.Function):
    """x = M⁻¹ b by :func:`_mass_cg`, differentiable in M's values and b (M symmetric: the
    adjoint λ = M⁻¹ ∂L/∂x gives ∂L/∂b = λ and ∂L/∂M_ij = −λ_i x_j)."""

    @staticmethod
    def forward(ctx, values, b, pattern):
        apply = _mass_cg(pattern, values)
        x = apply(b)
        ctx.mass_solve, ctx.pattern = apply, pattern
        ctx.save_for_backward(x)
        return x

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_x):
        (x,) = ctx.saved_tensors
        lam = ctx.mass_solve(grad_x.contiguous())
        p = ctx.pattern
        grad_values = -(lam[p.row] * x[p.col]).sum(-1) if ctx.needs_input_grad[0] else None
        return grad_values, lam, None
