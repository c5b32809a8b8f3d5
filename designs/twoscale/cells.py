"""Square-symmetric (2D cubic) voxel cells and their fast batched homogenization.

A cell of ``r × r`` voxels (r even) with the symmetry group of the square (D4: the reflections
``x → r−1−x``, ``y → r−1−y`` and the diagonal swap ``x ↔ y``) is determined by its fundamental
triangle, the ``(r/2)(r/2 + 1)/2`` voxels ``0 ≤ j ≤ i < r/2`` of one quadrant: 36 voxels for the
paper's 16² cells. Every cell built from a triangle is exactly cubic (C11 = C22, C13 = C23 = 0),
so the gamut's cubic constants are the tensor's, not a projection's.

:func:`homogenize_small` is :func:`torchfem.homogenization.homogenize` (same element, same
periodic numbering, same energy form and self-adjoint gradient) for batches of small 2D cells:
the systems of a chunk of cells are assembled dense and factorized by one batched Cholesky
(float64); cells symmetric under both mirrors solve on symmetry subspaces of a quarter of the
unknowns. At 16² and one thread that is as fast as ``homogenize``'s sparse direct solve per
cell (1.4–2.6 ms per D4 cell on 2 loaded cores), and on a loaded machine with the default
threads it stays 4× ahead (6–12 against 23–56 ms per cell: the sparse solver's threads
contend). The tests check it against ``homogenize`` cell by cell.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import torch
from scipy import ndimage

from torchfem.errors import TorchFEMError
from torchfem.homogenization import _element_matrix, _periodic_cell
from torchfem.linalg.autograd import once_differentiable

__all__ = [
    "connected",
    "corner_contacts",
    "cubic_constants",
    "expand",
    "homogenize_small",
    "n_triangle",
    "repair",
    "small_pores",
    "triangle_index",
    "triangle_of",
]

DENSE_MAX_VOXELS = 32 * 32  # dense batched Cholesky up to 32² voxels (2,046 unknowns)


def triangle_index(r: int) -> np.ndarray:
    """(r, r) int: the fundamental-triangle voxel of every voxel of a D4-symmetric r × r cell.

    Examples
    --------
    >>> t = triangle_index(4)
    >>> int(t.max()) + 1, bool((t == t.T).all()), bool((t == t[::-1]).all())
    (3, True, True)
    """
    if r < 2 or r % 2:
        raise TorchFEMError(f"a square-symmetric cell needs an even resolution >= 2, got {r}")
    i = np.arange(r)
    fold = np.minimum(i, r - 1 - i)  # 0 .. r/2 − 1, mirrored about the centre
    a = np.maximum(fold[:, None], fold[None, :])
    b = np.minimum(fold[:, None], fold[None, :])
    return a * (a + 1) // 2 + b


def n_triangle(r: int) -> int:
    """Number of free voxels of a D4-symmetric r × r cell."""
    h = r // 2
    return h * (h + 1) // 2


def expand(t, r: int):
    """Cells (b, r, r) from fundamental-triangle values ``t`` (b, n_triangle(r)); numpy or torch
    (differentiable: a gather)."""
    index = triangle_index(r)
    if isinstance(t, torch.Tensor):
        return t[:, torch.as_tensor(index, device=t.device)]
    return np.asarray(t)[:, index]


def triangle_of(cells) -> np.ndarray:
    """Fundamental-triangle values (b, n) of D4-symmetric cells (b, r, r) (numpy)."""
    cells = np.asarray(cells)
    r = cells.shape[-1]
    index = triangle_index(r).reshape(-1)
    first = np.zeros(n_triangle(r), dtype=np.int64)
    first[index[::-1]] = np.arange(r * r)[::-1]  # one voxel of each class
    return cells.reshape(len(cells), r * r)[:, first]


# ---------------------------------------------------------------------------- validity filters
def connected(cells) -> np.ndarray:
    """(b,) bool: the solid of each periodic cell (b, r, r) is one face-connected component that
    connects to its periodic neighbours along x and y (it carries load when tiled).

    Labels the 3 × 3 tiling: the solid is connected and percolates when the centre copy's solid
    lies in a single component of the tiling that also reaches the tiling's centre row and column
    copies beyond one period.
    """
    cells = np.asarray(cells, dtype=bool)
    out = np.zeros(len(cells), dtype=bool)
    for k, c in enumerate(cells):
        if not c.any():
            continue
        r = c.shape[0]
        tiled = np.tile(c, (3, 3))
        labels, _ = ndimage.label(tiled)  # face connectivity (4-neighbours in 2D)
        centre = labels[r : 2 * r, r : 2 * r][c]
        if not (centre == centre[0]).all():  # two pieces in one period
            continue
        mine = labels == centre[0]
        # the component reaches the left and right, bottom and top copies: it spans the period
        out[k] = bool(mine[:r, r:2 * r].any() and mine[2 * r :, r : 2 * r].any()
                      and mine[r : 2 * r, :r].any() and mine[r : 2 * r, 2 * r :].any())  # fmt: skip
    return out


def corner_contacts(cells) -> np.ndarray:
    """(b,) bool: some 2 × 2 periodic window of the cell is a diagonal pair (solid touching solid
    by a corner only). Bilinear voxels make such hinges artificially stiff, and they do not
    print; the void databases leave such cells out."""
    c = np.asarray(cells, dtype=bool)
    a, b = c, np.roll(c, -1, axis=1)
    d, e = np.roll(c, -1, axis=2), np.roll(np.roll(c, -1, axis=1), -1, axis=2)
    diag = (a & e & ~b & ~d) | (b & d & ~a & ~e)
    return diag.any(axis=(1, 2))


def small_pores(cells, min_size: int = 5) -> np.ndarray:
    """(b,) bool: the cell has a pore (a void component, periodic) of fewer than ``min_size``
    voxels. One bilinear element per voxel does not resolve such pores: 16² cells with
    single-voxel to 2 × 2 pores come out up to 7 % stiffer than the Hashin–Shtrikman bound of
    the continuum (refining such a cell 2× and 4× brings it back under), so the void databases
    leave them out."""
    cells = np.asarray(cells, dtype=bool)
    out = np.zeros(len(cells), dtype=bool)
    for k, c in enumerate(cells):
        if c.all():
            continue
        r = c.shape[0]
        labels, _ = ndimage.label(np.tile(~c, (3, 3)))
        sizes = np.bincount(labels.reshape(-1))
        out[k] = bool(sizes[np.unique(labels[r : 2 * r, r : 2 * r][~c])].min() < min_size)
    return out


def repair(cells, min_pore: int = 5) -> np.ndarray:
    """Cells (b, r, r) bool made printable where a small change does it: pores of fewer than
    ``min_pore`` voxels filled, both void voxels of every corner-only contact filled, and solid
    pieces that do not reach the periodic neighbours removed. Every rule is the same in every
    direction, so a D4-symmetric cell stays symmetric. The thresholded results of the
    continuous step and the perturbed cells of the stochastic one go through it; what is still
    invalid is then left out (:func:`connected`, :func:`corner_contacts`, :func:`small_pores`).
    """
    out = np.array(cells, dtype=bool)
    r = out.shape[1]
    for k, c in enumerate(out):
        for _ in range(3):  # filling may create a contact and the reverse: a few rounds
            labels, _ = ndimage.label(np.tile(~c, (3, 3)))
            sizes = np.bincount(labels.reshape(-1))
            centre = labels[r : 2 * r, r : 2 * r]
            c = c | ((sizes[centre] < min_pore) & ~c)
            a, b = c, np.roll(c, -1, axis=0)
            d, e = np.roll(c, -1, axis=1), np.roll(b, -1, axis=1)
            diag = (a & e & ~b & ~d) | (b & d & ~a & ~e)
            if not diag.any():
                break
            # the window at (i, j) covers (i, j), (i+1, j), (i, j+1), (i+1, j+1): fill all four
            fill = diag | np.roll(diag, 1, axis=0) | np.roll(diag, 1, axis=1)
            c = c | fill | np.roll(np.roll(diag, 1, axis=0), 1, axis=1)
        if c.any() and not c.all():
            labels, _ = ndimage.label(np.tile(c, (3, 3)))
            centre = labels[r : 2 * r, r : 2 * r]
            spans = [
                i for i in np.unique(centre[c])
                if (labels[:r, r : 2 * r] == i).any() and (labels[2 * r :, r : 2 * r] == i).any()
                and (labels[r : 2 * r, :r] == i).any() and (labels[r : 2 * r, 2 * r :] == i).any()
            ]  # fmt: skip
            c = np.isin(centre, spans) if spans else c
        out[k] = c
    return out


# ---------------------------------------------------------------------------- homogenization
def cubic_constants(C: torch.Tensor) -> torch.Tensor:
    """(b, 3) engineering constants ``E, nu, G`` of the square-symmetric part of 2D Voigt
    tensors C (b, 3, 3): E = 1/S11, ν = −S12/S11 (S = P⁻¹), G = C33, P the cubic projection
    (C11 and C22 averaged, the normal–shear couplings dropped), as
    :func:`torchfem.homogenization.fit_symmetry` gives them. Differentiable.

    Examples
    --------
    >>> from torchfem.materials import Isotropic
    >>> [round(v, 12) for v in cubic_constants(Isotropic(2.0, 0.25).voigt(2))[0].tolist()]
    [2.0, 0.25, 0.8]
    """
    c11 = 0.5 * (C[:, 0, 0] + C[:, 1, 1])
    c12 = 0.5 * (C[:, 0, 1] + C[:, 1, 0])
    return torch.stack([(c11 - c12) * (c11 + c12) / c11, c12 / c11, C[:, 2, 2]], dim=1)


def homogenize_small(
    modulus, nu: float = 0.3, plane: str = "stress", chunk: int = 128
) -> torch.Tensor:
    """Homogenized Voigt tensors (b, 3, 3) of small periodic 2D cells of per-voxel moduli.

    Parameters
    ----------
    modulus : (b, r_x, r_y) positive Young's moduli of the voxels, indexed ``[ix, iy]`` (all
        voxels share ``nu``); a float64 tensor that requires grad gets gradients (the
        self-adjoint energy form: no extra solve).
    nu, plane : Poisson's ratio and the 2D assumption, as in
        :func:`~torchfem.homogenization.homogenize`.
    chunk : cells factorized together (memory about chunk · (2 r_x r_y)² · 8 bytes, a
        sixteenth of it for mirror-symmetric cells).

    Returns
    -------
    C : (b, 3, 3), Voigt (xx, yy, xy), engineering shear; equal to
        ``homogenize(cells, E=1, scale=modulus)`` to round-off.

    Examples
    --------
    >>> from torchfem.homogenization import homogenize
    >>> gen = torch.Generator().manual_seed(0)
    >>> m = 1e-3 + torch.rand(3, 8, 8, dtype=torch.float64, generator=gen)
    >>> C = homogenize_small(m)
    >>> ref = homogenize(torch.ones(3, 8, 8, dtype=torch.float64), scale=m, dim=2)
    >>> bool(torch.allclose(C, ref, rtol=1e-9))
    True
    """
    s = torch.as_tensor(modulus)
    if not torch.is_floating_point(s):
        s = s.double()
    if s.dim() != 3 or min(s.shape[1:]) < 2:
        raise TorchFEMError(f"modulus must be (b, r_x, r_y) with r >= 2, got {tuple(s.shape)}")
    shape = tuple(s.shape[1:])
    if shape[0] * shape[1] > DENSE_MAX_VOXELS:
        raise TorchFEMError(
            f"homogenize_small factorizes dense systems, up to {DENSE_MAX_VOXELS} voxels per "
            f"cell; use torchfem.homogenization.homogenize for {shape}"
        )
    if not torch.isfinite(s.detach()).all() or (s.detach() <= 0).any():
        raise TorchFEMError("moduli must be positive and finite in every voxel")
    cell = _periodic_cell(shape, s.dtype, str(s.device))
    K0 = _element_matrix(shape, float(nu), plane, s.dtype, str(s.device))
    d = s.detach()
    mirrored = bool((d == d.flip(1)).all() and (d == d.flip(2)).all())
    solve = _MirrorSolve(shape, K0, cell) if mirrored else _DenseSolve(K0, cell)
    flat = s.reshape(len(s), shape[0] * shape[1])
    out = [_Homogenize.apply(part, K0, cell, solve) for part in flat.split(chunk)]
    return torch.cat(out) if out else s.new_zeros(0, 3, 3)


class _DenseSolve:
    """The periodic unit-strain solutions χ (b, n_dofs, 3) by dense assembly and a batched
    Cholesky on the free dofs (node 0 fixed: the periodic rigid translations removed)."""

    def __init__(self, K0, cell):
        dofs = cell.cell_dofs
        n = cell.n_dofs
        self.pair = (dofs[:, :, None] * n + dofs[:, None, :]).reshape(-1)
        self.K0, self.cell = K0, cell

    def __call__(self, s, F):
        b, n, d = len(s), self.cell.n_dofs, self.cell.dim
        values = (s[:, :, None] * self.K0.reshape(1, 1, -1)).reshape(b, -1)
        K = s.new_zeros(b, n * n).index_add_(1, self.pair, values).reshape(b, n, n)
        L = _cholesky(K[:, d:, d:])
        return torch.cat([s.new_zeros(b, d, 3), torch.cholesky_solve(F[:, d:], L)], dim=1)


class _MirrorSolve:
    """χ of cells symmetric under both mirrors ``x → −x`` and ``y → −y`` (every D4 cell): each
    unit-strain solution lies in a subspace of fields with that symmetry (the normal strains'
    u_x odd in x and even in y, u_y the reverse; the shear's the other way round), a quarter of
    the unknowns and free of translations. Two batched Cholesky factorizations of about
    n_dofs/4 unknowns (one for both normal strains, one for the shear) instead of one of n_dofs:
    about 30× fewer operations."""

    def __init__(self, shape, K0, cell):
        self.K0, self.cell = K0, cell
        self.parts = []
        device = K0.device
        dofs = cell.cell_dofs
        kd = dofs.shape[1]
        for case, columns in (("normal", [0, 1]), ("shear", [2])):
            var, sign, n_red = _mirror_subspace(shape, case)
            var = torch.as_tensor(var, device=device)
            sign = torch.as_tensor(sign, dtype=K0.dtype, device=device)
            R, S = var[dofs], sign[dofs]  # (n_el, kd)
            ok = (R[:, :, None] >= 0) & (R[:, None, :] >= 0)
            e, a, c = torch.nonzero(ok, as_tuple=True)
            pair = R[e, a] * n_red + R[e, c]
            coef = S[e, a] * S[e, c] * K0[a, c]
            used = torch.nonzero(var >= 0).reshape(-1)
            self.parts.append((columns, var, sign, n_red, pair, e, coef, used))
        del kd

    def __call__(self, s, F):
        b = len(s)
        chi = s.new_zeros(b, self.cell.n_dofs, 3)
        for columns, var, sign, n_red, pair, e, coef, used in self.parts:
            K = s.new_zeros(b, n_red * n_red).index_add_(1, pair, s[:, e] * coef)
            Fr = s.new_zeros(b, n_red, len(columns)).index_add_(
                1, var[used], F[:, used][:, :, columns] * sign[used, None]
            )
            xr = torch.cholesky_solve(Fr, _cholesky(K.reshape(b, n_red, n_red)))
            chi[:, used[:, None], torch.tensor(columns)] = xr[:, var[used]] * sign[used, None]
        return chi


def _cholesky(K):
    L, info = torch.linalg.cholesky_ex(K)
    if bool((info > 0).any()):
        raise TorchFEMError("a cell's periodic stiffness matrix is not positive definite")
    return L


@lru_cache(maxsize=8)
def _mirror_subspace(shape, case: str):
    """For each periodic dof (node ix·r_y + iy, component c): the reduced unknown it equals up
    to a sign (−1 where the symmetry forces it to zero), that sign, and the number of reduced
    unknowns. u_c(X) = χ_c(g) u_c(gX) for the four mirror combinations g, χ_c(g) = g_c (normal
    strains) or g_(1−c) (shear)."""
    rx, ry = shape
    ix, iy = np.divmod(np.arange(rx * ry), ry)
    var = np.full(2 * rx * ry, -1, dtype=np.int64)
    sign = np.zeros(2 * rx * ry)
    reps: dict = {}
    for node in range(rx * ry):
        for c in range(2):
            images = []
            for gx, gy in ((1, 1), (-1, 1), (1, -1), (-1, -1)):
                other = ((gx * ix[node]) % rx) * ry + (gy * iy[node]) % ry
                chi = (gx, gy)[c] if case == "normal" else (gx, gy)[1 - c]
                images.append((other, chi))
            rep = min(o for o, _ in images)
            signs = {chi for o, chi in images if o == rep}
            fixed = {chi for o, chi in images if o == node}
            if len(signs) > 1 or -1 in fixed:
                continue  # the symmetry forces this component to zero
            key = (rep, c)
            if key not in reps:
                reps[key] = len(reps)
            var[2 * node + c] = reps[key]
            sign[2 * node + c] = signs.pop()
    return var, sign, len(reps)


class _Homogenize(torch.autograd.Function):
    """C_H(s) of a chunk of cells with K(s) = Σ_e s_e K0 by a batched solver; the per-voxel
    energies M_e are kept for the backward ∂C_ij/∂s_e = (M_e)_ij (self-adjoint)."""

    @staticmethod
    def forward(ctx, s, K0, cell, solve):
        b, n_el = s.shape
        dofs = cell.cell_dofs  # (n_el, kd)
        f0 = K0 @ cell.chi0  # (kd, 3)
        F = s.new_zeros(b, cell.n_dofs, 3).index_add_(
            1, dofs.reshape(-1), (s[:, :, None, None] * f0).reshape(b, -1, 3)
        )
        a = cell.chi0 - solve(s, F)[:, dofs]  # (b, n_el, kd, 3)
        M = a.transpose(-1, -2) @ (K0 @ a)  # (b, n_el, 3, 3)
        M = 0.5 * (M + M.transpose(-1, -2))
        if ctx.needs_input_grad[0]:
            ctx.save_for_backward(M)
        return torch.einsum("be,beij->bij", s, M)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_C):
        (M,) = ctx.saved_tensors
        return torch.einsum("beij,bij->be", M, grad_C), None, None, None
