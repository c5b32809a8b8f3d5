"""One design domain for density methods (SIMP-type topology optimization).

A :class:`DesignDomain` holds what every density method builds on: the finite-element model
(a :class:`torchfem.Elasticity` on a :class:`~torchfem.Grid` or a :class:`~torchfem.Mesh`, with
its supports and loads), the design map (passive cells, mirror symmetry, design variables ↔
cells), the interpolation law (:mod:`torchfem.interpolation`), the filters
(:mod:`torchfem.filters`), self-weight, the volume bounds, the anchors, and the compliance.
Every function takes the design variables ``x`` (n_vars,) and is differentiable in them, so a
user writes the optimization loop with any optimizer of :mod:`torchfem.optim`::

    >>> import torch
    >>> from torchfem import Elasticity, Grid, Isotropic
    >>> from torchfem.optim import MMA
    >>> from designs.domain import DesignDomain
    >>> fe = Elasticity(Grid((30, 10)), Isotropic(E=1.0, nu=0.3))   # half MBB beam (top88)
    >>> _ = fe.fix(box=([0, 0], [0, 10]), dofs="x").fix(box=([30, 0], [30, 0]), dofs="y")
    >>> _ = fe.add_force(box=([0, 10], [0, 10]), force=[0.0, -1.0])
    >>> domain = DesignDomain(fe, volfrac=0.5, filter="density", rmin=1.5)
    >>> x = domain.initial().requires_grad_(True)
    >>> c0 = float(domain.compliance(x.detach()))
    >>> opt = MMA([x], lower=0.0, upper=1.0, move=0.2)
    >>> for _ in range(30):
    ...     _ = opt.step(lambda: (10 * domain.compliance(x) / c0, domain.volume_constraints(x)))
    >>> with torch.no_grad():
    ...     round(float(domain.compliance(x)), 1), round(float(domain.volume_fraction(x)), 3)
    (248.8, 0.5)

(the compliance design, ``designs.compliance.run(mbb(30, 10, filter="density",
optimizer="mma"))``, takes the same steps.)

Design map. Cells fixed by ``fixed`` (a density per cell, NaN where the cell is designed) are
outside the design vector. With ``symmetry`` (mirror planes through the grid's centre, Kosaka
& Swan 1999), the cells of one mirror orbit share one variable, stored at the orbit's
representative (the image with the smallest indices). Fixed cells are mirrored too: an orbit
with a fixed copy is fixed as a whole, to the largest fixed value among its copies (solid over
void), so the design stays symmetric; the appearance design did this, the compliance design
kept the free copy of such a pair as a variable, which breaks the symmetry the user asked for.
The built-in problems of both have symmetric passive regions, where the two agree.

Functions and symmetry. Every function returns the value of the whole structure (compliance,
volume fraction of the whole domain); its gradient with respect to a shared variable is the sum
over the variable's copies. A method that optimizes the reduced variables with MMA or GCMMA,
whose steps depend on the scale of the functions, divides its objective and constraints by
:attr:`~DesignDomain.copies`: the gradient is then the average of the copies' gradients (the
symmetry reduction of Kosaka & Swan 1999, Martínez et al. 2015 §5.2), the reduced subproblems
are those of the full problem divided by the number of copies, and a symmetric problem follows
the same path reduced or not. The compliance and appearance designs do so.

Compliance. :meth:`~DesignDomain.compliance` solves ``K(x) u = f(x)`` without autograd and
keeps the last solution: GCMMA evaluates its accepted point without gradients and again with
gradients at the start of the next step, and the second evaluation then costs no solve. With
``u`` fixed, ``Σ_k w_k (2 f_kᵀu_k − u_kᵀK(x)u_k)`` has the value of the weighted compliance and
the gradient ``Σ_k w_k (2 u_kᵀ∂f_k/∂x − u_kᵀ∂K/∂x u_k)``, the compliance's own (self-adjoint:
the adjoint state is ``u``), design-dependent loads (self-weight) included.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from torchfem import Elasticity, Grid
from torchfem.errors import TorchFEMError
from torchfem.filters import DensityFilter, Heaviside, SensitivityFilter
from torchfem.interpolation import interpolate

__all__ = ["DesignDomain", "mirror_orbits"]

FILTERS = ("none", "density", "sensitivity")
AXES = "xyz"


def mirror_orbits(shape, axes) -> torch.Tensor:
    """For each cell of a grid of ``shape`` (C order), the index of its representative under
    the mirror planes through the grid's centre normal to ``axes`` (0, 1, 2): the image with the
    smallest indices. ``(n_cells,)`` long."""
    idx = torch.meshgrid(*[torch.arange(n) for n in shape], indexing="ij")
    rep = [
        torch.minimum(i, n - 1 - i) if a in axes else i
        for a, (i, n) in enumerate(zip(idx, shape, strict=True))
    ]
    flat = torch.zeros_like(rep[0])
    for i, n in zip(rep, shape, strict=True):
        flat = flat * n + i
    return flat.reshape(-1)


class DesignDomain:
    """A density design domain: FE model, design map and the functions of a design.

    Parameters
    ----------
    elasticity : the FE model with its supports and loads (as they are when the domain is
        built); its material is the solid's, scaled per cell by the interpolation law. Its
        stiffness assembles through the linear scale map on every call
        (``elasticity.scale_map = "always"``), so every evaluation sums in the same order and a
        resumed loop repeats an uninterrupted one exactly.
    fixed : (n_cells,) densities of the passive cells in [0, 1], NaN for designed cells;
        None: every cell is designed.
    outside : (n_cells,) bool, cells of a Grid that are not part of the design domain (an
        L-shaped domain in a square grid): void, left out of the filter (cells along the
        domain's edges are averaged over the domain only, as on a mesh of the domain) and of
        the volume fraction (a fraction of the domain's volume); the nodes that touch no domain
        cell are clamped, so the solve has the domain's unknowns only.
    symmetry : mirror axes (``"x"``, ``"y"``, ``"z"``) through the grid's centre (a Grid only).
    interpolation : ``"simp"``, ``"ramp"`` or ``"pedersen"`` (:mod:`torchfem.interpolation`),
        with ``penal``, ``E0``, ``E_min``, ``ramp_q`` and ``pedersen_mu``.
    filter : ``"none"``, ``"density"`` (Bruns & Tortorelli 2001) or ``"sensitivity"``
        (Sigmund 1997, on the whole compliance gradient, loads included), radius ``rmin`` in
        model units, weights ``(1 − d / rmin)^filter_exponent`` (1: the cone of top88; PolyStress
        uses 3).
    projection : a :class:`torchfem.filters.Heaviside` after the density filter, or None.
    self_weight : gravity g: each cell adds ``−g x_e V_e / k`` along −y to each of its k nodes
        (Martínez et al. 2015 §5.1), V_e the cell's volume (area in 2D).
    volfrac, vmin : upper and lower bounds on the volume fraction of the whole domain.
    case_weights : weight of each load case in the compliance (default 1 each).

    Attributes
    ----------
    elasticity, mesh : the FE model and its mesh.
    fixed : (n_cells,) bool, the cells outside the design vector.
    inside, n_inside : (n_cells,) bool, the cells of the domain (all but ``outside``), and
        their number.
    fixed_value : (n_cells,) their densities (NaN elsewhere).
    passive_solid, passive_void : (n_cells,) bool, cells fixed to 1 and to 0.
    variables : (n_cells,) long, the design variable of every cell, −1 for fixed cells.
    representatives : (n_vars,) long, the cell that stores each variable.
    n_vars : number of design variables.
    copies : number of mirror copies of the domain (2 per symmetry axis).
    density_filter, sensitivity_filter, projection : the filters in use, or None.
    solves : FE solves done so far.
    """

    def __init__(
        self,
        elasticity: Elasticity,
        *,
        fixed: torch.Tensor | None = None,
        outside: torch.Tensor | None = None,
        symmetry: Sequence[str] = (),
        interpolation: str = "simp",
        penal: float = 3.0,
        E0: float = 1.0,
        E_min: float = 1e-9,
        ramp_q: float = 8.0,
        pedersen_mu: float = 0.25,
        filter: str = "none",
        rmin: float | None = None,
        filter_exponent: float = 1.0,
        projection: Heaviside | None = None,
        self_weight: float = 0.0,
        volfrac: float = 1.0,
        vmin: float = 0.0,
        case_weights: Sequence[float] | None = None,
    ):
        self.elasticity = elasticity
        self.mesh = mesh = elasticity.mesh
        elasticity.scale_map = "always"
        shape = {"simp": {"penal": penal}, "ramp": {"q": ramp_q}}
        params = shape.get(interpolation, {"penal": penal, "mu": pedersen_mu})
        self.interpolation = interpolation
        self.law = {**params, "E0": E0, "E_min": E_min}
        interpolate(interpolation, torch.ones(1, dtype=mesh.dtype), **self.law)  # validates
        if not (0 <= vmin < volfrac <= 1):
            raise TorchFEMError(
                f"need 0 <= vmin < volfrac <= 1, got vmin={vmin}, volfrac={volfrac}"
            )
        if not (self_weight >= 0):
            raise TorchFEMError(f"self_weight must be >= 0, got {self_weight}")
        self.volfrac, self.vmin, self.self_weight = float(volfrac), float(vmin), float(self_weight)
        self._outside(outside)
        self._design_map(fixed, symmetry)
        self._filters(filter, rmin, projection, filter_exponent)
        self.external = self._external_forces()
        n_cases = self.external.shape[0]
        weights = [1.0] * n_cases if case_weights is None else list(case_weights)
        if len(weights) != n_cases:
            raise TorchFEMError(f"case_weights has {len(weights)} entries for {n_cases} load cases")
        self.case_weights = torch.as_tensor(weights, dtype=mesh.dtype, device=mesh.device)
        # cells of one volume (every Grid) keep it as a scalar: top88's arithmetic
        if isinstance(mesh, Grid):
            self.uniform, self.cell_volume = True, math.prod(mesh.cell_size)
        else:
            v = mesh.volumes().to(mesh.dtype)
            self.uniform = bool((v == v[0]).all())
            self.cell_volume = float(v[0]) if self.uniform else v
        self.n_inside = int(self.inside.sum())
        self.solves = 0
        self._cache = None

    # ------------------------------------------------------------------ construction
    def _outside(self, outside) -> None:
        """The domain's cells (``inside``); clamps the nodes outside it."""
        mesh = self.mesh
        if outside is None:
            self.inside = torch.ones(mesh.n_cells, dtype=torch.bool, device=mesh.device)
            return
        if not isinstance(mesh, Grid):
            raise TorchFEMError("outside needs a Grid (a Mesh is its own domain: leave cells out)")
        out = torch.as_tensor(outside, device=mesh.device).reshape(-1)
        if out.shape != (mesh.n_cells,) or out.dtype != torch.bool:
            raise TorchFEMError(f"outside must be a ({mesh.n_cells},) bool mask of cells")
        if bool(out.all()):
            raise TorchFEMError("every cell is outside the domain")
        self.inside = ~out
        used = torch.zeros(mesh.n_nodes, dtype=torch.bool, device=mesh.device)
        used[mesh.cells[self.inside].reshape(-1)] = True
        if not bool(used.all()):
            self.elasticity.fix(torch.nonzero(~used).reshape(-1))

    def _design_map(self, fixed, symmetry) -> None:
        mesh, n = self.mesh, self.mesh.n_cells
        dev, dt = mesh.device, mesh.dtype
        value = torch.full((n,), float("nan"), dtype=dt, device=dev)
        if fixed is not None:
            given = torch.as_tensor(fixed, dtype=dt, device=dev).reshape(-1)
            if given.shape != (n,):
                raise TorchFEMError(
                    f"fixed must have one value per cell ({n}), got {given.numel()}"
                )
            known = ~torch.isnan(given)
            if bool(((given[known] < 0) | (given[known] > 1)).any()):
                raise TorchFEMError("fixed densities must lie in [0, 1] (NaN for designed cells)")
            value = given.clone()
        value[~self.inside] = 0.0
        axes = sorted({AXES.index(a) for a in symmetry if a in AXES})
        if len(axes) != len(list(symmetry)) or any(a >= mesh.dim for a in axes):
            raise TorchFEMError(f"symmetry axes must be among {AXES[: mesh.dim]!r}, got {symmetry}")
        if axes and not isinstance(mesh, Grid):
            raise TorchFEMError("mirror symmetry needs a Grid (its cells in C order)")
        orbit = mirror_orbits(mesh.shape, axes).to(dev) if axes else torch.arange(n, device=dev)
        # an orbit with a fixed copy is fixed as a whole, to the largest of its fixed values
        known = ~torch.isnan(value)
        rep_value = torch.full((n,), -1.0, dtype=dt, device=dev)
        rep_value.scatter_reduce_(0, orbit[known], value[known], reduce="amax")
        self.fixed = rep_value[orbit] >= 0
        self.fixed_value = torch.where(self.fixed, rep_value[orbit], value.new_tensor(float("nan")))
        if bool(self.fixed.all()):
            raise TorchFEMError("every cell is passive: nothing left to design")
        self._fill = torch.nan_to_num(self.fixed_value)
        self.passive_solid = self.fixed & (self._fill == 1)
        self.passive_void = self.fixed & (self._fill == 0)
        reps = torch.unique(orbit[~self.fixed])
        self.variables = torch.full((n,), -1, dtype=torch.long, device=dev)
        self.variables[~self.fixed] = torch.searchsorted(reps, orbit[~self.fixed])
        self.representatives = reps
        self.n_vars = len(reps)
        self.copies = 2 ** len(axes)
        self.symmetry = tuple(AXES[a] for a in axes)

    def _filters(self, name, rmin, projection, exponent=1.0) -> None:
        if name not in FILTERS:
            raise TorchFEMError(f"filter must be one of {FILTERS}, got {name!r}")
        if name != "none" and rmin is None:
            raise TorchFEMError(f"the {name} filter needs a radius rmin")
        if projection is not None and name != "density":
            raise TorchFEMError("a Heaviside projection needs filter = 'density'")
        self.filter = name
        options = {"exponent": exponent}
        if not bool(self.inside.all()):
            options["domain"] = self.inside
        self.density_filter = (
            DensityFilter(self.mesh, rmin, **options) if name == "density" else None
        )
        sens = SensitivityFilter(self.mesh, rmin, **options) if name == "sensitivity" else None
        self.sensitivity_filter = sens
        self.projection = projection

    def _external_forces(self) -> torch.Tensor:
        """The model's load cases (n_cases, n_dofs); one zero case without loads (self-weight
        only)."""
        mesh = self.mesh
        try:
            return self.elasticity.forces.clone()
        except TorchFEMError:
            if self.self_weight == 0:
                raise TorchFEMError(
                    "the domain has no loads: add forces or a self_weight"
                ) from None
            return torch.zeros(1, mesh.n_dofs, dtype=mesh.dtype, device=mesh.device)

    # ------------------------------------------------------------------ design fields
    def initial(self) -> torch.Tensor:
        """The uniform start (n_vars,) whose domain volume is ``volfrac`` (top88), given the
        fixed cells' volume."""
        free = ~self.fixed
        if self.uniform:
            n, n_free = self.n_inside, int(free.sum())
            fixed_sum = float(self._fill[self.fixed].sum()) if bool(self.fixed.any()) else 0.0
            value = (self.volfrac * n - fixed_sum) / n_free
        else:
            v = self.cell_volume
            fixed_part = float((v * self._fill)[self.fixed].sum())
            value = (self.volfrac * float(v[self.inside].sum()) - fixed_part) / float(v[free].sum())
        if not 0 < value <= 1:
            raise TorchFEMError(
                f"volfrac {self.volfrac} is impossible with the passive regions "
                f"(the free cells would need density {value:.3g})"
            )
        return torch.full((self.n_vars,), value, dtype=self.mesh.dtype, device=self.mesh.device)

    def full(self, x: torch.Tensor) -> torch.Tensor:
        """Densities of every cell (n_cells,) from the design variables ``x`` (n_vars,)."""
        return torch.where(self.fixed, self._fill, x[self.variables.clamp(min=0)])

    def design(self, x_full: torch.Tensor) -> torch.Tensor:
        """The design variables (n_vars,) of a field of every cell: the mean over each
        variable's cells (a symmetric field's own values)."""
        x = x_full.reshape(-1)
        free = ~self.fixed
        var = self.variables[free]
        sums = x.new_zeros(self.n_vars).index_add(0, var, x[free])
        counts = torch.bincount(var, minlength=self.n_vars).to(x.dtype)
        return sums / counts

    def physical(self, x: torch.Tensor):
        """``(x_phys, x_fe)``: the physical densities (n_cells,) (volume, result) and the field
        the stiffness and the self-weight see: ``x_phys`` through the sensitivity filter's hook
        when that filter is on (the same values)."""
        xf = self.full(x)
        if self.density_filter is not None:
            xf = self.density_filter(xf)
            if self.projection is not None:
                xf = self.projection(xf)
            xf = torch.where(self.fixed, self._fill, xf)
        x_fe = self.sensitivity_filter(xf) if self.sensitivity_filter is not None else xf
        return xf, x_fe

    # ------------------------------------------------------------------ physics
    def stiffness(self, x_fe: torch.Tensor) -> torch.Tensor:
        """Per-cell stiffness scale (n_cells,) of the interpolation law; 0 outside the domain
        (a cell outside is no material at all, not the soft void that keeps K regular: its
        nodes are clamped, and void would tie the domain's edges to them)."""
        E = interpolate(self.interpolation, x_fe, **self.law)
        if self.n_inside == self.mesh.n_cells or E.shape != self.inside.shape:
            return E  # no outside cells, or not a field of every cell (a law evaluated alone)
        return torch.where(self.inside, E, 0.0)

    def forces(self, x_fe: torch.Tensor) -> torch.Tensor:
        """Loads (n_cases, n_dofs): the external ones plus the self-weight of ``x_fe``."""
        if self.self_weight == 0:
            return self.external
        mesh = self.mesh
        k = mesh.cells.shape[1]
        per_node = (-self.self_weight * self.cell_volume / k) * x_fe
        fy = torch.zeros(mesh.n_nodes, dtype=x_fe.dtype, device=x_fe.device).index_add(
            0, mesh.cells.reshape(-1), per_node.repeat_interleave(k)
        )
        zero = torch.zeros_like(fy)
        weight = torch.stack([zero, fy, *[zero] * (mesh.dim - 2)], dim=1)
        return self.external + weight.reshape(1, -1)

    def displacements(self, E: torch.Tensor, F: torch.Tensor) -> torch.Tensor:
        """Displacements (n_cases, n_dofs) for stiffness scales ``E`` and loads ``F`` (no
        autograd); the last solution is kept and returned again for the same E and F."""
        E, F = E.detach(), F.detach()
        cache = self._cache
        if cache is not None and torch.equal(cache[0], E) and torch.equal(cache[1], F):
            return cache[2]
        with torch.no_grad():
            u = self.elasticity.solve(E, forces=F).u.reshape(F.shape[0], -1)
        self._cache = (E.clone(), F.clone(), u)
        self.solves += 1
        return u

    def _cell_energies(self, u: torch.Tensor) -> torch.Tensor:
        """``u_eᵀ K_e u_e`` per cell (n_cells,) of the unscaled element matrices."""
        Ke = self._element_matrices
        ue = u[self.mesh.cell_dofs]  # (n_cells, kd)
        if Ke.shape[0] == 1:
            return ((ue @ Ke[0]) * ue).sum(1)
        return (torch.bmm(Ke, ue[:, :, None])[:, :, 0] * ue).sum(1)

    @property
    def _element_matrices(self) -> torch.Tensor:
        """(1, kd, kd) shared by every cell of a Grid, or (n_cells, kd, kd)."""
        Ke = self.elasticity.element_stiffness()
        return Ke[:1] if isinstance(self.mesh, Grid) else Ke

    def evaluate(self, x: torch.Tensor) -> dict:
        """The functions of design ``x`` (n_vars,) at once: ``compliance`` (weighted sum over
        the load cases), ``cases`` (n_cases,), ``volume_fraction`` and ``x_phys``; each
        differentiable in ``x``."""
        x_phys, x_fe = self.physical(x)
        E, F = self.stiffness(x_fe), self.forces(x_fe)
        u = self.displacements(E, F)
        if torch.is_grad_enabled() and (E.requires_grad or F.requires_grad):
            cases = [
                2 * (F[k] * u[k]).sum() - (E * self._cell_energies(u[k])).sum()
                for k in range(len(u))
            ]
        else:
            cases = [(F[k].detach() * u[k]).sum() for k in range(len(u))]
        cases = torch.stack(cases)
        return {
            "compliance": (self.case_weights * cases).sum(),
            "cases": cases,
            "volume_fraction": self._volume_fraction(x_phys),
            "x_phys": x_phys,
        }

    def compliance(self, x: torch.Tensor) -> torch.Tensor:
        """Compliance ``Σ_k w_k f_kᵀu_k`` (scalar) of design ``x`` (n_vars,)."""
        return self.evaluate(x)["compliance"]

    # ------------------------------------------------------------------ volume
    def _volume_fraction(self, x_phys: torch.Tensor) -> torch.Tensor:
        """Of the domain: cells outside it are void and do not count."""
        if self.uniform:
            return x_phys.mean() if self.n_inside == len(x_phys) else x_phys.sum() / self.n_inside
        v = self.cell_volume
        return (v * x_phys).sum() / v[self.inside].sum()

    def volume_fraction(self, x: torch.Tensor) -> torch.Tensor:
        """Volume fraction of the whole domain (fixed cells included) of design ``x``."""
        return self._volume_fraction(self.physical(x)[0])

    def volume_constraints(self, x: torch.Tensor) -> list[torch.Tensor]:
        """The volume bounds of design ``x`` as ``g <= 0`` (see :meth:`volume_bounds`)."""
        return self.volume_bounds(self.volume_fraction(x))

    def volume_bounds(self, V: torch.Tensor) -> list[torch.Tensor]:
        """The volume bounds as ``g <= 0`` for a volume fraction ``V``: ``V/volfrac − 1``
        (unless volfrac = 1, which ``x <= 1`` implies) and, when ``vmin > 0``, ``1 − V/vmin``."""
        out = []
        if self.volfrac < 1:
            out.append(V / self.volfrac - 1)
        if self.vmin > 0:
            out.append(1 - V / self.vmin)
        return out

    # ------------------------------------------------------------------ fabrication
    def anchors(self) -> torch.Tensor:
        """Cells with a node that is supported (any dof fixed) or loaded, (n_cells,) bool:
        the components a fabricated part must keep (``fabrication.print_mesh``,
        ``fabrication.cut_paths``)."""
        mesh = self.mesh
        fixed = self.elasticity.fixed.reshape(-1, mesh.dim).any(1)
        loaded = self.external.reshape(len(self.external), -1, mesh.dim).abs().sum((0, 2)) > 0
        return (fixed | loaded)[mesh.cells].any(1)
