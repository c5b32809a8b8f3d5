"""One resolution level of a 2D problem: its grid and FE model, and the design domains of the
C_opt phase and of the appearance phase (:class:`designs.domain.DesignDomain`), with the images
the appearance energy sees and the maps between levels.

Every level spans the finest grid's domain: the cell size is ``nelx / nx``. Boxes are in unit
coordinates; a support or load box catches the nodes within half a cell of it and a passive box
the cells it overlaps, so thin boxes survive on the coarse levels.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from torchfem import Elasticity, Grid, Isotropic
from torchfem.errors import TorchFEMError

from ..domain import DesignDomain
from .exemplars import downsample_exemplar, make_exemplar
from .problem import Problem, Settings

__all__ = ["GridLevel", "level_exemplars", "level_shapes"]


def level_shapes(shape, levels: int, symmetry=()) -> list[tuple[int, int]]:
    """Grid shapes from coarsest to finest, halving per level; a mirrored axis needs an even
    count on every level (raises if the sizes do not divide)."""
    if levels < 1:
        raise TorchFEMError(f"levels must be >= 1, got {levels}")
    f = 2 ** (levels - 1)
    need = [2 * f if axis in symmetry else f for axis in "xy"]
    nelx, nely = shape
    if nelx % need[0] or nely % need[1]:
        raise TorchFEMError(
            f"with {levels} resolution levels nelx must be a multiple of {need[0]} and nely of "
            f"{need[1]} (got {nelx}x{nely})"
        )
    return [(nelx // 2 ** (levels - 1 - k), nely // 2 ** (levels - 1 - k)) for k in range(levels)]


def level_exemplars(problem, settings: Settings, device) -> tuple[torch.Tensor, list]:
    """The problem's exemplar (float64 on ``device``) and its downsampling for every level,
    coarsest first; raises when a level's exemplar is smaller than the neighbourhood."""
    ex = exemplar_of(problem, problem.exemplar).to(device=device, dtype=torch.float64)
    N = 2 * settings.delta + 1
    out = []
    for k in range(settings.levels):
        f = 2 ** (settings.levels - 1 - k)
        e = downsample_exemplar(ex, f)
        if min(e.shape) < N:
            raise TorchFEMError(
                f"exemplar {ex.shape[0]}x{ex.shape[1]} downsampled to {e.shape[0]}x{e.shape[1]} "
                f"at resolution level {k} is smaller than the {N}x{N} neighbourhood; use an "
                f"exemplar of at least {N * f}x{N * f} pixels, a smaller delta or fewer levels"
            )
        out.append(e)
    return ex, out


def exemplar_of(problem, spec: str) -> torch.Tensor:
    """The exemplar ``spec`` (a procedural name or an image path) with the problem's size,
    feature size, seed and inversion."""
    size = (problem.exemplar_size, problem.exemplar_size)
    return make_exemplar(
        spec,
        size=size,
        seed=problem.exemplar_seed,
        invert=problem.exemplar_invert,
        feature=problem.exemplar_feature,
    )


