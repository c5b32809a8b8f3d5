"""Periodic homogenization of voxel unit cells: the effective Voigt tensor C_H of a periodic
microstructure, differentiable in the voxel densities, and its projections onto symmetry classes.

The method is the energy-based homogenization of Andreassen & Andreasen (2014, 2D) and Dong, Tang
& Zhao (2018, 3D): bilinear Q4 (2D) or trilinear H8 (3D) voxels on a unit cell [0, 1]^d, periodic
displacements by wrapping node indices, one node fixed, and the d(d+1)/2 unit strain cases ε⁰_i
loading the cell through the element loads f_e = K_e χ⁰_i, χ⁰_i being the nodal values of the
displacement ε⁰_i x. With χ_i the periodic solution of K χ_i = f_i,

    C_ij = (1/|Y|) Σ_e (χ⁰_i − χ_i)_eᵀ K_e (χ⁰_j − χ_j)_e.

The energy form is self-adjoint: with K_e = s_e K0, ∂C_ij/∂s_e = (χ⁰_i − χ_i)_eᵀ K0 (χ⁰_j − χ_j)_e,
so the gradient costs no extra solve.

A cell is an array of solid fractions in [0, 1] indexed ``[ix, iy(, iz)]``; voxel e has Young's
modulus ``void_E + x_e (E − void_E)`` (a linear two-phase law, no penalization) unless a per-voxel
``scale`` of the modulus ``E`` is given (SIMP or any interpolation the caller computes).
Voigt order is (xx, yy, xy) in 2D and (xx, yy, zz, yz, xz, xy) in 3D, engineering shear.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
import torch

from .assembly import Assembler
from .elements import element_for
from .errors import TorchFEMError
from .linalg.autograd import once_differentiable
from .linalg.backends import check_backend, default_backend, factorize
from .linalg.multigrid.periodic import (
    PeriodicMultigrid,
    coarsenable,
    periodic_gather,
    periodic_scatter,
)
from .linalg.multigrid.structured import corner_offsets
from .materials import Isotropic
from .mesh import Grid

__all__ = [
    "SymmetryFit",
    "fit_symmetry",
    "homogenize",
    "symmetry_fits",
]

SYMMETRY_CLASSES = ("isotropic", "cubic", "orthotropic")
_ITERATIVE = ("pcg", "amg")
# "auto" on 3D cells: the periodic multigrid from this many unknowns (16³ voxels: 12,288) when
# the voxel counts halve to a small coarse grid; otherwise Jacobi CG from PCG_MIN_DOFS_3D, a
# sparse direct solve below (timings in docs/homogenization.md)
MULTIGRID_MIN_DOFS_3D = 12_000
MULTIGRID_COARSE_SIZE = 1500  # coarsening stops at this many unknowns (dense Cholesky there)
PCG_MIN_DOFS_3D = 50_000


# ---------------------------------------------------------------------------- the periodic cell
@dataclass(frozen=True, eq=False)
class _PeriodicCell:
    """Structure shared by every unit cell of one voxel shape: the periodic dof numbering, the
    assembler on the free dofs (node 0 fixed) and the unit-strain nodal displacements of one
    voxel (every voxel is a translate of it, and translations are in K0's null space)."""

    shape: tuple[int, ...]
    cell_dofs: torch.Tensor  # (n_cells, kd) periodic dofs
    n_dofs: int
    ref_coords: torch.Tensor  # (1, k, dim) one voxel's corner coordinates
    chi0: torch.Tensor  # (kd, nv) nodal displacements of the unit strains ε⁰_i x

    @cached_property
    def assembler(self) -> Assembler:
        """The assembler on the free dofs (node 0 fixed: it removes the rigid translations,
        the only periodic ones); built on first use (the multigrid path assembles nothing)."""
        free = torch.ones(self.n_dofs, dtype=torch.bool, device=self.cell_dofs.device)
        free[: self.dim] = False
        return Assembler(self.cell_dofs, free)

    @property
    def translations(self) -> torch.Tensor:
        """Rigid translations on the free dofs (n_free, dim): the near-nullspace for AMG
        (rotations are not periodic)."""
        eye = torch.eye(self.dim, dtype=self.chi0.dtype, device=self.chi0.device)
        full = eye.repeat(self.n_dofs // self.dim, 1)
        return self.assembler.reduce(full.T).T

    @property
    def dim(self) -> int:
        return len(self.shape)


@lru_cache(maxsize=8)
def _periodic_cell(shape: tuple[int, ...], dtype: torch.dtype, device: str) -> _PeriodicCell:
    grid = Grid(shape, cell_size=[1.0 / n for n in shape], dtype=dtype, device=device)
    dim = len(shape)
    # wrap the grid's node numbering onto the n_x·n_y(·n_z) periodic nodes
    idx = np.unravel_index(np.arange(grid.n_nodes), grid.node_shape)
    wrapped = np.ravel_multi_index(tuple(i % n for i, n in zip(idx, shape, strict=True)), shape)
    pnode = torch.as_tensor(wrapped, device=device)[grid.cells]  # (n_cells, k)
    ar = torch.arange(dim, device=device)
    cell_dofs = (pnode[:, :, None] * dim + ar).reshape(grid.n_cells, -1)
    n_dofs = math.prod(shape) * dim
    ref = grid.reference_cell()
    chi0 = _unit_strain_displacements(ref[0])
    return _PeriodicCell(shape, cell_dofs, n_dofs, ref, chi0)


@lru_cache(maxsize=8)
def _element_matrix(shape, nu: float, plane: str, dtype, device: str) -> torch.Tensor:
    """K0 (kd, kd) of one voxel for E = 1, kept: the assembler reuses its scale map for the
    same tensor, so a batch or a design loop assembles by one sparse mat-vec."""
    cell = _periodic_cell(shape, dtype, device)
    C0 = Isotropic(1.0, nu).voigt(cell.dim, plane).to(dtype=dtype, device=device)[0]
    element = element_for("quad" if cell.dim == 2 else "hexahedron")
    return element.stiffness(cell.ref_coords, C0)[0]


def _unit_strain_displacements(coords: torch.Tensor) -> torch.Tensor:
    """Nodal values (k·dim, nv) of u = ε⁰_i x for the Voigt unit strains (engineering shear:
    γ = 1 is ε_ab = ε_ba = 1/2)."""
    dim = coords.shape[1]
    pairs = (
        [(0, 0), (1, 1), (0, 1)] if dim == 2 else [(0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)]
    )
    cases = []
    for a, b in pairs:
        eps = coords.new_zeros(dim, dim)
        if a == b:
            eps[a, a] = 1.0
        else:
            eps[a, b] = eps[b, a] = 0.5
        cases.append((coords @ eps.T).reshape(-1))
    return torch.stack(cases, dim=1)


# ---------------------------------------------------------------------------- homogenize
def homogenize(
    cells,
    E: float = 1.0,
    nu: float = 0.3,
    void_E: float = 1e-9,
    plane: str = "stress",
    *,
    scale=None,
    dim: int | None = None,
    backend: str = "auto",
    rtol: float = 1e-6,
) -> torch.Tensor:
    """Homogenized Voigt stiffness of periodic voxel unit cells.

    Parameters
    ----------
    cells : solid fractions in [0, 1], one unit cell (n_x, n_y[, n_z]) or a batch
        (b, n_x, n_y[, n_z]), indexed ``[ix, iy(, iz)]``; the cell is the unit square or cube,
        so a voxel is 1/n_x × 1/n_y (× 1/n_z). A torch tensor that requires grad gets
        gradients (float64 recommended).
    E, nu : Young's modulus and Poisson's ratio of the solid.
    void_E : Young's modulus of the void phase (same ν); must be positive, it keeps the
        periodic system non-singular when the solid does not connect every node.
    plane : ``"stress"`` or ``"strain"`` for 2D cells (unit thickness).
    scale : optional per-voxel modulus factors, the shape of ``cells``: voxel e then has
        modulus ``E · scale_e`` (``void_E`` unused); gradients flow to it.
    dim : spatial dimension; needed only to read a 3-axis array as a batch of 2D cells
        (``dim=2``); otherwise 2-axis arrays are 2D cells, 3-axis arrays one 3D cell and 4-axis
        arrays a batch of 3D cells.
    backend : ``"auto"`` (3D cells of 12,000 unknowns or more whose voxel counts halve down
        to a small grid, e.g. 16³, 32³, 40³, 64³: the matrix-free periodic multigrid; other
        3D cells of 50,000 unknowns or more: Jacobi CG; otherwise a sparse direct solve,
        PARDISO or SuperLU), ``"multigrid"``, a direct backend (``"pardiso"``, ``"splu"``,
        ``"cholmod"``) or an assembled iterative one (``"pcg"``, ``"amg"``).
    rtol : relative residual of the iterative backends; C_H's error is of order rtol² (the
        gradient's of order rtol).

    Returns
    -------
    C : (nv, nv) or (b, nv, nv) with nv = 3 (2D) or 6 (3D), Voigt order (xx, yy, xy) or
        (xx, yy, zz, yz, xz, xy), engineering shear; in the modulus unit of ``E``.

    Examples
    --------
    >>> import torch
    >>> x = torch.zeros(8, 8, dtype=torch.float64)
    >>> x[:4] = 1.0                                  # two layers normal to x
    >>> C = homogenize(x, E=1.0, nu=0.0, void_E=0.1)
    >>> round(float(C[0, 0]), 6), round(float(C[1, 1]), 6)   # Reuss and Voigt means
    (0.181818, 0.55)
    """
    x = _as_cells(cells)
    dim = _spatial_dim(x, dim)
    batched = x.dim() == dim + 1
    xb = x if batched else x[None]
    shape = tuple(xb.shape[1:])
    if min(shape) < 2:
        raise TorchFEMError(f"a unit cell needs at least 2 voxels per axis, got {shape}")
    if not (np.isfinite(E) and E > 0):
        raise TorchFEMError(f"E must be positive, got {E}")
    if scale is None:
        if not (np.isfinite(void_E) and void_E > 0):
            raise TorchFEMError(
                f"void_E must be positive (it keeps the periodic system non-singular), got {void_E}"
            )
        modulus = void_E + xb * (E - void_E)
    else:
        s = torch.as_tensor(scale)
        s = (s if torch.is_floating_point(s) else s.double()).to(x.device)
        if s.shape != x.shape:
            raise TorchFEMError(
                f"scale must have the shape of cells {tuple(x.shape)}, got {tuple(s.shape)}"
            )
        if not torch.isfinite(s).all() or (s <= 0).any():
            raise TorchFEMError("scale must be positive and finite in every voxel")
        modulus = E * (s if batched else s[None]).to(x.dtype)
    cell = _periodic_cell(shape, x.dtype, str(x.device))
    K0 = _element_matrix(shape, float(nu), plane, x.dtype, str(x.device))
    name = _choose_backend(backend, shape)
    if name == "multigrid":
        context = {"rtol": rtol}
    elif name in _ITERATIVE:
        context = {"rtol": rtol, "near_nullspace": cell.translations}
    else:
        context = {}
    out = [_Homogenize.apply(m.reshape(-1), K0, cell, name, context) for m in modulus]
    C = torch.stack(out)
    return C if batched else C[0]


def _choose_backend(backend: str, shape: tuple[int, ...]) -> str:
    """The solver of one cell shape: ``"auto"`` takes the periodic multigrid for 3D cells of
    MULTIGRID_MIN_DOFS_3D unknowns or more whose voxel counts halve down to a small coarse
    grid, Jacobi CG for other large 3D cells, and a sparse direct solve otherwise."""
    dim, n_dofs = len(shape), math.prod(shape) * len(shape)
    if backend == "multigrid":
        if not _multigrid_fits(shape):
            raise TorchFEMError(
                f"backend 'multigrid' needs voxel counts that halve (even, >= 4) down to "
                f"at most {PeriodicMultigrid.MAX_COARSE} unknowns; {shape} does not"
            )
        return backend
    if backend != "auto":
        check_backend(backend)
        return backend
    if dim == 3 and n_dofs >= MULTIGRID_MIN_DOFS_3D and _multigrid_fits(shape):
        return "multigrid"
    # periodic wrap-around leaves no small separators: a direct 3D factorization fills in
    # fast (on 2 cores, 20³: PARDISO 3.9 s, CG 8.9 s; 32³: PARDISO 32 s, CG 17 s)
    if dim == 3 and n_dofs >= PCG_MIN_DOFS_3D:
        return "pcg"
    return default_backend(n_dofs, dim=dim, device="cpu")


def _multigrid_fits(shape) -> bool:
    shape = tuple(shape)
    while math.prod(shape) * len(shape) > MULTIGRID_COARSE_SIZE and coarsenable(shape):
        shape = tuple(n // 2 for n in shape)
    return math.prod(shape) * len(shape) <= PeriodicMultigrid.MAX_COARSE


def _as_cells(cells) -> torch.Tensor:
    x = torch.as_tensor(cells)
    if not torch.is_floating_point(x):
        x = x.double()
    if x.dim() not in (2, 3, 4):
        raise TorchFEMError(
            f"cells must be a 2D or 3D array of solid fractions (or a batch of them), got "
            f"shape {tuple(x.shape)}"
        )
    if not torch.isfinite(x.detach()).all():
        raise TorchFEMError("cells contain NaN or inf")
    lo, hi = float(x.detach().min()), float(x.detach().max())
    if lo < 0 or hi > 1:
        raise TorchFEMError(f"solid fractions must lie in [0, 1], got values in [{lo:g}, {hi:g}]")
    return x


def _spatial_dim(x: torch.Tensor, dim: int | None) -> int:
    if dim is None:
        return 2 if x.dim() == 2 else 3
    if dim not in (2, 3) or x.dim() not in (dim, dim + 1):
        raise TorchFEMError(f"cells of shape {tuple(x.shape)} are not {dim}D cells or a batch")
    return dim


class _Homogenize(torch.autograd.Function):
    """C_H(s) of one cell with K(s) = Σ_e s_e K0.

    Forward: solve the nv unit-strain cases together (assembled and factorized, or by the
    matrix-free periodic multigrid), and keep the per-voxel energies M_e = a_eᵀ K0 a_e
    (a = χ⁰ − χ), so C = Σ_e s_e M_e. Backward: the energy
    form is self-adjoint, ∂C_ij/∂s_e = (M_e)_ij, so ∂L/∂s_e = Σ_ij G_ij (M_e)_ij without a solve.
    """

    @staticmethod
    def forward(ctx, s, K0, cell: _PeriodicCell, backend: str, context: dict):
        if backend == "multigrid":
            M = _energies_multigrid(s, K0, cell, **context)
        else:
            M = _energies_assembled(s, K0, cell, backend, context)
        ctx.save_for_backward(M)
        return torch.einsum("c,cij->ij", s, M)  # |Y| = 1

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_C):
        (M,) = ctx.saved_tensors
        return torch.einsum("cij,ij->c", M, grad_C), None, None, None, None


def _energies_assembled(s, K0, cell: _PeriodicCell, backend: str, context: dict):
    """Per-voxel energies M_e (n_cells, nv, nv) by an assembled solve on the free dofs."""
    asm = cell.assembler
    values = asm.scaled_values(K0, s, scale_map="always")
    f0 = K0 @ cell.chi0  # (kd, nv) element loads of the unit strains
    nv = f0.shape[1]
    fe = (s[:, None, None] * f0).reshape(-1, nv)
    F = s.new_zeros(cell.n_dofs, nv).index_add_(0, cell.cell_dofs.reshape(-1), fe)
    solver = factorize(asm.pattern, values, backend, **context)
    chi_free = solver.solve(asm.reduce(F.T).T.contiguous())  # (n_free, nv)
    chi = asm.expand(chi_free.T.contiguous()).T  # (n_dofs, nv), zero on node 0
    a = cell.chi0 - chi[cell.cell_dofs]  # (n_cells, kd, nv)
    Ka = (a.transpose(1, 2) @ K0).transpose(1, 2)  # K0 symmetric
    M = a.transpose(1, 2) @ Ka  # (n_cells, nv, nv)
    return 0.5 * (M + M.transpose(1, 2))


def _energies_multigrid(s, K0, cell: _PeriodicCell, rtol: float):
    """Per-voxel energies M_e (n_cells, nv, nv) by the matrix-free periodic multigrid: no
    node fixed, χ up to a translation, which no voxel energy sees (translations are in K0's
    null space)."""
    element = element_for("quad" if cell.dim == 2 else "hexahedron")
    offsets = corner_offsets(element)
    mg = PeriodicMultigrid(element, cell.shape, K0, s, coarse_size=MULTIGRID_COARSE_SIZE)
    f0 = K0 @ cell.chi0  # (kd, nv)
    fe = f0[:, None, :] * s[None, :, None]
    F = periodic_scatter(fe, cell.shape, offsets)
    # a strain case that a cell does not perturb (any case of a homogeneous cell, in-plane
    # shear of a laminate) has a load of pure round-off: χ = 0 there, as a direct solve finds
    floor = 1e-12 * torch.linalg.vector_norm(fe, dim=(0, 1))
    F = F * (torch.linalg.vector_norm(F, dim=tuple(range(cell.dim + 1))) > floor)
    chi = mg.solve(F, rtol=rtol)  # (dim, *shape, nv)
    a = cell.chi0[:, None, :] - periodic_gather(chi, cell.shape, offsets)  # (kd, n_cells, nv)
    Ka = (K0 @ a.reshape(a.shape[0], -1)).reshape(a.shape)
    M = torch.einsum("aci,acj->cij", a, Ka)
    return 0.5 * (M + M.transpose(1, 2))


# ---------------------------------------------------------------------------- symmetry classes
@dataclass(frozen=True)
class SymmetryFit:
    """The nearest tensor of one symmetry class to a Voigt C (in the tensor norm).

    Attributes
    ----------
    kind : ``"isotropic"``, ``"cubic"`` or ``"orthotropic"`` (axes aligned with the cell; in
        2D cubic is square symmetry).
    C : the projected Voigt tensor (nv, nv).
    error : ‖C − P‖ / ‖C‖ in the Mandel (tensor) norm: 0 for a tensor of this class.
    constants : engineering constants of the projection, from its compliance S = P⁻¹:
        isotropic ``E, nu, G, K`` (K the bulk modulus, in 2D the area modulus (C11 + C12)/2);
        cubic ``E, nu, G, A`` (A = 2 C44 / (C11 − C12), Zener's ratio, 1 when isotropic);
        orthotropic ``Ex, Ey, Ez, nu_xy, nu_xz, nu_yz, Gyz, Gxz, Gxy`` (2D ``Ex, Ey, nu_xy,
        Gxy``), ν_ab the contraction along b under stress along a, as in
        :class:`~torchfem.materials.Orthotropic`. 2D constants are those of the 2D tensor.
    """

    kind: str
    C: torch.Tensor
    error: float
    constants: dict

    def as_dict(self) -> dict:
        return {"error": self.error, **self.constants}


def _bases(kind: str, nv: int) -> list[torch.Tensor]:
    """Basis tensors (Voigt) spanning a symmetry class."""
    n = 2 if nv == 3 else 3  # normal components
    shear = list(range(n, nv))

    def unit(pairs):
        B = torch.zeros(nv, nv, dtype=torch.float64)
        for i, j in pairs:
            B[i, j] = B[j, i] = 1.0
        return B

    normal_diag = unit([(i, i) for i in range(n)])
    normal_off = unit([(i, j) for i in range(n) for j in range(i + 1, n)])
    shear_diag = unit([(i, i) for i in shear])
    if kind == "isotropic":
        J = torch.zeros(nv, nv, dtype=torch.float64)
        J[:n, :n] = 1.0
        # C = K·J + G·D with D the deviatoric projector times 2 (Voigt, engineering shear)
        D = 2 * normal_diag - (2.0 / n) * J + shear_diag
        return [J, D]
    if kind == "cubic":
        return [normal_diag, normal_off, shear_diag]
    if kind == "orthotropic":
        pairs = [(i, j) for i in range(n) for j in range(i, n)] + [(i, i) for i in shear]
        return [unit([p]) for p in pairs]
    raise TorchFEMError(f"symmetry class must be one of {SYMMETRY_CLASSES}, got {kind!r}")


def _mandel_weights(nv: int) -> torch.Tensor:
    m = torch.ones(nv, dtype=torch.float64)
    m[(2 if nv == 3 else 3) :] = math.sqrt(2.0)
    return m[:, None] * m[None, :]


def fit_symmetry(C, kind: str) -> SymmetryFit:
    """Least-squares projection of a Voigt tensor onto a symmetry class.

    Parameters
    ----------
    C : (3, 3) or (6, 6) Voigt stiffness (engineering shear), e.g. from :func:`homogenize`.
    kind : ``"isotropic"``, ``"cubic"`` or ``"orthotropic"`` in the cell's axes.

    Returns
    -------
    SymmetryFit with the projection, its relative distance from ``C`` and its engineering
    constants. The norm is the tensor (Mandel) norm, in which the projection is orthogonal.

    Examples
    --------
    >>> from torchfem.materials import Isotropic
    >>> fit = fit_symmetry(Isotropic(2.0, 0.25).voigt(3)[0], "isotropic")
    >>> round(fit.constants["E"], 12), round(fit.constants["nu"], 12), fit.error < 1e-12
    (2.0, 0.25, True)
    """
    C = torch.as_tensor(C).detach().to(torch.float64).cpu()
    nv = C.shape[-1]
    if C.shape not in ((3, 3), (6, 6)):
        raise TorchFEMError(f"C must be a (3, 3) or (6, 6) Voigt tensor, got {tuple(C.shape)}")
    C = 0.5 * (C + C.T)
    W = _mandel_weights(nv)
    B = torch.stack([b * W for b in _bases(kind, nv)]).reshape(-1, nv * nv)  # (k, nv²)
    coef = torch.linalg.lstsq(B.T, (C * W).reshape(-1, 1)).solution[:, 0]
    P = torch.einsum("k,kij->ij", coef, torch.stack(_bases(kind, nv)))
    norm = float(torch.linalg.norm(C * W))
    error = float(torch.linalg.norm((C - P) * W)) / norm if norm > 0 else 0.0
    return SymmetryFit(kind, P, error, _constants(kind, P, coef))


def _constants(kind: str, P: torch.Tensor, coef: torch.Tensor) -> dict:
    nv = P.shape[0]
    S = torch.linalg.inv(P)
    f = lambda t: float(t)  # noqa: E731
    if kind == "isotropic":
        return {"E": f(1 / S[0, 0]), "nu": f(-S[0, 1] / S[0, 0]), "G": f(coef[1]), "K": f(coef[0])}
    if kind == "cubic":
        g = nv - 1
        return {
            "E": f(1 / S[0, 0]),
            "nu": f(-S[0, 1] / S[0, 0]),
            "G": f(P[g, g]),
            "A": f(2 * P[g, g] / (P[0, 0] - P[0, 1])),
        }
    if nv == 3:
        return {
            "Ex": f(1 / S[0, 0]),
            "Ey": f(1 / S[1, 1]),
            "nu_xy": f(-S[0, 1] / S[0, 0]),
            "Gxy": f(1 / S[2, 2]),
        }
    return {
        "Ex": f(1 / S[0, 0]),
        "Ey": f(1 / S[1, 1]),
        "Ez": f(1 / S[2, 2]),
        "nu_xy": f(-S[0, 1] / S[0, 0]),
        "nu_xz": f(-S[0, 2] / S[0, 0]),
        "nu_yz": f(-S[1, 2] / S[1, 1]),
        "Gyz": f(1 / S[3, 3]),
        "Gxz": f(1 / S[4, 4]),
        "Gxy": f(1 / S[5, 5]),
    }


def symmetry_fits(C, tol: float = 1e-6) -> dict:
    """Projections of ``C`` onto every symmetry class, as plain dicts (for JSON), and
    ``"class"``: the most symmetric class within relative distance ``tol`` (``"anisotropic"``
    when none is).

    Examples
    --------
    >>> from torchfem.materials import Cubic
    >>> symmetry_fits(Cubic(1.0, 0.3, 0.2).voigt(3)[0])["class"]
    'cubic'
    """
    fits = {k: fit_symmetry(C, k) for k in SYMMETRY_CLASSES}
    out: dict = {k: f.as_dict() for k, f in fits.items()}
    out["class"] = next((k for k in SYMMETRY_CLASSES if fits[k].error <= tol), "anisotropic")
    return out
