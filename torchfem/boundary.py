"""Boundary conditions of a physics model on a mesh: supports (fixed dofs, with prescribed
displacements) and load cases, set on nodes selected by index, predicate or box, or on boundary
faces (consistent tractions and pressures, recomputed from the node coordinates they act on)."""

from __future__ import annotations

import numbers

import torch

from .errors import TorchFEMError

_AXES = {"x": 0, "y": 1, "z": 2}


class BoundaryConditions:
    """The boundary-condition setters of :class:`~torchfem.Elasticity` (and of models built on
    it, such as :class:`~torchfem.Modal`'s).

    The model provides ``mesh``, ``thickness`` (2D tractions), ``fixed`` (n_dofs,) bool,
    ``_forces`` (a dict from case number to (n_dofs,) nodal loads), ``_surface_loads`` (a list
    of face loads, kept as given so that they can be integrated on other node coordinates) and
    ``_prescribed`` (a list of (dofs, values) set by :meth:`fix`). :meth:`fix` drops the
    model's cached ``assembler``, ``_near_nullspace`` and constraint check, which depend on the
    supports. The setters return the model, so calls chain.
    """

    @property
    def dim(self) -> int:
        return self.mesh.dim

    def _nodes(self, nodes, where, box):
        if nodes is not None and (where is not None or box is not None):
            raise TorchFEMError("give nodes, or where/box, not both")
        if nodes is None and where is None and box is None:
            raise TorchFEMError("select nodes by index, where=predicate or box=(lower, upper)")
        sel = self.mesh.select_nodes(nodes if nodes is not None else where, box=box)
        if len(sel) == 0:
            raise TorchFEMError("the selection matched no nodes")
        return sel

    def _dof_axes(self, dofs) -> list[int]:
        if dofs is None:
            return list(range(self.dim))
        axes = [_AXES[d] if isinstance(d, str) else int(d) for d in dofs]
        if any(a < 0 or a >= self.dim for a in axes):
            raise TorchFEMError(f"dofs must be axes in {'xyz'[: self.dim]}, got {dofs!r}")
        return axes

    def fix(self, nodes=None, *, where=None, box=None, dofs=None, value=0.0) -> BoundaryConditions:
        """Support the selected nodes: all components, or the axes in ``dofs`` (e.g. ``"y"``),
        held at the displacement ``value``.

        Parameters
        ----------
        nodes, where, box : the node selection (see :meth:`add_force`).
        dofs : axes to fix (``"xy"``, ``[0, 2]``); all by default.
        value : prescribed displacement (length units): a scalar for every fixed dof, one per
            axis in ``dofs`` (n_axes,), or one per node and axis (n_selected, n_axes). May
            carry gradients. A dof fixed again takes the later value.

        Examples
        --------
        >>> from torchfem import Elasticity, Grid
        >>> model = Elasticity(Grid((4, 1))).fix(box=([0, 0], [0, 1]))
        >>> _ = model.fix(box=([4, 0], [4, 1]), dofs="x", value=0.01)   # pull the end 0.01
        >>> model.prescribed_displacements().view(-1, 2)[-1].tolist()
        [0.01, 0.0]
        """
        sel = self._nodes(nodes, where, box)
        axes = self._dof_axes(dofs)
        v = torch.as_tensor(value, dtype=self.mesh.dtype, device=self.mesh.device)
        if v.shape not in ((), (len(axes),), (len(sel), len(axes))):
            raise TorchFEMError(
                f"value must be a scalar, ({len(axes)},) or ({len(sel)}, {len(axes)}) for "
                f"{len(sel)} nodes and axes {axes}, got {tuple(v.shape)}"
            )
        if not bool(torch.isfinite(v.detach()).all()):
            raise TorchFEMError("prescribed displacement value must be finite")
        dof = (sel[:, None] * self.dim + torch.tensor(axes, device=sel.device)).reshape(-1)
        fixed = self.fixed.clone()  # not in place: earlier solutions' graphs may hold the mask
        fixed[dof] = True
        self.fixed = fixed
        if v.requires_grad or bool((v != 0).any()) or self._prescribed:
            # entries the new one overrides entirely go (a loop re-fixing stays one entry)
            kept = [(d, u) for d, u in self._prescribed if not bool(torch.isin(d, dof).all())]
            self._prescribed = [*kept, (dof, v.expand(len(sel), len(axes)).reshape(-1))]
        for key in ("assembler", "_near_nullspace", "_constraints_checked"):
            self.__dict__.pop(key, None)
        return self

    def prescribed_displacements(self) -> torch.Tensor | None:
        """The displacements of the fixed dofs set by :meth:`fix` (n_dofs,), zero on free dofs
        and on dofs fixed without a value; ``None`` when all are zero (and carry no gradient),
        so that plain supports cost nothing."""
        if not self._prescribed:
            return None
        u = torch.zeros(self.mesh.n_dofs, dtype=self.mesh.dtype, device=self.mesh.device)
        for dof, v in self._prescribed:  # in call order: a dof fixed again takes the later value
            u = u.index_put((dof,), v)
        if not u.requires_grad and not bool((u != 0).any()):
            return None
        return u

    def add_force(
        self, nodes=None, *, force, where=None, box=None, total: bool = False, case: int = 0
    ) -> BoundaryConditions:
        """Add nodal forces to load case ``case``.

        Parameters
        ----------
        nodes, where, box : the node selection (indices, a predicate on (n, dim) coordinates, or
            a ``(lower, upper)`` box).
        force : (dim,) force on every selected node, or (n_selected, dim) one per node.
        total : ``force`` (dim,) is the total over the selection, split evenly: each of the
            n selected nodes gets ``force / n`` (a distributed load of known resultant).
        case : load case number (0, 1, …).

        Examples
        --------
        >>> from torchfem import Elasticity, Grid
        >>> model = Elasticity(Grid((4, 2)))
        >>> _ = model.add_force(box=([4, 0], [4, 2]), force=[0.0, -3.0], total=True)
        >>> model.forces.view(-1, 2)[:, 1].sum().item(), model.forces.view(-1, 2)[-1, 1].item()
        (-3.0, -1.0)
        """
        sel = self._nodes(nodes, where, box)
        f = torch.as_tensor(force, dtype=self.mesh.dtype, device=self.mesh.device)
        shapes = ((self.dim,),) if total else ((self.dim,), (len(sel), self.dim))
        if f.shape not in shapes:
            valid = " or ".join(map(str, shapes))
            raise TorchFEMError(
                f"force must have shape {valid}{' with total=True' if total else ''}, "
                f"got {tuple(f.shape)}"
            )
        if not bool(torch.isfinite(f).all()):
            raise TorchFEMError(f"force must be finite, got {f.tolist()}")
        if total:
            f = f / len(sel)
        F = self._case(case).view(-1, self.dim)
        F.index_add_(0, sel, f.expand(len(sel), self.dim))
        return self

    def add_traction(self, faces: torch.Tensor, traction, case: int = 0) -> BoundaryConditions:
        """Add the consistent nodal loads ∫ N t dA of a traction (force per area; per length on
        2D edges, times the thickness) on boundary ``faces`` (from :meth:`Mesh.select_faces`).

        ``traction`` is (dim,) for every face or (n_faces, dim). The loads are integrated on the
        node coordinates of each solve, so with ``Elasticity.solve(nodes=...)`` they follow the
        moved faces (a fixed force per area of the current surface).
        """
        t = torch.as_tensor(traction, dtype=self.mesh.dtype, device=self.mesh.device)
        faces = self._check_faces(faces, "traction")
        if t.shape not in ((self.dim,), (len(faces), self.dim)):
            raise TorchFEMError(
                f"traction must have shape ({self.dim},) or ({len(faces)}, {self.dim}), "
                f"got {tuple(t.shape)}"
            )
        return self._add_surface_load("traction", faces, t, case)

    def add_pressure(self, faces: torch.Tensor, pressure, case: int = 0) -> BoundaryConditions:
        """Add the consistent nodal loads −∫ N p n dA of a pressure p (force per area) on
        boundary ``faces`` (2D edges or 3D faces, outward-oriented, from
        :meth:`Mesh.select_faces`), n the outward normal of the face.

        A positive ``pressure`` pushes on the surface (a gas pressure outside the body), a
        negative one pulls it outward. ``pressure`` is a scalar or one per face (n_faces,); it
        may carry gradients. The normals and areas are those of the node coordinates of each
        solve (follower loads), so ``Elasticity.solve(nodes=...)`` differentiates them too.

        Examples
        --------
        >>> import torch
        >>> from torchfem import Elasticity, Grid
        >>> model = Elasticity(Grid((2, 2)))
        >>> top = model.mesh.select_faces(box=([0, 2], [2, 2]))
        >>> _ = model.add_pressure(top, 3.0)                  # 3 per length down on y = 2
        >>> model.forces.view(-1, 2).sum(0).tolist()          # resultant: -3 × edge length 2
        [0.0, -6.0]
        """
        p = torch.as_tensor(pressure, dtype=self.mesh.dtype, device=self.mesh.device)
        faces = self._check_faces(faces, "pressure")
        if p.shape not in ((), (len(faces),)):
            raise TorchFEMError(
                f"pressure must be a scalar or ({len(faces)},) one per face, got {tuple(p.shape)}"
            )
        return self._add_surface_load("pressure", faces, p, case)

    def _check_faces(self, faces, what: str) -> torch.Tensor:
        faces = torch.as_tensor(faces, device=self.mesh.device)
        if faces.dim() != 2 or len(faces) == 0:
            raise TorchFEMError(f"no faces selected for the {what}")
        sizes = sorted({len(f) for f in self.mesh.element.faces})
        if faces.shape[1] not in sizes or torch.is_floating_point(faces):
            raise TorchFEMError(
                f"faces of {self.mesh.cell_type} cells have {sizes} nodes (int ids), "
                f"got {tuple(faces.shape)} of {faces.dtype}"
            )
        if int(faces.min()) < 0 or int(faces.max()) >= self.mesh.n_nodes:
            raise TorchFEMError(f"face node index out of range [0, {self.mesh.n_nodes - 1}]")
        return faces.long()

    def _add_surface_load(self, kind, faces, value, case) -> BoundaryConditions:
        if not bool(torch.isfinite(value.detach()).all()):
            raise TorchFEMError(f"{kind} must be finite")
        if self.dim == 2:
            self._thickness_scalar()
        self._case(case)  # the case exists from now on
        self._surface_loads.append((kind, faces, value, int(case)))
        return self

    def surface_loads(self, nodes: torch.Tensor | None = None) -> torch.Tensor | None:
        """Consistent nodal loads (n_cases, n_dofs) of the tractions and pressures, integrated
        on ``nodes`` (n_nodes, dim; the mesh's by default), differentiable in them; ``None``
        when there are none."""
        if not self._surface_loads:
            return None
        x = self.mesh.nodes if nodes is None else nodes
        n_cases = max(self._forces) + 1
        F = [x.new_zeros(self.mesh.n_nodes, self.dim) for _ in range(n_cases)]
        for kind, faces, value, case in self._surface_loads:
            face_el = self.mesh.element.face_element(tuple(range(faces.shape[1])))
            coords = x[faces]
            if kind == "traction":
                loads = face_el.face_load(coords, value)
            else:
                loads = face_el.face_pressure_load(coords, value)
            if self.dim == 2:
                loads = loads * self._thickness_scalar()
            F[case] = F[case].index_add(0, faces.reshape(-1), loads.reshape(-1, self.dim))
        return torch.stack(F).reshape(n_cases, -1)

    def _thickness_scalar(self):
        """The 2D thickness as a float or 0-dim tensor (its gradient kept)."""
        if isinstance(self.thickness, torch.Tensor) and self.thickness.dim() > 0:
            raise TorchFEMError("tractions and pressures on 2D meshes need a scalar thickness")
        return self.thickness

    def _case(self, case: int) -> torch.Tensor:
        if isinstance(case, bool) or not isinstance(case, numbers.Integral) or case < 0:
            raise TorchFEMError(f"case must be a load case number 0, 1, …, got {case!r}")
        case = int(case)
        if case not in self._forces:
            self._forces[case] = torch.zeros(
                self.mesh.n_dofs, dtype=self.mesh.dtype, device=self.mesh.device
            )
        return self._forces[case]

    @property
    def forces(self) -> torch.Tensor:
        """Load cases as (n_cases, n_dofs) on the mesh's own nodes; cases are numbered
        0 … n_cases − 1."""
        return self.load_vector()

    def load_vector(self, nodes: torch.Tensor | None = None) -> torch.Tensor:
        """Load cases (n_cases, n_dofs): the nodal forces plus the surface loads integrated on
        ``nodes`` (n_nodes, dim; the mesh's by default). A model loaded by prescribed
        displacements alone has one case of zero forces."""
        if not self._forces:
            if self.prescribed_displacements() is not None:
                return self.mesh.nodes.new_zeros(1, self.mesh.n_dofs)
            raise TorchFEMError(
                "no loads: call add_force, add_traction or add_pressure, or fix(..., value=) first"
            )
        n = max(self._forces) + 1
        F = torch.stack([self._case(c) for c in range(n)])
        surface = self.surface_loads(nodes)
        return F if surface is None else F + surface
