"""Interleaved planes in 3D (Martínez et al. 2015 §5.3): two vertical planks, one cell thick,
crossing in a "+" and solved as ONE 3D problem.

Plank A lies in the x–z plane at the middle row ``iy = m`` of an (n, n, h) hex grid, plank B in
the y–z plane at the middle column ``ix = m`` (``m = n // 2``); they share the column of cells
``(m, m, iz)`` where they cross. The finite-element model is the hex :class:`~torchfem.Mesh` of
the union of both planks (``2 n h − h`` cells) in one :class:`~designs.domain.DesignDomain`, one
design variable per hex, so a shared cell is one variable seen by both planks. The compliance is
the 3D one (SIMP), bounded by ``α C_opt`` with C_opt from the compliance design on the same
domain; the appearance energy is the sum of the 2D energies (eq. 2) of each plank's density
image, an (n, h) image indexed ``[i, iz]`` along the plank. A shared cell's derivative is the
sum of both planks' derivatives there, which is how "pattern features flow from one plane to
another". :func:`designs.appearance.run` runs it with the level loop of the 2D problems, on
one resolution level.

The scenario is a small table: the four bottom ends of the planks are clamped and a downward
load is spread over every top node.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import torch
from pydantic import Field

from torchfem import Elasticity, Grid, Isotropic, Mesh
from torchfem.errors import TorchFEMError

from ..config import (
    Config,
    Fraction,
    PoissonRatio,
    PositiveFloat,
    Seed,
)
from ..domain import DesignDomain
from .levels import exemplar_of

__all__ = ["PlanesLevel", "PlanesProblem"]


@dataclass
class PlanesProblem(Config):
    """Two crossing vertical planks of a table (Martínez et al. 2015 §5.3, Figs. 9 and 13).

    Attributes
    ----------
    name : label of the problem.
    n : cells along each plank (odd, >= 5, so the planks cross at the middle cell).
    height : cells along z (>= 2).
    load : total downward force on the top nodes (unit cells).
    volfrac : upper bound on the volume fraction of the planks' cells.
    vmin : lower bound on it.
    E0 : Young's modulus of the solid.
    E_min : Young's modulus of void.
    nu : Poisson's ratio.
    penal : SIMP penalization p.
    rmin : radius of the sensitivity filter of the C_opt run, in cells.
    top_solid : the top layer of cells is passive solid (the table top the load rests on).
    exemplar : plank A's pattern: a procedural name or an image file.
    exemplar_b : plank B's pattern (default: plank A's).
    exemplar_size : width and height in pixels of a procedural exemplar.
    exemplar_feature : feature size in pixels of a procedural exemplar.
    exemplar_invert : swap solid and void of the exemplars.
    exemplar_seed : seed of a procedural exemplar.
    """

    name: str = "planes"
    n: Annotated[int, Field(ge=5)] = 21
    height: Annotated[int, Field(ge=2)] = 14
    load: PositiveFloat = 1.0
    volfrac: Fraction = 0.4
    vmin: Annotated[float, Field(ge=0, lt=1)] = 0.0
    E0: PositiveFloat = 1.0
    E_min: PositiveFloat = 1e-9
    nu: PoissonRatio = 0.3
    penal: Annotated[float, Field(ge=1, le=10)] = 3.0
    rmin: PositiveFloat = 1.5
    top_solid: bool = True
    exemplar: Annotated[str, Field(min_length=1)] = "cells"
    exemplar_b: Annotated[str, Field(min_length=1)] | None = None
    exemplar_size: Annotated[int, Field(ge=4, le=8192)] = 200
    exemplar_feature: Annotated[float, Field(gt=1)] = 20.0
    exemplar_invert: bool = False
    exemplar_seed: Seed = 0

    def check(self) -> None:
        if self.n % 2 == 0:
            raise TorchFEMError(
                f"n must be an odd integer >= 5 (planks cross mid-way), got {self.n}"
            )
        if self.vmin >= self.volfrac:
            raise TorchFEMError(
                f"vmin ({self.vmin}) must not exceed (nor equal) volfrac ({self.volfrac})"
            )
        if self.E_min >= self.E0:
            raise TorchFEMError(f"need E_min < E0, got {self.E_min}, {self.E0}")

    @property
    def exemplars(self) -> list[str]:
        """Plank A's and plank B's exemplar."""
        return [self.exemplar, self.exemplar_b or self.exemplar]


class PlanesLevel:
    """The FE model of the crossing planks, its design domains and the plank images.

    Attributes
    ----------
    mesh : hex Mesh of the union of both planks, ``n_cells = 2 n h − h`` cells.
    elasticity : :class:`torchfem.Elasticity` on ``mesh`` (bottom ends clamped, top loaded).
    domain, copt : the design domains of the appearance phase (``settings.filter``) and of the
        C_opt phase (Sigmund's sensitivity filter), on the same FE model.
    image_cells : two (n·h,) long tensors: the mesh cell of every pixel of plank A's and plank
        B's image, (n, h) in C order ``[i, iz]``.
    image_shapes : both (n, h).
    shared : (h,) long, the mesh cells of the crossing column (in both images).
    cell_index : (n, n, h) long, the mesh cell of every cell of the enclosing grid, −1 outside.
    """

    def __init__(self, problem: PlanesProblem, settings, *, device=None):
        self.problem = p = problem
        n, h = p.n, p.height
        m = n // 2
        grid = Grid((n, n, h), device=device)
        dev = grid.device
        ix = torch.arange(n, device=dev)[:, None, None]
        iy = torch.arange(n, device=dev)[None, :, None]
        inside = ((iy == m) | (ix == m)).expand(n, n, h).reshape(-1)
        cells = torch.nonzero(inside).reshape(-1)
        whole = Mesh(grid.nodes, grid.cells[cells], grid.cell_type, validate=False)
        self.mesh = whole.without_unused_nodes()
        index = torch.full((grid.n_cells,), -1, dtype=torch.long, device=dev)
        index[cells] = torch.arange(len(cells), device=dev)
        self.cell_index = index.reshape(n, n, h)
        self.image_cells = [
            self.cell_index[:, m, :].reshape(-1),
            self.cell_index[m, :, :].reshape(-1),
        ]
        self.image_shapes = [(n, h), (n, h)]
        self.shared = self.cell_index[m, m, :].clone()
        self.elasticity = self._elasticity(backend=settings.backend)
        self.domain = self._domain(settings.filter)
        self.copt = self._domain("sensitivity")

    def _elasticity(self, backend) -> Elasticity:
        p, mesh = self.problem, self.mesh
        n, h = p.n, p.height
        fe = Elasticity(mesh, Isotropic(E=1.0, nu=p.nu), backend=backend)
        x, y, z = mesh.nodes.unbind(1)
        eps = 1e-9
        ends = (x < 1 + eps) | (x > n - 1 - eps) | (y < 1 + eps) | (y > n - 1 - eps)
        fe.fix(torch.nonzero((z < eps) & ends).reshape(-1), dofs="xyz")
        top = torch.nonzero(z > h - eps).reshape(-1)
        fe.add_force(top, force=[0.0, 0.0, -p.load], total=True)
        fe.check_constraints()
        return fe

    def _domain(self, filter: str) -> DesignDomain:
        p, mesh = self.problem, self.mesh
        top = mesh.centroids()[:, 2] > p.height - 1
        fixed = torch.full((mesh.n_cells,), float("nan"), dtype=mesh.dtype, device=mesh.device)
        if p.top_solid:
            fixed[top] = 1.0
        return DesignDomain(
            self.elasticity, fixed=fixed, interpolation="simp", penal=p.penal, E0=p.E0,
            E_min=p.E_min, filter=filter, rmin=p.rmin, volfrac=p.volfrac, vmin=p.vmin,
        )  # fmt: skip

    @property
    def n_cells(self) -> int:
        return self.mesh.n_cells

    def images(self, x: torch.Tensor) -> list[torch.Tensor]:
        """Plank A's and plank B's density images, each (n, h) indexed ``[i, iz]``, from a
        field ``x`` (n_cells,)."""
        return [x[c].reshape(self.image_shapes[0]) for c in self.image_cells]

    def field(self, x: torch.Tensor) -> torch.Tensor:
        """The density as a result holds it, one value per mesh cell (n_cells,)."""
        return x.reshape(-1)

    def volume_field(self, x: torch.Tensor) -> torch.Tensor:
        """Densities on the enclosing (n, n, h) grid, 0 outside the planks."""
        return torch.cat([x, x.new_zeros(1)])[self.cell_index]

    def anchors(self) -> torch.Tensor:
        """Cells touching a support or a loaded node, or passive solid, (n_cells,) bool."""
        return self.domain.anchors() | self.domain.passive_solid

    def exemplars(self, settings, device) -> list[torch.Tensor]:
        """Plank A's and plank B's exemplar (float64 on ``device``), checked against the
        neighbourhood size."""
        N = 2 * settings.delta + 1
        out = []
        for spec in self.problem.exemplars:
            ex = exemplar_of(self.problem, spec).to(device=device, dtype=torch.float64)
            if min(ex.shape) < N:
                raise TorchFEMError(
                    f"exemplar {ex.shape[0]}x{ex.shape[1]} is smaller than the {N}x{N} "
                    "neighbourhood; use a larger exemplar or a smaller delta"
                )
            out.append(ex)
        return out