class GridLevel:
    """The problem discretized on an (nx, ny) grid.

    Attributes
    ----------
    shape, h : cells per axis and the cell size (``nelx / nx``).
    grid, elasticity : the grid and its FE model (plane stress, E = 1: the law scales it).
    domain : the appearance phase's design domain (``settings.filter`` on the compliance).
    copt : the C_opt phase's design domain on the same FE model (Sigmund's sensitivity filter,
        except under self-weight, where the filtered SIMP diverges).
    image_shapes : the shapes of the images the appearance energy sees (one: the grid).
    """

    def __init__(self, problem: Problem, shape, settings: Settings, *, device=None):
        self.problem = p = problem
        self.shape = tuple(int(s) for s in shape)
        nx, ny = self.shape
        self.h = p.nelx / nx
        if abs(p.nely / ny - self.h) > 1e-12:
            raise TorchFEMError(f"level shape {shape} does not keep square cells")
        self.grid = Grid(self.shape, cell_size=self.h, device=device)
        self.elasticity = fe = Elasticity(
            self.grid, Isotropic(E=1.0, nu=p.nu), plane="stress", backend=settings.backend
        )
        for s in p.supports:
            fe.fix(self._box_nodes(s.box), dofs=s.dofs)
        for ld in p.loads:
            fe.add_force(self._box_nodes(ld.box), force=ld.force, total=True)
        fe.check_constraints()
        self.image_shapes = [self.shape]
        self.domain = self._domain(settings.filter)
        self.copt = self._domain("none" if p.self_weight > 0 else "sensitivity")

    def _domain(self, filter: str) -> DesignDomain:
        p = self.problem
        return DesignDomain(
            self.elasticity,
            fixed=self._fixed(),
            symmetry=p.symmetry,
            interpolation="pedersen" if p.self_weight > 0 else "simp",
            penal=p.penal,
            E0=p.E0,
            E_min=p.E_min,
            pedersen_mu=p.pedersen_mu,
            filter=filter,
            rmin=p.rmin * self.h,
            self_weight=p.self_weight,
            volfrac=p.volfrac,
            vmin=p.vmin,
        )

    # ------------------------------------------------------------------ discretization
    def _box_nodes(self, box) -> torch.Tensor:
        (x0, y0), (x1, y1) = box
        L = (float(self.problem.nelx), float(self.problem.nely))
        t = 0.5 * self.h + 1e-9  # half a cell: a thin box always catches the nearest nodes
        lo = [x0 * L[0] - t, y0 * L[1] - t]
        hi = [x1 * L[0] + t, y1 * L[1] + t]
        nodes = self.grid.select_nodes(box=(lo, hi), tol=0.0)
        if len(nodes) == 0:
            raise TorchFEMError(f"box {box} selects no nodes on the {self.shape} grid")
        return nodes

    def _overlapping(self, box) -> torch.Tensor:
        """Cells that overlap ``box`` (more than round-off), (n_cells,) bool."""
        (x0, y0), (x1, y1) = box
        L = (float(self.problem.nelx), float(self.problem.nely))
        c = self.grid.centroids()
        lo, hi = c - 0.5 * self.h, c + 0.5 * self.h
        tol = 1e-9 * self.h
        return (
            (lo[:, 0] < x1 * L[0] - tol)
            & (hi[:, 0] > x0 * L[0] + tol)
            & (lo[:, 1] < y1 * L[1] - tol)
            & (hi[:, 1] > y0 * L[1] + tol)
        )

    def _fixed(self) -> torch.Tensor:
        """The passive density of every cell (the largest where regions overlap), NaN
        elsewhere."""
        grid = self.grid
        fixed = torch.full((grid.n_cells,), float("nan"), dtype=grid.dtype, device=grid.device)
        for region in self.problem.passive:
            cells = self._overlapping(region.box)
            value = torch.full_like(fixed, float(region.value))
            fixed = torch.where(cells, torch.fmax(fixed, value), fixed)
        return fixed

    # ------------------------------------------------------------------ fields
    def images(self, x_full: torch.Tensor) -> list[torch.Tensor]:
        """The field as the appearance energy sees it: one (nx, ny) image ``[ix, iy]``."""
        return [x_full.reshape(self.shape)]

    def field(self, x_full: torch.Tensor) -> torch.Tensor:
        """The density as a result holds it, (nx, ny)."""
        return x_full.reshape(self.shape)

    def upsample(self, x_full_coarse: torch.Tensor, coarse: GridLevel) -> torch.Tensor:
        """Bilinear upsampling of a coarser level's field to this level, (n_cells,)."""
        x = x_full_coarse.reshape(1, 1, *coarse.shape)
        up = F.interpolate(x, size=self.shape, mode="bilinear", align_corners=False)
        return up.reshape(-1).clamp(0, 1)

    def anchors(self) -> torch.Tensor:
        """Cells touching a support or a load, and the passive solid: what a fabricated piece
        keeps, (n_cells,) bool."""
        return self.domain.anchors() | self.domain.passive_solid
