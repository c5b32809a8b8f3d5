"""Static linear elasticity: a mesh, a material law and boundary conditions, exposing
displacements as differentiable functions of per-cell stiffness, material tensors or node
coordinates.
"""

from __future__ import annotations

from dataclasses import replace
from functools import cached_property

import torch

from . import quantities
from .assembly import Assembler
from .boundary import BoundaryConditions
from .errors import TorchFEMError, UnderConstrainedError
from .linalg import SolverDiagnostics, factorize, solve_ex
from .linalg.autograd import once_differentiable
from .linalg.backends import check_backend, default_backend
from .materials import Isotropic, Material
from .mesh import Grid, Mesh
from .solution import Solution

__all__ = ["Elasticity", "Solution"]

_MG_KEYS = ("precision", "coarse_size", "degree", "cycle")
CELL_MATRIX_CACHE_BYTES = 512 * 2**20  # per-cell matrices of a Mesh are kept up to this size


class Elasticity(BoundaryConditions):
    """Linear elastic statics on a mesh.

    Parameters
    ----------
    mesh : a :class:`~torchfem.Mesh` or :class:`~torchfem.Grid`.
    material : a :class:`~torchfem.materials.Material` (default isotropic E=1, ν=0.3).
    thickness : out-of-plane thickness of 2D meshes (default 1): a float, a 0-dim tensor or one
        per cell (n_cells,); it scales the stiffness and the traction and pressure loads. A 3D
        mesh has none (refused).
    plane : ``"stress"`` or ``"strain"`` for 2D meshes.
    backend : solver backend name or ``"auto"`` (see :func:`torchfem.linalg.available_backends`).

    Examples
    --------
    >>> import torch
    >>> from torchfem import Elasticity, Grid
    >>> model = Elasticity(Grid((4, 2)))
    >>> _ = model.fix(box=([0, 0], [0, 2]))                # clamp x = 0
    >>> _ = model.add_force(box=([4, 0], [4, 0]), force=[0, -1])
    >>> sol = model.solve(torch.ones(8))                   # per-cell stiffness scale
    >>> round(float(sol.compliance()), 3)
    34.573
    """

    def __init__(
        self,
        mesh: Mesh,
        material: Material | None = None,
        *,
        thickness=None,
        plane: str = "stress",
        backend: str = "auto",
    ):
        if thickness is not None and mesh.dim == 3:
            raise TorchFEMError(
                "thickness applies to 2D meshes only: a 3D mesh has its own extent (it would "
                "scale the stiffness but not the loads); drop thickness= or scale the mesh"
            )
        self.mesh = mesh
        self.material = material if material is not None else Isotropic()
        self.thickness = 1.0 if thickness is None else thickness
        self.plane = plane
        self.backend = backend
        #: options for iterative backends (``rtol``, ``max_iter``; multigrid also ``precision``,
        #: ``coarse_size``, ``degree``), see :class:`torchfem.linalg.multigrid.GridMultigrid`
        self.solver_options: dict = {}
        #: when a Grid's stiffness values come from the linear scale map (see
        #: :meth:`~torchfem.assembly.Assembler.scaled_values`): design loops set ``"always"``
        self.scale_map = "auto"
        self.fixed = torch.zeros(mesh.n_dofs, dtype=torch.bool, device=mesh.device)
        self._forces: dict[int, torch.Tensor] = {}
        self._surface_loads: list = []  # (kind, faces, value, case), see add_traction
        self._prescribed: list = []  # (dofs, values), see fix

    # ------------------------------------------------------------------ stiffness
    @cached_property
    def assembler(self) -> Assembler:
        self.check_constraints_once()
        return Assembler(self.mesh.cell_dofs, ~self.fixed)

    def voigt(self, C: torch.Tensor | None = None) -> torch.Tensor:
        """The material's Voigt tensor (n, nv, nv) for this dimension, or ``C`` if given."""
        if C is not None:
            return torch.as_tensor(C, dtype=self.mesh.dtype, device=self.mesh.device)
        return self.material.voigt(self.dim, self.plane).to(self.mesh.dtype).to(self.mesh.device)

    @cached_property
    def _reference_stiffness(self) -> torch.Tensor:
        """One element matrix shared by every cell of a Grid with a uniform material."""
        return self.mesh.element.stiffness(
            self.mesh.reference_cell(), self.voigt()[0], self.thickness
        )

    def _own_cell_stiffness(self) -> torch.Tensor:
        """Per-cell matrices for the mesh's own nodes and the model's material (a Mesh whose cells
        differ). Kept after the first call, since design loops ask for them every iteration,
        unless they carry gradients (a material with requires_grad) or exceed
        ``CELL_MATRIX_CACHE_BYTES``."""
        Ke = getattr(self, "_cell_stiffness_cache", None)
        if Ke is None:
            Ke = self.mesh.element.stiffness(self.mesh.cell_coords(), self.voigt(), self.thickness)
            if not Ke.requires_grad and Ke.numel() * Ke.element_size() <= CELL_MATRIX_CACHE_BYTES:
                self._cell_stiffness_cache = Ke
        return Ke

    def _shared_matrix(self, C, nodes) -> bool:
        uniform = (
            C is None
            and self.voigt().shape[0] == 1
            and not (isinstance(self.thickness, torch.Tensor) and self.thickness.dim() > 0)
        )
        return isinstance(self.mesh, Grid) and nodes is None and uniform

    def element_stiffness(self, scale=None, *, C=None, nodes=None) -> torch.Tensor:
        """Element stiffness matrices (n_cells, kd, kd).

        ``scale`` (n_cells,) multiplies each cell's matrix (SIMP-style design variables); ``C``
        (n_cells, nv, nv) replaces the material per cell; ``nodes`` (n_nodes, dim) replaces the
        coordinates (shape derivatives). Each may carry gradients.
        """
        if self._shared_matrix(C, nodes):
            Ke = self._reference_stiffness.expand(self.mesh.n_cells, -1, -1)
        elif C is None and nodes is None:
            Ke = self._own_cell_stiffness()
        else:
            Ke = self.mesh.element.stiffness(
                self.mesh.cell_coords(nodes), self.voigt(C), self.thickness
            )
        if scale is not None:
            scale = self._check_scale(scale)
            Ke = Ke * scale[:, None, None]
        return Ke

    def _check_scale(self, scale) -> torch.Tensor:
        scale = torch.as_tensor(scale, dtype=self.mesh.dtype, device=self.mesh.device)
        if scale.shape != (self.mesh.n_cells,):
            raise TorchFEMError(
                f"scale must have shape ({self.mesh.n_cells},), got {tuple(scale.shape)}"
            )
        if not torch.isfinite(scale).all():
            raise TorchFEMError("scale contains NaN or inf")
        if (scale < 0).any():
            raise TorchFEMError(f"negative stiffness scale (min {float(scale.min()):.3g})")
        return scale

    # ------------------------------------------------------------------ solve
    def solve(self, scale=None, *, C=None, nodes=None, forces=None, backend=None) -> Solution:
        """Displacements for every load case.

        Parameters
        ----------
        scale, C, nodes : design parameters, see :meth:`element_stiffness`.
        forces : optional (n_dofs,) or (n_cases, n_dofs) loads replacing the model's (may carry
            gradients, e.g. self-weight). Without it, the model's nodal forces plus its
            tractions and pressures integrated on ``nodes`` (follower loads).
        backend : overrides the model's backend for this call.

        Returns
        -------
        Solution with ``u`` of shape (n_cases, n_nodes, dim) and ``diagnostics`` (the backend
        that ran, CG iterations and final relative residual of iterative backends).

        Notes
        -----
        On a :class:`~torchfem.Grid` with one material and no ``C``/``nodes``, the ``multigrid``
        backend (chosen by ``"auto"`` for large 3D grids) runs matrix-free: no sparse matrix is
        assembled, and the gradient with respect to ``scale`` is −λ_eᵀ K0 u_e per cell.

        Prescribed displacements u_d (:meth:`fix` with ``value``) move to the right-hand side,
        K_ff u_f = F_f − K_fd u_d, on every backend; u holds u_d on the fixed dofs.
        """
        if forces is None:
            F = self.load_vector(nodes)
        else:
            F = torch.as_tensor(forces, dtype=self.mesh.dtype, device=self.mesh.device)
        F = F.reshape(-1, self.mesh.n_dofs)
        ud = self.prescribed_displacements()
        b_full = F if ud is None else F - self._prescribed_forces(ud, scale, C, nodes)
        requested = name = backend or self.backend
        if self._shared_matrix(C, nodes):
            if name == "auto":
                self.check_constraints_once()
                name = default_backend(
                    int((~self.fixed).sum()),
                    dim=self.dim,
                    device=self.mesh.device,
                    structured=True,
                )
            if name == "multigrid":
                return self._solve_matrix_free(scale, F, b_full, ud, requested)
        asm = self.assembler
        Ke = None
        b = asm.reduce(b_full).T.contiguous()  # (n_free, n_cases)
        if scale is not None and self._shared_matrix(C, nodes):
            context = self._solver_context(scale, C, nodes, Ke)
            s = self._check_scale(scale)
            x, diagnostics = _ScaledSolve.apply(s, b.to(s.dtype), self, name, context)
        else:
            Ke = self.element_stiffness(scale, C=C, nodes=nodes)
            values = asm.values(Ke)
            context = self._solver_context(scale, C, nodes, Ke)
            x, diagnostics = solve_ex(asm.pattern, values, b, name, **context)
        diagnostics = replace(diagnostics, requested=requested)
        u = asm.expand(x.T.contiguous(), fill=ud)
        return self._solution(u, F, scale, C, nodes, diagnostics)

    def _prescribed_forces(self, ud, scale, C, nodes) -> torch.Tensor:
        """K u_d (n_dofs,) from the cells that touch a prescribed dof, differentiable in u_d,
        ``scale``, ``C`` and ``nodes``; its free rows are K_fd u_d."""
        dofs = torch.cat([d for d, _ in self._prescribed])
        mask = torch.zeros(self.mesh.n_dofs, dtype=torch.bool, device=self.mesh.device)
        mask[dofs] = True
        cells = torch.nonzero(mask[self.mesh.cell_dofs].any(1)).reshape(-1)
        return self.apply_stiffness(ud, scale, C=C, nodes=nodes, cells=cells)

    def apply_stiffness(self, u, scale=None, *, C=None, nodes=None, cells=None) -> torch.Tensor:
        """K u for displacements ``u`` (..., n_dofs) without assembling K, (..., n_dofs).

        ``scale``, ``C``, ``nodes`` as in :meth:`element_stiffness`; ``cells`` (long) limits
        the sum to those cells. Differentiable in all of them.
        """
        cell_dofs = self.mesh.cell_dofs if cells is None else self.mesh.cell_dofs[cells]
        ue = u[..., cell_dofs]  # (..., m, kd)
        if self._shared_matrix(C, nodes):
            fe = ue @ self._reference_stiffness[0]  # symmetric K0
            if scale is not None:
                s = self._check_scale(scale)
                fe = fe * (s if cells is None else s[cells])[:, None]
        else:
            Ke = self.element_stiffness(scale, C=C, nodes=nodes)
            Ke = Ke if cells is None else Ke[cells]
            fe = torch.einsum("cij,...cj->...ci", Ke, ue)
        out = u.new_zeros(*u.shape[:-1], self.mesh.n_dofs)
        return out.index_add(-1, cell_dofs.reshape(-1), fe.reshape(*u.shape[:-1], -1))

    def _solution(self, u, F, scale, C, nodes, diagnostics) -> Solution:
        n = self.mesh.n_nodes
        u, F = u.reshape(-1, n, self.dim), F.reshape(-1, n, self.dim)
        return Solution(u, F, self, scale, C, nodes, diagnostics)

    def _solve_matrix_free(self, scale, F, b_full, ud, requested="multigrid") -> Solution:
        """Grid fast path: multigrid-preconditioned CG on the shared element matrix; ``b_full``
        is F − K u_d, ``ud`` the prescribed displacements (or None)."""
        check_backend("multigrid")
        self.check_constraints_once()
        n_cells = self.mesh.n_cells
        s = (
            torch.ones(n_cells, dtype=self.mesh.dtype, device=self.mesh.device)
            if scale is None
            else self._check_scale(scale)
        )
        free = (~self.fixed).to(F.dtype)
        b = (b_full * free).T.contiguous()  # (n_dofs, n_cases), zero on fixed dofs
        Ke0 = self._reference_stiffness[0]
        x, diagnostics = _GridSolve.apply(s, b, Ke0, self, dict(self.solver_options))
        diagnostics = replace(diagnostics, requested=requested)
        u = x.T if ud is None else x.T + ud  # x is zero on the fixed dofs
        return self._solution(u, F, scale, None, None, diagnostics)

    def grid_multigrid(self, scale=None, cell_matrices=None, **options):
        """The :class:`~torchfem.linalg.multigrid.GridMultigrid` hierarchy of this Grid model
        for a per-cell ``scale`` (shared element matrix) or per-cell ``cell_matrices``."""
        from .linalg.multigrid import GridMultigrid

        if not isinstance(self.mesh, Grid):
            raise TorchFEMError("multigrid needs a structured Grid mesh")
        opts = {k: v for k, v in {**self.solver_options, **options}.items() if k in _MG_KEYS}
        if cell_matrices is not None:
            return GridMultigrid(
                self.mesh.element, self.mesh.shape, self.fixed, cell_matrices=cell_matrices, **opts
            )
        s = (
            torch.ones(self.mesh.n_cells, dtype=self.mesh.dtype, device=self.mesh.device)
            if scale is None
            else scale
        )
        return GridMultigrid(
            self.mesh.element,
            self.mesh.shape,
            self.fixed,
            Ke=self._reference_stiffness[0],
            scale=s.detach(),
            **opts,
        )

    def check_constraints_once(self) -> None:
        """:meth:`check_constraints`, cached until the supports change."""
        if not self.__dict__.get("_constraints_checked"):
            self.check_constraints()
            self.__dict__["_constraints_checked"] = True

    def _solver_context(self, scale=None, C=None, nodes=None, Ke=None) -> dict:
        opts = {k: v for k, v in self.solver_options.items() if k in ("rtol", "max_iter")}
        ctx = {"dim": self.dim, "near_nullspace": self._near_nullspace, **opts}
        if isinstance(self.mesh, Grid):
            if self._shared_matrix(C, nodes):
                ctx["multigrid"] = lambda: self.grid_multigrid(scale)
            else:
                ctx["multigrid"] = lambda: self.grid_multigrid(cell_matrices=Ke.detach())
            ctx["free_dofs"] = self.assembler.free_dofs
        return ctx

    @cached_property
    def _near_nullspace(self) -> torch.Tensor:
        return self.assembler.reduce(quantities.rigid_body_modes(self.mesh.nodes).T).T

    # ------------------------------------------------------------------ checks
    def check_constraints(self) -> None:
        """Raise :class:`UnderConstrainedError` naming the rigid-body modes that the fixed dofs
        leave free, for each connected part of the mesh."""
        names = quantities.rigid_mode_names(self.dim)
        for nodes in quantities.connected_node_sets(self.mesh):
            R = quantities.rigid_body_modes(self.mesh.nodes[nodes])  # (n * dim, n_modes)
            dofs = nodes[:, None] * self.dim + torch.arange(self.dim, device=nodes.device)
            Rf = R[self.fixed[dofs.reshape(-1)]]
            s = torch.linalg.svdvals(Rf) if len(Rf) else R.new_zeros(0)
            left = R.shape[1] - int((s > 1e-9 * max(1.0, float(s.max()) if len(s) else 0.0)).sum())
            if left == 0:
                continue
            pure = [
                names[i]
                for i in range(R.shape[1])
                if len(Rf) == 0 or float(Rf[:, i].abs().max()) < 1e-12
            ]
            part = (
                ""
                if len(nodes) == self.mesh.n_nodes
                else f" (in the part containing node {int(nodes[0])})"
            )
            raise UnderConstrainedError(
                f"structure is under-constrained{part}: {left} rigid-body mode(s) left free "
                f"({', '.join(pure) if pure else 'a combination of rigid motions'}); fix more dofs"
            )


