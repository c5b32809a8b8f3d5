"""Meshes of one cell type, and the structured :class:`Grid` special case.

A mesh is ``nodes`` (n_nodes, dim) float and ``cells`` (n_cells, nodes_per_cell) long, with a
meshio cell type name. Node numbering is never changed behind the user's back.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import cached_property

import numpy as np
import torch

from .elements import Element, cell_type_for, element_for
from .errors import TorchFEMError

Selector = Callable[[torch.Tensor], torch.Tensor] | torch.Tensor | Sequence[int] | np.ndarray


class Mesh:
    """An unstructured mesh of one cell type.

    Parameters
    ----------
    nodes : (n_nodes, dim) coordinates.
    cells : (n_cells, k) node indices per cell, in meshio/VTK local order.
    cell_type : meshio name; inferred from ``dim`` and ``k`` when omitted.
    validate : check indices, unused nodes and inverted or degenerate cells (raises
        :class:`TorchFEMError`).

    Examples
    --------
    >>> import torch
    >>> m = Mesh(torch.tensor([[0., 0.], [1, 0], [1, 1], [0, 1]]), torch.tensor([[0, 1, 2, 3]]))
    >>> m.cell_type, m.n_dofs
    ('quad', 8)
    """

    def __init__(self, nodes, cells, cell_type: str | None = None, *, validate: bool = True):
        nodes = torch.as_tensor(nodes)
        if not torch.is_floating_point(nodes):
            nodes = nodes.double()
        cells = torch.as_tensor(cells, device=nodes.device).long()
        if nodes.dim() != 2 or nodes.shape[1] not in (2, 3):
            raise TorchFEMError(f"nodes must be (n_nodes, 2|3), got {tuple(nodes.shape)}")
        if cells.dim() != 2 or len(cells) == 0:
            raise TorchFEMError(
                f"cells must be a non-empty (n_cells, k) array, got {tuple(cells.shape)}"
            )
        self.nodes = nodes
        self.cells = cells
        self.cell_type = cell_type or cell_type_for(nodes.shape[1], cells.shape[1])
        self.element: Element = element_for(self.cell_type)
        if self.element.dim != self.dim or self.element.n_nodes != cells.shape[1]:
            raise TorchFEMError(
                f"cell type {self.cell_type!r} needs {self.element.n_nodes} nodes in "
                f"{self.element.dim}D, got {cells.shape[1]} in {self.dim}D"
            )
        if validate:
            self.validate()

    # ------------------------------------------------------------------ basic properties
    @property
    def dim(self) -> int:
        return self.nodes.shape[1]

    @property
    def n_nodes(self) -> int:
        return self.nodes.shape[0]

    @property
    def n_cells(self) -> int:
        return self.cells.shape[0]

    @property
    def n_dofs(self) -> int:
        return self.n_nodes * self.dim

    @property
    def device(self) -> torch.device:
        return self.nodes.device

    @property
    def dtype(self) -> torch.dtype:
        return self.nodes.dtype

    def cell_coords(self, nodes: torch.Tensor | None = None) -> torch.Tensor:
        """Coordinates per cell, (n_cells, k, dim); ``nodes`` overrides the mesh's (for shape
        derivatives)."""
        return (self.nodes if nodes is None else nodes)[self.cells]

    @cached_property
    def cell_dofs(self) -> torch.Tensor:
        """Global dof indices per cell, (n_cells, k * dim), interleaved per node."""
        d = self.dim
        return (self.cells[:, :, None] * d + torch.arange(d, device=self.device)).reshape(
            self.n_cells, -1
        )

    def centroids(self) -> torch.Tensor:
        """Cell centroids (n_cells, dim) (mean of the corner nodes' isoparametric centre)."""
        N = torch.as_tensor(
            self.element.shape(self.element.centroid), dtype=self.dtype, device=self.device
        )[0]
        return torch.einsum("a,cad->cd", N, self.cell_coords())

    def volumes(self, nodes: torch.Tensor | None = None) -> torch.Tensor:
        """Cell volumes (areas in 2D), (n_cells,)."""
        return self.element.volume(self.cell_coords(nodes))

    def to(self, device=None, dtype=None) -> Mesh:
        """A copy on another device / float dtype (cells stay long)."""
        new = object.__new__(type(self))
        cached = {"cell_dofs", "boundary_faces"}  # device-bound caches are rebuilt lazily
        new.__dict__.update({k: v for k, v in self.__dict__.items() if k not in cached})
        new.nodes = self.nodes.to(device=device, dtype=dtype)
        new.cells = self.cells.to(device=device)
        return new

    # ------------------------------------------------------------------ validation
    def validate(self) -> None:
        """Raise :class:`TorchFEMError` for out-of-range indices, unused nodes, non-finite
        coordinates, and inverted or degenerate cells (Jacobian ≤ 0 at a quadrature point)."""
        if not torch.isfinite(self.nodes).all():
            raise TorchFEMError("node coordinates contain NaN or inf")
        lo, hi = int(self.cells.min()), int(self.cells.max())
        if lo < 0 or hi >= self.n_nodes:
            raise TorchFEMError(f"cell node index out of range [0, {self.n_nodes - 1}]: {lo}..{hi}")
        used = torch.zeros(self.n_nodes, dtype=torch.bool, device=self.device)
        used[self.cells.reshape(-1)] = True
        if not used.all():
            unused = torch.nonzero(~used).reshape(-1)
            raise TorchFEMError(
                f"{len(unused)} unused nodes (e.g. {unused[:5].tolist()}); remove them with "
                "Mesh.without_unused_nodes()"
            )
        detJ = self.element.jacobian_determinants(self.cell_coords())
        scale = (self.nodes.max(0).values - self.nodes.min(0).values).max() ** self.dim
        bad = (detJ <= 1e-12 * scale).any(dim=1)
        if bad.any():
            idx = torch.nonzero(bad).reshape(-1)
            kind = "inverted" if (detJ[idx] < 0).any() else "degenerate"
            raise TorchFEMError(
                f"{len(idx)} {kind} cells (Jacobian <= 0 at a quadrature point), e.g. cells "
                f"{idx[:5].tolist()}; check node order ({self.cell_type} uses VTK order)"
            )

    def without_unused_nodes(self) -> Mesh:
        """A new mesh without unreferenced nodes (nodes are renumbered: this is explicit)."""
        used = torch.unique(self.cells)
        remap = torch.full((self.n_nodes,), -1, dtype=torch.long, device=self.device)
        remap[used] = torch.arange(len(used), device=self.device)
        return Mesh(self.nodes[used], remap[self.cells], self.cell_type)

    # ------------------------------------------------------------------ selection
    def select_nodes(self, where: Selector | None = None, *, box=None, tol: float | None = None):
        """Indices of nodes chosen by a predicate on coordinates, a box, a mask or indices.

        ``where`` may be a callable ``f(x) -> bool mask`` with ``x`` (n_nodes, dim), a bool mask,
        or an index list. ``box`` is ``(lower, upper)`` corners, inclusive up to ``tol`` (default
        1e-9 × mesh size). Both given: their intersection.
        """
        return _select(self.nodes, where, box, tol, self._tol())

    def select_cells(self, where: Selector | None = None, *, box=None, tol: float | None = None):
        """Indices of cells whose centroid satisfies the predicate / lies in the box."""
        return _select(self.centroids(), where, box, tol, self._tol())

    def _tol(self) -> float:
        return 1e-9 * float((self.nodes.max(0).values - self.nodes.min(0).values).max())

    @cached_property
    def boundary_faces(self) -> torch.Tensor:
        """Faces that belong to exactly one cell, (n_faces, nodes_per_face), outward-oriented."""
        el = self.element
        sizes = {len(f) for f in el.faces}
        out = []
        for size in sorted(sizes):
            local = [f for f in el.faces if len(f) == size]
            faces = self.cells[:, torch.tensor(local, device=self.device)].reshape(-1, size)
            key = torch.sort(faces, dim=1).values
            _, inverse, counts = torch.unique(key, dim=0, return_inverse=True, return_counts=True)
            out.append(faces[counts[inverse] == 1])
        if len(out) > 1:
            raise TorchFEMError(
                "mixed face types (wedges): use torchfem.mesh_tools.boundary_faces_by_size(mesh)"
            )
        return out[0]

    def select_faces(self, where: Selector | None = None, *, box=None, tol: float | None = None):
        """Boundary faces (n_sel, nodes_per_face) whose nodes all satisfy the predicate / box."""
        chosen = torch.zeros(self.n_nodes, dtype=torch.bool, device=self.device)
        chosen[self.select_nodes(where, box=box, tol=tol)] = True
        faces = self.boundary_faces
        mask = chosen[faces].all(dim=1)
        return faces[mask]

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.n_nodes} nodes, {self.n_cells} {self.cell_type} cells)"


