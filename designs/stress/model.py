"""The design domain of a stress :class:`Problem` and the stress functions of a design.

:class:`StressModel` is a :class:`designs.domain.DesignDomain` (grid, supports, loads, passive
and outside cells, SIMP, the polynomial density filter, the threshold projection) that also
gives each cell's solid von Mises stress at its centroid, ``σ_e = E0 C_1 B_0 u_e`` (C_1 the
material at unit modulus, B_0 the strain-displacement matrix at the centroid, shared by every
cell of the grid), and the relaxed ratio ``η(ρ_e) σ_e / σ_lim`` a stress design constrains.
Displacements come from :meth:`torchfem.Elasticity.solve`, whose backward is the adjoint solve,
so ``torch.autograd`` differentiates any function of the stresses in the densities.
"""

from __future__ import annotations

import math

import torch

from torchfem import Elasticity, Grid, Isotropic
from torchfem.filters import Heaviside
from torchfem.quantities import von_mises
from torchfem.stress import relaxation

from ..compliance.model import _cells, _fixed, _nodes
from ..domain import DesignDomain
from .problem import Problem


def _elasticity(p: Problem, grid: Grid, backend: str) -> Elasticity:
    """The FE model at unit modulus (the interpolation scales it) with supports and loads."""
    thickness = p.thickness if p.dim == 2 else None
    el = Elasticity(grid, Isotropic(E=1.0, nu=p.nu), thickness=thickness, backend=backend)
    for s in p.supports:
        el.fix(_nodes(s, grid, "supports"), dofs=s.dofs)
    for ld in p.loads:
        sel = _nodes(ld, grid, "loads")
        f = torch.as_tensor(ld.force, dtype=grid.dtype, device=grid.device)
        el.add_force(sel, force=f / len(sel) if ld.total else f)
    return el


def _outside(p: Problem, grid: Grid) -> torch.Tensor | None:
    if not p.outside:
        return None
    out = torch.zeros(grid.n_cells, dtype=torch.bool, device=grid.device)
    for region in p.outside:
        out[_cells(region, grid)] = True
    return out


def centroid_stress_operator(elasticity: Elasticity) -> torch.Tensor:
    """``C_1 B_0``: the solid stress of a cell per unit displacement of its dofs at its
    centroid, for the model's material — (n_voigt, kd) shared by every cell of a Grid with one
    material, (n_cells, n_voigt, kd) otherwise."""
    mesh, el = elasticity.mesh, elasticity.mesh.element
    coords = mesh.reference_cell() if isinstance(mesh, Grid) else mesh.cell_coords()
    dNdx, _, _ = el.gradients(coords, points=el.centroid)
    B = el.strain_displacement(dNdx)[:, 0]  # (1 | n_cells, nv, kd)
    DB = elasticity.voigt() @ B  # broadcasts one material or one cell over the other
    return DB[0] if DB.shape[0] == 1 else DB


def centroid_von_mises(elasticity: Elasticity, DB: torch.Tensor, u: torch.Tensor, E0=1.0):
    """Von Mises stress (n_cells,) of the solid (modulus ``E0``) at each cell's centroid for
    displacements ``u`` (n_dofs,), with ``DB`` from :func:`centroid_stress_operator`."""
    ue = u[elasticity.mesh.cell_dofs]  # (n_cells, kd)
    sigma = E0 * (ue @ DB.T if DB.dim() == 2 else torch.einsum("cvk,ck->cv", DB, ue))
    return von_mises(sigma, plane=elasticity.plane)


