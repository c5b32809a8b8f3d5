"""One resolution level of a problem: the grid, the FE model, the design-variable map and the
compliance and volume as torch functions of the design variables.

Design variables are the free cells of one symmetry representative: passive cells are outside
the design vector (fixed to 0 or 1) and, with ``symmetry="x"``, mirrored cells share a variable.
Every function of the full field is divided by the number of symmetric copies ``S`` so that its
gradient with respect to the shared variable is the average of the copies' gradients, the
symmetry reduction of Kosaka & Swan (1999) (paper 001 §5.2), with values and gradients that
stay consistent for GCMMA's conservativeness checks.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from torchfem import Elasticity, Grid, Isotropic
from torchfem.errors import TorchFEMError
from torchfem.filters import SensitivityFilter
from torchfem.interpolation import pedersen, simp

from .problem import AppearanceProblem

__all__ = ["LevelModel", "level_shapes"]


def level_shapes(nelx: int, nely: int, levels: int, symmetric: bool = False):
    """Grid shapes from coarsest to finest, halving per level (raises if not divisible)."""
    if levels < 1:
        raise TorchFEMError(f"levels must be >= 1, got {levels}")
    f = 2 ** (levels - 1)
    fx = 2 * f if symmetric else f
    if nelx % fx or nely % f:
        raise TorchFEMError(
            f"with {levels} resolution levels nelx must be a multiple of {fx} and nely of {f} "
            f"(got {nelx}x{nely})"
        )
    return [(nelx // 2 ** (levels - 1 - k), nely // 2 ** (levels - 1 - k)) for k in range(levels)]


class LevelModel:
    """The problem discretized on an (nx, ny) grid spanning the finest grid's domain.

    Parameters
    ----------
    problem : the scenario.
    shape : (nx, ny) cells at this level; the cell size is ``problem.nelx / nx``.
    device : torch device.
    backend : linear solver backend for :meth:`torchfem.Elasticity.solve`.
    """

    def __init__(self, problem: AppearanceProblem, shape, *, device=None, backend="auto"):
        self.problem = problem
        self.shape = tuple(int(s) for s in shape)
        nx, ny = self.shape
        self.h = problem.nelx / nx
        if abs(problem.nely / ny - self.h) > 1e-12:
            raise TorchFEMError(f"level shape {shape} does not keep square cells")
        self.grid = Grid(self.shape, cell_size=self.h, device=device)
        self.device = self.grid.device
        L = (float(problem.nelx), float(problem.nely))
        self.fe = Elasticity(
            self.grid, Isotropic(E=1.0, nu=problem.nu), plane="stress", backend=backend
        )
        for box, dofs in problem.supports:
            self.fe.fix(self._box_nodes(box, L), dofs=dofs)
        self.external = torch.zeros(self.grid.n_dofs, dtype=self.grid.dtype, device=self.device)
        for box, force in problem.loads:
            nodes = self._box_nodes(box, L)
            f = torch.tensor(force, dtype=self.grid.dtype, device=self.device) / len(nodes)
            self.external.view(-1, 2).index_add_(0, nodes, f.expand(len(nodes), 2))
        self._passive_masks(L)
        self._design_map()
        self.sens = SensitivityFilter(self.grid, problem.rmin * self.h)
        self.fe.check_constraints()

    # ------------------------------------------------------------------ discretization
    def _box_nodes(self, box, L):
        (x0, y0), (x1, y1) = box
        t = 0.5 * self.h + 1e-9  # half a cell: a thin box always catches the nearest nodes
        lo = [x0 * L[0] - t, y0 * L[1] - t]
        hi = [x1 * L[0] + t, y1 * L[1] + t]
        nodes = self.grid.select_nodes(box=(lo, hi), tol=0.0)
        if len(nodes) == 0:
            raise TorchFEMError(f"box {box} selects no nodes on the {self.shape} grid")
        return nodes

    def _cells_in(self, boxes, L):
        """Cells that overlap a box (so thin passive strips survive on coarse levels)."""
        mask = torch.zeros(self.grid.n_cells, dtype=torch.bool, device=self.device)
        c = self.grid.centroids()
        lo, hi = c - 0.5 * self.h, c + 0.5 * self.h
        tol = 1e-9 * self.h
        for (x0, y0), (x1, y1) in boxes:
            mask |= (
                (lo[:, 0] < x1 * L[0] - tol)
                & (hi[:, 0] > x0 * L[0] + tol)
                & (lo[:, 1] < y1 * L[1] - tol)
                & (hi[:, 1] > y0 * L[1] + tol)
            )
        return mask

    def _passive_masks(self, L):
        self.passive_solid = self._cells_in(self.problem.passive_solid, L)
        self.passive_void = self._cells_in(self.problem.passive_void, L) & ~self.passive_solid

    def _design_map(self):
        nx, ny = self.shape
        ix = torch.arange(nx, device=self.device)[:, None].expand(nx, ny)
        iy = torch.arange(ny, device=self.device)[None, :].expand(nx, ny)
        self.copies = 1
        if self.problem.symmetry == "x":
            ix = torch.minimum(ix, nx - 1 - ix)
            self.copies = 2
        rep = (ix * ny + iy).reshape(-1)  # representative cell of every cell
        passive = self.passive_solid | self.passive_void
        # a representative is passive when any of its copies is: the map stays symmetric
        zeros = torch.zeros(len(rep), dtype=self.grid.dtype, device=self.device)
        rep_passive = zeros.index_add(0, rep, passive.to(zeros.dtype)) > 0
        rep_solid = zeros.index_add(0, rep, self.passive_solid.to(zeros.dtype)) > 0
        free_rep = (rep == torch.arange(len(rep), device=self.device)) & ~rep_passive
        self.design_cells = torch.nonzero(free_rep).reshape(-1)
        n = len(self.design_cells)
        if n == 0:
            raise TorchFEMError("every cell is passive: nothing left to design")
        var_of = torch.full((len(rep),), -1, dtype=torch.long, device=self.device)
        var_of[self.design_cells] = torch.arange(n, device=self.device)
        slot = var_of[rep]
        slot = torch.where(rep_solid[rep], n + 1, torch.where(slot < 0, n, slot))
        self.slot = slot  # index into cat(x_design, [0, 1])
        self.n_design = n

    # ------------------------------------------------------------------ fields
    def full(self, xd: torch.Tensor) -> torch.Tensor:
        """Densities of every cell (n_cells,) from the design vector (n_design,)."""
        fixed = torch.tensor([0.0, 1.0], dtype=xd.dtype, device=xd.device)
        return torch.cat([xd, fixed])[self.slot]

    def design(self, x_full: torch.Tensor) -> torch.Tensor:
        """The design vector of a full field (averaging mirrored copies)."""
        x = x_full.reshape(-1)
        if self.copies == 1:
            return x[self.design_cells].clone()
        nx, ny = self.shape
        mirrored = x.reshape(nx, ny).flip(0).reshape(-1)
        return (0.5 * (x + mirrored))[self.design_cells]

    def upsample(self, x_full_coarse: torch.Tensor, coarse_shape) -> torch.Tensor:
        """Bilinear upsampling of a coarser level's full field to this level, (n_cells,)."""
        x = x_full_coarse.reshape(1, 1, *coarse_shape)
        up = F.interpolate(x, size=self.shape, mode="bilinear", align_corners=False)
        return up.reshape(-1).clamp(0, 1)

    # ------------------------------------------------------------------ physics
    def forces(self, x_full: torch.Tensor) -> torch.Tensor:
        """External loads plus self-weight (paper §5.1): ``q_y = −g Σ_e x_e m_e / 4`` per node,
        with ``m_e`` the cell area (unit density and thickness); (n_dofs,)."""
        g = self.problem.self_weight
        if g == 0:
            return self.external
        share = (x_full * (g * self.h * self.h / 4.0))[:, None].expand(-1, 4).reshape(-1)
        qy = torch.zeros(self.grid.n_nodes, dtype=x_full.dtype, device=x_full.device)
        qy = qy.index_add(0, self.grid.cells.reshape(-1), share)
        sw = torch.stack([torch.zeros_like(qy), -qy], dim=1).reshape(-1)
        return self.external + sw

    def stiffness(self, x_full: torch.Tensor) -> torch.Tensor:
        p = self.problem
        if p.self_weight > 0:
            return pedersen(x_full, p.penal, p.mu, E0=p.E0, E_min=p.E_min)
        return simp(x_full, p.penal, E0=p.E0, E_min=p.E_min)

    def compliance(self, x_full: torch.Tensor, filtered: bool = True) -> torch.Tensor:
        """Compliance ``fᵀu`` (scalar), with Sigmund's sensitivity filter on its gradient.

        The solve runs without autograd and is cached: GCMMA evaluates the accepted point of
        one step without gradients (its conservativeness check) and again with gradients at
        the start of the next, so the second evaluation costs no solve. With ``K u = f`` fixed,
        ``2 fᵀu − uᵀK(x)u`` has the value ``fᵀu`` and the gradient ``2 uᵀ∂f/∂x − uᵀ∂K/∂x u``,
        which is the compliance's (self-adjoint: the adjoint state is ``u`` itself).
        """
        xs = self.sens(x_full) if filtered else x_full
        E, f = self.stiffness(xs), self.forces(xs)
        u = self._displacements(E.detach(), f.detach())
        if not (torch.is_grad_enabled() and (E.requires_grad or f.requires_grad)):
            return (f.detach() * u).sum()
        ue = u[self.grid.cell_dofs]  # (n_cells, 8)
        energy = ((ue @ self._k0) * ue).sum(1)  # u_eᵀ K0 u_e per cell
        return 2 * (f * u).sum() - (E * energy).sum()

    def _displacements(self, E: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
        """Nodal displacements (n_dofs,) for stiffness scales E and loads f, cached."""
        cache = getattr(self, "_cache", None)
        if cache is not None and torch.equal(cache[0], E) and torch.equal(cache[1], f):
            return cache[2]
        with torch.no_grad():
            u = self.fe.solve(E, forces=f).u.reshape(-1)
        self._cache = (E.clone(), f.clone(), u)
        self.solves = getattr(self, "solves", 0) + 1
        return u

    @property
    def _k0(self) -> torch.Tensor:
        """The element stiffness matrix shared by every cell (8, 8)."""
        return self.fe.element_stiffness()[0]

    def volume(self, x_full: torch.Tensor) -> torch.Tensor:
        """Volume fraction of the whole domain (passive cells included)."""
        return x_full.mean()

    def volume_constraints(self, x_full: torch.Tensor) -> list[torch.Tensor]:
        """``V/vmax − 1 <= 0`` and, when ``vmin > 0``, ``1 − V/vmin <= 0`` (scaled by 1/S)."""
        p = self.problem
        V = self.volume(x_full)
        out = []
        if p.vmax < 1:
            out.append((V / p.vmax - 1) / self.copies)
        if p.vmin > 0:
            out.append((1 - V / p.vmin) / self.copies)
        return out
