"""Boundary conditions of a physics model on a mesh: supports (fixed dofs) and load cases, set
on nodes selected by index, predicate or box, or on boundary faces (consistent tractions)."""

from __future__ import annotations

import numbers

import torch

from .errors import TorchFEMError

_AXES = {"x": 0, "y": 1, "z": 2}


class BoundaryConditions:
    """The boundary-condition setters of :class:`~torchfem.Elasticity` (and of models built on
    it, such as :class:`~torchfem.Modal`'s).

    The model provides ``mesh``, ``thickness`` (2D tractions), ``fixed`` (n_dofs,) bool and
    ``_forces`` (a dict from case number to (n_dofs,) loads). :meth:`fix` drops the model's
    cached ``assembler``, ``_near_nullspace`` and constraint check, which depend on the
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

    def fix(self, nodes=None, *, where=None, box=None, dofs=None) -> BoundaryConditions:
        """Clamp the selected nodes (all components, or the axes in ``dofs``, e.g. ``"y"``)."""
        sel = self._nodes(nodes, where, box)
        for a in self._dof_axes(dofs):
            self.fixed[sel * self.dim + a] = True
        for key in ("assembler", "_near_nullspace", "_constraints_checked"):
            self.__dict__.pop(key, None)
        return self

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

        Example
        -------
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
        """Add consistent nodal loads ∫ N t dA of a traction (force per area; per length on 2D
        edges) on boundary ``faces`` (from :meth:`Mesh.select_faces`)."""
        if len(faces) == 0:
            raise TorchFEMError("no faces selected for the traction")
        t = torch.as_tensor(traction, dtype=self.mesh.dtype, device=self.mesh.device)
        face_el = self.mesh.element.face_element(tuple(range(faces.shape[1])))
        loads = face_el.face_load(self.mesh.nodes[faces], t)
        if self.dim == 2:
            loads = loads * self._thickness_scalar()
        F = self._case(case).view(-1, self.dim)
        F.index_add_(0, faces.reshape(-1), loads.reshape(-1, self.dim))
        return self

    def _thickness_scalar(self) -> float:
        if isinstance(self.thickness, torch.Tensor) and self.thickness.dim() > 0:
            raise TorchFEMError("tractions on 2D meshes need a scalar thickness")
        return float(self.thickness)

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
        """Load cases as (n_cases, n_dofs); cases are numbered 0 … n_cases − 1."""
        if not self._forces:
            raise TorchFEMError("no loads: call add_force or add_traction first")
        n = max(self._forces) + 1
        return torch.stack([self._case(c) for c in range(n)])