class StressModel(DesignDomain):
    """The design domain of a stress problem and the stresses of a design.

    Parameters
    ----------
    problem : the problem.
    device, dtype : where the tensors live (float64 by default).
    backend : linear solver backend.

    Attributes
    ----------
    problem, grid : the problem and its grid.
    DB : (n_voigt, kd) the solid stress of a cell per unit displacement of its dofs, at its
        centroid (unit modulus).
    """

    def __init__(self, problem: Problem, *, device=None, dtype=torch.float64, backend="auto"):
        p = problem
        grid = Grid(p.shape, cell_size=p.cell_size, dtype=dtype, device=device)
        projection = Heaviside(p.beta_start, p.eta, beta_max=p.beta_max, factor=2.0, every=1)
        super().__init__(
            _elasticity(p, grid, backend),
            fixed=_fixed(p, grid),
            outside=_outside(p, grid),
            penal=p.penal,
            E0=p.E0,
            E_min=p.E_min * p.E0,
            filter="density",
            rmin=p.rmin,
            filter_exponent=p.filter_exponent,
            projection=projection,
            volfrac=p.volfrac if p.formulation != "volume" else 1.0,
        )
        self.problem, self.grid = p, grid
        self.DB = centroid_stress_operator(self.elasticity)
        #: the cells whose stress is constrained: designed or passive solid, inside the domain
        self.stressed = self.inside & ~self.passive_void
        #: (n_cells,) the limit each cell's relaxed stress is held to: σ_lim, lowered around
        #: the cells where the thresholded design's stress exceeds σ_lim (:meth:`correct`)
        self.sigma_limit = torch.full_like(self.inside, p.sigma_allow, dtype=dtype)

    # ------------------------------------------------------------------ analysis
    def analyse(self, x: torch.Tensor) -> dict:
        """The state of design ``x`` (n_vars,): ``x_phys`` (n_cells,), ``E`` the stiffness
        scales, ``u`` (n_dofs,) and ``compliance``, differentiable in ``x``."""
        x_phys, x_fe = self.physical(x)
        E = self.stiffness(x_fe)
        sol = self.elasticity.solve(E, forces=self.external)
        self.solves += 1
        u = sol.u.reshape(-1)
        return {"x_phys": x_phys, "E": E, "u": u, "compliance": (self.external[0] * u).sum()}

    def solid_von_mises(self, u: torch.Tensor) -> torch.Tensor:
        """Von Mises stress (n_cells,) of the solid material at each cell's centroid."""
        return centroid_von_mises(self.elasticity, self.DB, u, self.problem.E0)

    def relaxation(self, x_phys: torch.Tensor, E: torch.Tensor) -> torch.Tensor:
        """η(ρ) (n_cells,) of the problem's relaxation; ``"stiffness"``: E(ρ)/E0."""
        p = self.problem
        if p.relaxation == "stiffness":
            return E / p.E0
        return relaxation(x_phys, p.relaxation, q=p.relaxation_q, eps=p.relaxation_eps)

    def stress_ratios(self, state: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """``(ratio, eta)`` over the stressed cells: the solid stress over the limit
        (:attr:`sigma_limit`) and the relaxation; the relaxed measure a design constrains is
        ``eta * ratio``."""
        vm = self.solid_von_mises(state["u"])[self.stressed]
        eta = self.relaxation(state["x_phys"], state["E"])[self.stressed]
        return vm / self.sigma_limit[self.stressed], eta

    # ------------------------------------------------------------------ check
    def correct(self, check: dict) -> int:
        """Lower the limits where the thresholded design (``check``, from :meth:`thresholded`)
        is over σ_lim: each such cell's limit, and its neighbours' within the filter radius (so
        a boundary that moves stays covered), is divided by its excess σ / σ_lim.
        The relaxed design hides stress in its grey boundary cells, which thresholding makes
        solid; this asks for material where that happens, and only there. Returns the number
        of cells whose limit fell."""
        excess = torch.nan_to_num(check["von_mises"], nan=0.0) / self.problem.sigma_allow
        excess = excess.clamp(min=1.0).reshape(1, 1, *self.grid.shape)
        F = torch.nn.functional
        pool = F.max_pool2d if self.grid.dim == 2 else F.max_pool3d
        reach = max(1, math.ceil(self.problem.rmin / min(self.grid.cell_size)))
        factor = pool(excess, kernel_size=2 * reach + 1, stride=1, padding=reach).reshape(-1)
        self.sigma_limit = self.sigma_limit / factor
        return int((factor > 1).sum())

    # ------------------------------------------------------------------ thresholded check
    def thresholded(self, x_phys: torch.Tensor, level: float) -> dict:
        """:func:`thresholded_stress` of this design."""
        return thresholded_stress(self, x_phys, level)

    def contour(self, x_phys: torch.Tensor, level: float) -> dict:
        """:func:`contour_stress` of this design."""
        return contour_stress(self, x_phys, level)


def thresholded_stress(domain: DesignDomain, x_phys: torch.Tensor, level: float = 0.5) -> dict:
    """The check of a density design by a fresh solve: the cells of ``x_phys`` (n_cells,)
    above ``level`` (inside the domain) solid, the others void (the interpolation's E_min; the
    self-weight is the thresholded design's).

    Returns ``density`` (n_cells,) of the thresholded design, ``von_mises`` (n_cells,): the
    solid cells' von Mises stress at the centroid, the largest over the load cases (NaN at void
    cells), ``max_von_mises`` over the solid cells and the ``volume_fraction``.

    The voxels' staircase raises the stress of an inclined member: a straight bar at 10–30°
    to the grid under uniform tension reads 1.24–1.30 times its stress at every resolution
    (``tests/designs/test_stress_checks.py``). :func:`contour_stress` checks the smooth outline
    instead.
    """
    with torch.no_grad():
        solid = (x_phys.detach() > level) & domain.inside
        rho = solid.to(x_phys.dtype)
        vm = _fresh_von_mises(domain, domain.stiffness(rho), domain.forces(rho), solid)
    return _check(domain, rho, vm)


def contour_stress(
    domain: DesignDomain, x_phys: torch.Tensor, level: float = 0.5, subsamples: int | None = None
) -> dict:
    """The check of a density design's smooth outline by a fresh solve: the part bounded by
    the ``level`` contour of ``x_phys`` (n_cells,) interpolated (bi/trilinearly) between cell
    centres, on the same grid, each cell's stiffness its area (volume) fraction inside that
    outline (an ersatz material, E = fraction · E0).

    The fraction is the share of ``subsamples``ᵈ points per cell (8 in 2D, 4 in 3D by default)
    inside the outline. Inside the domain the outline reaches its edges (cells outside take
    their inside neighbours' density before interpolating). The stress is each cell's solid
    von Mises stress at its centroid, the largest over the load cases, at the cells at least
    half inside the outline (NaN elsewhere). Without the staircase of
    :func:`thresholded_stress`, a straight bar at 10–30° under uniform tension reads
    1.02–1.04 times its stress.

    Returns ``density`` (n_cells,) the fractions, ``von_mises``, ``max_von_mises`` and the
    ``volume_fraction`` of the outlined part.
    """
    grid = domain.mesh
    if not isinstance(grid, Grid):
        raise TypeError("contour_stress needs a Grid design domain")
    sub = subsamples or (8 if grid.dim == 2 else 4)
    F = torch.nn.functional
    with torch.no_grad():
        rho = x_phys.detach().reshape(1, 1, *grid.shape)
        inside = domain.inside.reshape(1, 1, *grid.shape)
        pool = F.max_pool2d if grid.dim == 2 else F.max_pool3d
        rho = torch.where(inside, rho, pool(rho * inside, 3, stride=1, padding=1))
        mode = "bilinear" if grid.dim == 2 else "trilinear"
        fine = F.interpolate(rho, scale_factor=sub, mode=mode, align_corners=False)[0, 0]
        split = [k for n in grid.shape for k in (n, sub)]
        frac = (fine > level).to(rho.dtype).reshape(split).mean(tuple(range(1, 2 * grid.dim, 2)))
        frac = torch.where(domain.inside, frac.reshape(-1), 0.0)
        E0, E_min = domain.law["E0"], domain.law["E_min"]
        E = torch.where(domain.inside, (E0 * frac).clamp_min(E_min), 0.0)
        vm = _fresh_von_mises(domain, E, domain.forces(frac), frac >= 0.5)
    return _check(domain, frac, vm)


def _fresh_von_mises(domain: DesignDomain, E, F, measured) -> torch.Tensor:
    """Solid von Mises stress per cell for stiffness scales ``E`` and loads ``F`` (the
    largest over the load cases); NaN where not ``measured``."""
    el = domain.elasticity
    u = el.solve(E, forces=F).u.reshape(F.shape[0], -1)
    domain.solves += 1
    DB = centroid_stress_operator(el)
    vm = torch.stack([centroid_von_mises(el, DB, uk, domain.law["E0"]) for uk in u]).amax(0)
    return torch.where(measured, vm, vm.new_tensor(float("nan")))


def _check(domain: DesignDomain, rho: torch.Tensor, vm: torch.Tensor) -> dict:
    return {
        "density": rho,
        "von_mises": vm,
        "max_von_mises": float(torch.nan_to_num(vm, nan=0.0).max()),
        "volume_fraction": float(domain._volume_fraction(rho)),
    }