class _ScaledSolve(torch.autograd.Function):
    """x = K(s)⁻¹ b on a Grid's pattern, K(s) = Σ_e s_e K0 (fixed dofs reduced), with any
    sparse backend: the solve of :func:`torchfem.linalg.solve_ex`, but the gradient on ``s`` is
    gathered per cell as −λ_eᵀ K0 x_e (:meth:`~torchfem.assembly.Assembler.cell_bilinear`)
    instead of formed on every nonzero (−λ_i x_j) and gathered back to the cells, which cost a
    quarter of a stress design's iteration at 50k cells. First-order, as the solve's own
    gradient is.
    """

    @staticmethod
    def forward(ctx, scale, b, model, backend, context):
        asm = model.assembler
        values = asm.scaled_values(model._reference_stiffness, scale, scale_map=model.scale_map)
        solver = factorize(asm.pattern, values, backend, **context)
        x = solver.solve(b)
        ctx.solver, ctx.model = solver, model
        ctx.save_for_backward(x, b)
        return x, solver.diagnostics()

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_x, _):
        x, b = ctx.saved_tensors
        lam = x if torch.equal(grad_x, b) else ctx.solver.solve(grad_x.contiguous())
        grad_s = grad_b = None
        if ctx.needs_input_grad[0]:
            K0 = ctx.model._reference_stiffness[0]
            grad_s = -ctx.model.assembler.cell_bilinear(K0, lam, x)
        if ctx.needs_input_grad[1]:
            grad_b = lam
        return grad_s, grad_b, None, None, None


