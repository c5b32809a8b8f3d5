"""Mesh conversions: split hexahedra into tetrahedra or wedges, raise linear cells to quadratic,
and build wedge layers between two triangulated surfaces.

Each function returns a new :class:`~torchfem.Mesh`. The corner nodes keep their numbers (new
mid-edge nodes are appended after them), and node coordinates stay torch tensors computed from the
input's, so gradients with respect to them flow through the conversion.

Examples
--------
>>> from torchfem import Grid
>>> from torchfem.mesh_tools import hex_to_tetra
>>> tets = hex_to_tetra(Grid((2, 1, 1)), order=2)
>>> tets.cell_type, tets.n_cells, tets.n_nodes
('tetra10', 12, 45)
"""

from __future__ import annotations

import numpy as np
import torch

from .elements import Quad8, Tetra10, Tri6, Wedge15
from .errors import TorchFEMError
from .mesh import Mesh

# Local ids of the H8's corners by their (x, y, z) bits on the reference cube (VTK order).
_HEX_ID = {(0, 0, 0): 0, (1, 0, 0): 1, (1, 1, 0): 2, (0, 1, 0): 3,
           (0, 0, 1): 4, (1, 0, 1): 5, (1, 1, 1): 6, (0, 1, 1): 7}  # fmt: skip


def _kuhn_tets() -> np.ndarray:
    """The six tetrahedra of Kuhn's (Freudenthal's) split of the cube along the diagonal 0–6,
    as H8-local ids (6, 4), each positively oriented. Every cube of a grid splits its faces
    along the diagonals through its lowest corner, so neighbours' faces match."""
    tets = []
    for perm in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)):
        b = [0, 0, 0]
        path = [_HEX_ID[tuple(b)]]
        for axis in perm:
            b[axis] = 1
            path.append(_HEX_ID[tuple(b)])
        x = (np.array([k for k, _ in sorted(_HEX_ID.items(), key=lambda kv: kv[1])]))[path]
        if np.linalg.det((x[1:] - x[0]).astype(float)) < 0:
            path[1], path[2] = path[2], path[1]
        tets.append(path)
    return np.array(tets)


_KUHN = _kuhn_tets()
_HEX_WEDGES = np.array([[0, 1, 2, 4, 5, 6], [0, 2, 3, 4, 6, 7]])
_QUAD_TRIANGLES = np.array([[0, 1, 2], [0, 2, 3]])


def _require(mesh: Mesh, cell_types: tuple[str, ...], what: str) -> None:
    if mesh.cell_type not in cell_types:
        raise TorchFEMError(f"{what} needs a mesh of {cell_types} cells, got {mesh.cell_type!r}")


def boundary_faces_by_size(mesh: Mesh) -> dict[int, torch.Tensor]:
    """Faces that belong to exactly one cell, grouped by nodes per face, outward-oriented:
    ``{nodes_per_face: (n_faces, nodes_per_face)}``. Wedges have triangle and quadrilateral
    faces, so :attr:`Mesh.boundary_faces` (one face type) does not apply to them."""
    faces_of = mesh.element.faces
    out = {}
    for size in sorted({len(f) for f in faces_of}):
        local = torch.tensor([f for f in faces_of if len(f) == size], device=mesh.device)
        faces = mesh.cells[:, local].reshape(-1, size)
        key = torch.sort(faces, dim=1).values
        _, inverse, counts = torch.unique(key, dim=0, return_inverse=True, return_counts=True)
        out[size] = faces[counts[inverse] == 1]
    return out


def _check_conforming(hexes: Mesh, split: Mesh) -> None:
    """A split conforms when each boundary quad of the hex mesh became two boundary triangles or
    stayed one quad, and no interior face was left unmatched between neighbours."""
    faces = boundary_faces_by_size(split)
    n = len(faces.get(3, ())) / 2 + len(faces.get(4, ()))
    if n != len(hexes.boundary_faces):
        raise TorchFEMError(
            "the hexahedra are not oriented consistently (split faces do not match between "
            "neighbours); convert a Grid or a mapped grid, whose cells share local orientation"
        )


def _split(mesh: Mesh, pattern: np.ndarray, cell_type: str, conforming: bool) -> Mesh:
    """Every cell of ``mesh`` replaced by the cells ``pattern`` (n_sub, nodes) of its local
    node ids, cell ``n_sub * c + k`` the k-th of cell c, on the same nodes. Unless the split is
    ``conforming`` by construction, checks that it matches between neighbours."""
    local = torch.as_tensor(pattern, device=mesh.device)
    cells = mesh.cells[:, local].reshape(-1, pattern.shape[1])
    split = Mesh(mesh.nodes, cells, cell_type, validate=False)
    if not conforming:
        _check_conforming(mesh, split)
    return split


def hex_to_tetra(mesh: Mesh, order: int = 1) -> Mesh:
    """Split every hexahedron into six tetrahedra (Kuhn's split along its 0–6 diagonal).

    Parameters
    ----------
    mesh : hexahedron mesh whose cells share local orientation, e.g. a 3D
        :class:`~torchfem.Grid` or a grid with moved nodes (checked: the split must conform).
    order : 1 for T4 (``"tetra"``), 2 for T10 (``"tetra10"``, mid-edge nodes appended).

    Returns
    -------
    Mesh with ``6 * n_cells`` cells; cell ``6 * c + k`` is the k-th tetrahedron of hexahedron c.
    """
    _require(mesh, ("hexahedron",), "hex_to_tetra")
    return _finish(_split(mesh, _KUHN, "tetra", conforming=False), order)


