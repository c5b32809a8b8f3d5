"""What a static solve returns: displacements and loads with the design parameters they were
computed for, and the quantities derived from them (compliance, reactions, strains, stresses at
quadrature points, recovered at nodes or interpolated at points), all differentiable.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch

from . import quantities, recovery
from .errors import TorchFEMError
from .linalg import SolverDiagnostics

if TYPE_CHECKING:
    from .elasticity import Elasticity


@dataclass(frozen=True)
class Solution:
    """Displacements ``u`` (n_cases, n_nodes, dim) under loads ``f`` (same shape), with the
    design parameters they were computed for. Quantities are differentiable in those parameters.

    ``diagnostics`` (:class:`~torchfem.linalg.SolverDiagnostics`) says how the solve went: the
    backend that ran (what ``"auto"`` chose), and for iterative backends the CG iterations and
    the final relative residual ‖f − K u‖ / ‖f‖ on the free dofs.

    Examples
    --------
    >>> import torch
    >>> from torchfem import Elasticity, Grid
    >>> model = Elasticity(Grid((4, 2))).fix(box=([0, 0], [0, 2]))
    >>> sol = model.add_force(box=([4, 0], [4, 0]), force=[0, -1]).solve(torch.ones(8))
    >>> sol.diagnostics.requested, sol.diagnostics.backend in ("pardiso", "splu")
    ('auto', True)
    >>> sol.diagnostics.iterations is None  # a direct solve
    True
    """

    u: torch.Tensor
    f: torch.Tensor
    model: Elasticity
    scale: torch.Tensor | None = None
    C: torch.Tensor | None = None
    nodes: torch.Tensor | None = None
    diagnostics: SolverDiagnostics | None = None

    def compliance(self) -> torch.Tensor:
        """fᵀu of the applied loads: a scalar for one load case, (n_cases,) otherwise. With
        prescribed displacements the reactions' work is not in it (see :meth:`reactions`)."""
        c = (self.f * self.u).sum(dim=(1, 2))
        return c[0] if len(c) == 1 else c

    def reactions(self) -> torch.Tensor:
        """Support reactions K u − f (n_cases, n_nodes, dim): the forces the supports apply,
        zero on free dofs up to the solver's tolerance. Differentiable like ``u``."""
        n = len(self.u)
        Ku = self.model.apply_stiffness(
            self.u.reshape(n, -1), self.scale, C=self.C, nodes=self.nodes
        )
        R = Ku - self.f.reshape(n, -1)
        return torch.where(self.model.fixed, R, torch.zeros_like(R)).reshape(self.u.shape)

    def cell_displacements(self) -> torch.Tensor:
        """Displacements per cell's dofs (n_cases, n_cells, kd)."""
        return self.u.reshape(len(self.u), -1)[:, self.model.mesh.cell_dofs]

    def strain_energy(self) -> torch.Tensor:
        """Strain energy ½ u_eᵀ K_e u_e per cell, (n_cases, n_cells)."""
        ue = self.cell_displacements()
        Ke = self.model.element_stiffness(self.scale, C=self.C, nodes=self.nodes)
        return 0.5 * torch.einsum("lci,cij,lcj->lc", ue, Ke, ue)

    def strain(self, at="centroid") -> torch.Tensor:
        """Voigt strains (n_cases, n_cells, n_points, nv) at ``"centroid"`` or ``"gauss"``
        points, or at reference points (n_points, dim) given as an array (engineering shear)."""
        mesh = self.model.mesh
        el = mesh.element
        if isinstance(at, str):
            if at not in ("centroid", "gauss"):
                raise TorchFEMError(f"at must be 'centroid' or 'gauss', got {at!r}")
            pts = el.centroid if at == "centroid" else el.rule(el.stiffness_degree)[0]
        else:
            pts = np.asarray(at, dtype=float).reshape(-1, el.dim)
        dNdx, _, _ = el.gradients(mesh.cell_coords(self.nodes), points=pts)
        B = el.strain_displacement(dNdx)  # (c, q, nv, kd)
        return torch.einsum("cqvi,lci->lcqv", B, self.cell_displacements())

    def stress(self, at="centroid", *, solid: bool = False, method: str | None = None):
        """Voigt stresses (n_cases, n_cells, n_points, nv) at ``"centroid"``/``"gauss"`` points
        (or reference points (n_points, dim) as an array), or (n_cases, n_nodes, nv) recovered
        at the nodes for ``"nodes"``.

        ``method`` chooses the nodal recovery (:mod:`torchfem.recovery`):
        ``"extrapolate"`` (default) the Gauss-point stresses extrapolated through each cell's
        shape functions and averaged at the nodes; ``"spr"`` Zienkiewicz–Zhu superconvergent
        patch recovery; ``"average"`` the mean of the centroid stresses of the cells around
        each node (low at stress peaks: 8 % at the NAFEMS LE1 point on a 48 × 32 Q4 mesh,
        where extrapolation is within 1.3 %, see docs/stresses.md).

        By default ``scale`` multiplies the stress of each cell, as it does its stiffness: the
        stress the (porous, SIMP) cell carries, in equilibrium with the loads. ``solid=True``
        gives the stress of the solid material at the same strain, σ = C ε without the scale
        (the stress a failure criterion of the base material reads in a density design, e.g.
        Duysinx & Bendsøe 1998); it equals the default divided by ``scale``.
        """
        if isinstance(at, str) and at == "nodes":
            return self._nodal_stress(method or "extrapolate", solid)
        if method is not None:
            raise TorchFEMError(f"method= applies to at='nodes' only, got at={at!r}")
        eps = self.strain(at)
        C = self.model.voigt(self.C)
        C = C.expand(self.model.mesh.n_cells, -1, -1) if C.shape[0] == 1 else C
        sig = torch.einsum("cvw,lcqw->lcqv", C, eps)
        if self.scale is not None and not solid:
            sig = sig * self.scale[None, :, None, None]
        return sig

    def _nodal_stress(self, method: str, solid: bool) -> torch.Tensor:
        mesh = self.model.mesh
        if method == "average":
            cells = self.stress("centroid", solid=solid)[:, :, 0]
            return quantities.average_to_nodes(mesh, cells)
        if method == "extrapolate":
            return recovery.extrapolate_to_nodes(mesh, self.stress("gauss", solid=solid))
        if method == "spr":
            pts = recovery.sampling_points(mesh.element)
            return recovery.patch_recovery(mesh, self.stress(pts, solid=solid), pts, self.nodes)
        raise TorchFEMError(f"method must be 'extrapolate', 'spr' or 'average', got {method!r}")

    def stress_at(self, points, *, method: str = "extrapolate", solid: bool = False):
        """Voigt stresses (n_cases, n_points, nv) at physical ``points`` (n_points, dim): the
        nodal stresses of :meth:`stress` (``"nodes"``, ``method``) interpolated by the shape
        functions of the cell that contains each point. Differentiable like :meth:`stress`
        (and in ``points``); points outside the mesh raise :class:`TorchFEMError`.

        Examples
        --------
        >>> import torch
        >>> from torchfem import Elasticity, Grid
        >>> model = Elasticity(Grid((4, 2))).fix(box=([0, 0], [0, 2]), dofs="x")
        >>> _ = model.fix(nodes=[0], dofs="y").fix(box=([4, 0], [4, 2]), dofs="x", value=0.4)
        >>> sxx = model.solve().stress_at([[1.3, 0.7]])[0, 0, 0]   # uniaxial: E ε = 0.1
        >>> round(float(sxx), 12)
        0.1
        """
        nodal = self.stress("nodes", solid=solid, method=method)
        return recovery.interpolate_at(self.model.mesh, nodal, points, nodes=self.nodes)

    def von_mises(self, at="centroid", *, solid: bool = False, method: str | None = None):
        """Von Mises stress at the same points as :meth:`stress` (last axis dropped);
        ``solid=True``: of the solid material's stress, ``method``: the nodal recovery (see
        :meth:`stress`)."""
        sig = self.stress(at, solid=solid, method=method)
        return quantities.von_mises(sig, plane=self.model.plane)