class _GridSolve(torch.autograd.Function):
    """Matrix-free solve on a Grid: x = K(s)⁻¹ b with K(s) = Σ_e s_e K0 (fixed dofs masked).

    Forward builds the multigrid hierarchy for ``s`` and keeps it; backward solves the adjoint
    K λ = ∂L/∂x with it (skipped when ∂L/∂x equals b, i.e. for compliance) and returns
    ∂L/∂s_e = −λ_eᵀ K0 x_e (summed over load cases) and ∂L/∂b = λ. First-order only: the
    hierarchy is built from the detached scale, so the backward's own graph would miss ∂K/∂s.
    """

    @staticmethod
    def forward(ctx, scale, b, Ke0, model, options):
        mg = model.grid_multigrid(scale, **options)
        solve_opts = {k: options[k] for k in ("rtol", "max_iter") if k in options}
        x = mg.solve(b, **solve_opts)
        ctx.mg, ctx.solve_opts = mg, solve_opts
        ctx.free = ~model.fixed
        ctx.save_for_backward(x, b, Ke0)
        diagnostics = SolverDiagnostics(
            "multigrid",
            "multigrid",
            int(mg.info["iterations"]),
            float(mg.info["residual"]),
            matrix_free=True,
        )
        return x, diagnostics

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_x, _):
        from .linalg.multigrid import gather

        x, b, Ke0 = ctx.saved_tensors
        mg = ctx.mg
        g = grad_x * ctx.free[:, None].to(grad_x.dtype)
        lam = x if torch.equal(g, b) else mg.solve(g.contiguous(), **ctx.solve_opts)
        grad_s = grad_b = None
        if ctx.needs_input_grad[0]:
            shape, offsets = mg.shape, mg.offsets
            node = (*mg.fine.node_shape, mg.dim, x.shape[1])
            xe = gather(x.reshape(node), shape, offsets)  # (m, kd, k)
            le = gather(lam.reshape(node), shape, offsets)
            m, kd, k = xe.shape
            Kx = xe.transpose(1, 2).reshape(m * k, kd) @ Ke0
            grad_s = -(Kx.reshape(m, k, kd) * le.transpose(1, 2)).sum((1, 2))
        if ctx.needs_input_grad[1]:
            grad_b = lam
        return grad_s, grad_b, None, None, None