def hex_to_wedge(mesh: Mesh, order: int = 1) -> Mesh:
    """Split every hexahedron into two wedges whose triangles lie in its bottom (nodes 0–3) and
    top (4–7) faces, split along the 0–2 diagonal; for a Grid, the triangles are normal to z.

    Parameters
    ----------
    mesh : hexahedron mesh whose cells share local orientation (checked).
    order : 1 for W6 (``"wedge"``), 2 for W15 (``"wedge15"``, mid-edge nodes appended).

    Returns
    -------
    Mesh with ``2 * n_cells`` cells; cell ``2 * c + k`` is the k-th wedge of hexahedron c.
    """
    _require(mesh, ("hexahedron",), "hex_to_wedge")
    return _finish(_split(mesh, _HEX_WEDGES, "wedge", conforming=False), order)


def quad_to_triangle(mesh: Mesh, order: int = 1) -> Mesh:
    """Split every quadrilateral of a 2D mesh into two triangles along its 0–2 diagonal.

    Parameters
    ----------
    mesh : ``"quad"`` mesh (any: each quad's split lies inside it, so the result conforms).
    order : 1 for T3 (``"triangle"``), 2 for T6 (``"triangle6"``, mid-edge nodes appended).

    Returns
    -------
    Mesh with ``2 * n_cells`` cells; cell ``2 * c + k`` is the k-th triangle of quad c.
    """
    _require(mesh, ("quad",), "quad_to_triangle")
    return _finish(_split(mesh, _QUAD_TRIANGLES, "triangle", conforming=True), order)


def layered_wedges(lower, upper, triangles, layers: int = 1, order: int = 1) -> Mesh:
    """Wedges filling the wall between two triangulated surfaces with the same connectivity.

    Parameters
    ----------
    lower, upper : (n_vertices, 3) vertex positions of the two surfaces (torch tensors keep
        their gradients); vertex i of ``lower`` faces vertex i of ``upper``.
    triangles : (n_triangles, 3) vertex ids, counter-clockwise seen from ``upper``'s side.
    layers : wedge layers through the thickness.
    order : 1 for W6, 2 for W15.

    Returns
    -------
    Mesh of ``layers * n_triangles`` wedges; nodes are the ``layers + 1`` interpolated surfaces,
    layer by layer (node ``k * n_vertices + i`` is vertex i of surface k, ``lower`` first).
    """
    lower = torch.as_tensor(lower)
    upper = torch.as_tensor(upper, dtype=lower.dtype, device=lower.device)
    tri = torch.as_tensor(triangles, device=lower.device).long()
    if lower.dim() != 2 or lower.shape[1] != 3 or upper.shape != lower.shape:
        raise TorchFEMError(
            f"lower and upper must both be (n_vertices, 3), got {tuple(lower.shape)} and "
            f"{tuple(upper.shape)}"
        )
    if tri.dim() != 2 or tri.shape[1] != 3 or len(tri) == 0:
        raise TorchFEMError(f"triangles must be (n_triangles, 3), got {tuple(tri.shape)}")
    if int(layers) < 1:
        raise TorchFEMError(f"layers must be a positive int, got {layers}")
    n = len(lower)
    t = torch.linspace(0, 1, int(layers) + 1, dtype=lower.dtype, device=lower.device)
    nodes = (lower[None] + t[:, None, None] * (upper - lower)[None]).reshape(-1, 3)
    k = torch.arange(int(layers), device=lower.device)[:, None, None] * n
    cells = torch.cat([tri[None] + k, tri[None] + k + n], dim=2).reshape(-1, 6)
    try:
        wedges = Mesh(nodes, cells, "wedge")
    except TorchFEMError as exc:
        raise TorchFEMError(
            f"{exc}; are the triangles counter-clockwise seen from the upper surface?"
        ) from None
    return _finish(wedges, order)


_QUADRATIC = {"tetra": Tetra10, "wedge": Wedge15, "triangle": Tri6, "quad": Quad8}


def _finish(mesh: Mesh, order: int) -> Mesh:
    if order == 1:
        mesh.validate()
        return mesh
    if order == 2:
        return to_quadratic(mesh)
    raise TorchFEMError(f"order must be 1 or 2, got {order!r}")


def to_quadratic(mesh: Mesh) -> Mesh:
    """Add a node at the middle of every edge: ``"tetra"`` → ``"tetra10"``, ``"wedge"`` →
    ``"wedge15"``, ``"triangle"`` → ``"triangle6"``, ``"quad"`` → ``"quad8"``.

    Existing nodes keep their numbers; the mid-edge nodes follow, numbered by sorted edge
    (lowest corner id first). Edges stay straight: midpoints are averages of their corners.
    """
    _require(mesh, tuple(_QUADRATIC), "to_quadratic")
    quad = _QUADRATIC[mesh.cell_type]
    # the corners joined by each mid-edge node of the quadratic element, in its local order
    corners = mesh.element.ref_nodes
    pairs = np.array([(i, j) for i in range(len(corners)) for j in range(i + 1, len(corners))])
    middles = (corners[pairs[:, 0]] + corners[pairs[:, 1]]) / 2
    ends = [pairs[np.abs(middles - a).sum(1).argmin()] for a in quad.ref_nodes[len(corners) :]]
    ends = torch.as_tensor(np.array(ends), device=mesh.device)
    edges = mesh.cells[:, ends]  # (m, n_edges, 2)
    key = torch.sort(edges, dim=-1).values.reshape(-1, 2)
    unique, inverse = torch.unique(key, dim=0, return_inverse=True)
    mid = 0.5 * (mesh.nodes[unique[:, 0]] + mesh.nodes[unique[:, 1]])
    nodes = torch.cat([mesh.nodes, mid])
    cells = torch.cat([mesh.cells, mesh.n_nodes + inverse.reshape(mesh.n_cells, -1)], dim=1)
    return Mesh(nodes, cells, quad.cell_type)