def _select(points, where, box, tol, default_tol):
    mask = torch.ones(len(points), dtype=torch.bool, device=points.device)
    if where is not None:
        if callable(where):
            m = torch.as_tensor(where(points), device=points.device)
        else:
            m = torch.as_tensor(where, device=points.device)
        if m.dtype == torch.bool:
            if m.shape != mask.shape:
                raise TorchFEMError(
                    f"selection mask has shape {tuple(m.shape)}, need ({len(points)},)"
                )
            mask &= m
        else:
            m = m.long().reshape(-1)
            if len(m) and (m.min() < 0 or m.max() >= len(points)):
                raise TorchFEMError(f"selection index out of range [0, {len(points) - 1}]")
            sel = torch.zeros_like(mask)
            sel[m] = True
            mask &= sel
    if box is not None:
        lo, hi = (torch.as_tensor(b, dtype=points.dtype, device=points.device) for b in box)
        t = default_tol if tol is None else tol
        mask &= ((points >= lo - t) & (points <= hi + t)).all(dim=1)
    return torch.nonzero(mask).reshape(-1)


class Grid(Mesh):
    """Structured grid of unit-shaped quads (2D) or hexes (3D).

    Parameters
    ----------
    shape : cells per axis, ``(nelx, nely)`` or ``(nelx, nely, nelz)``.
    cell_size : edge length, a float or one per axis.
    origin : coordinates of the first node.

    Notes
    -----
    Cells and nodes are numbered in C order over ``(x, y[, z])`` (last axis fastest), so a per-cell
    field reshapes to ``grid.shape`` and a per-node field to ``grid.node_shape``, indexed
    ``[ix, iy(, iz)]``. All cells share one element matrix, which fast paths use.

    Examples
    --------
    >>> g = Grid((4, 2), cell_size=0.5)
    >>> g.n_nodes, g.n_cells, g.node_shape
    (15, 8, (5, 3))
    """

    def __init__(self, shape, cell_size=1.0, origin=None, *, dtype=torch.float64, device=None):
        shape = tuple(int(s) for s in shape)
        if len(shape) not in (2, 3) or min(shape) < 1:
            raise TorchFEMError(f"grid shape must be 2 or 3 positive ints, got {shape}")
        dim = len(shape)
        h = np.broadcast_to(np.asarray(cell_size, dtype=float), (dim,)).copy()
        if (h <= 0).any():
            raise TorchFEMError(f"cell_size must be positive, got {cell_size}")
        o = np.zeros(dim) if origin is None else np.asarray(origin, dtype=float)
        self.shape = shape
        self.cell_size = tuple(h.tolist())
        self.origin = tuple(o.tolist())
        axes = [
            torch.arange(n + 1, dtype=dtype, device=device) * hh + oo
            for n, hh, oo in zip(shape, h, o, strict=True)
        ]
        nodes = torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1).reshape(-1, dim)
        ids = torch.arange(nodes.shape[0], device=device).reshape(self.node_shape)
        if dim == 2:
            c = ids[:-1, :-1], ids[1:, :-1], ids[1:, 1:], ids[:-1, 1:]
        else:
            c = (
                ids[:-1, :-1, :-1],
                ids[1:, :-1, :-1],
                ids[1:, 1:, :-1],
                ids[:-1, 1:, :-1],
                ids[:-1, :-1, 1:],
                ids[1:, :-1, 1:],
                ids[1:, 1:, 1:],
                ids[:-1, 1:, 1:],
            )
        cells = torch.stack([x.reshape(-1) for x in c], dim=1)
        super().__init__(nodes, cells, "quad" if dim == 2 else "hexahedron", validate=False)

    @property
    def node_shape(self) -> tuple[int, ...]:
        return tuple(n + 1 for n in self.shape)

    @property
    def size(self) -> tuple[float, ...]:
        """Physical extent per axis."""
        return tuple(n * h for n, h in zip(self.shape, self.cell_size, strict=True))

    def reference_cell(self) -> torch.Tensor:
        """Coordinates of one cell (1, k, dim); every cell is a translate of it."""
        return self.cell_coords()[:1] - self.nodes[self.cells[0, 0]]

    def to(self, device=None, dtype=None) -> Grid:
        return Grid(
            self.shape, self.cell_size, self.origin, dtype=dtype or self.dtype, device=device
        )

    def __repr__(self) -> str:
        return f"Grid(shape={self.shape}, cell_size={self.cell_size}, origin={self.origin})"
