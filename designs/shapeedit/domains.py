"""Domain decomposition of a tet mesh for shape edits (paper 004 §4).

Every cell belongs to exactly one domain; nodes on an interface belong to both sides. A domain
is of one of two kinds:

* ``"R"`` (scalable): moves, turns and scales as a whole along its own axes (its *frame*: the
  first axis along the part, like the paper's bone; the origin on that axis). Its stiffness is
  a closed-form function of its three scale factors (:mod:`torchfem.domain_stiffness`).
* ``"F"`` (blending): its nodes follow a blend of the transforms of the R domains it touches,
  with weights harmonic over the domain, 1 on the interface with one R domain and 0 on the
  others (§4), so the surface stays continuous; its stiffness is assembled from coordinates.

Two R domains may not touch (scaling one would tear the mesh), nor two F domains (each would
blend the shared nodes its own way): put a blending domain between scalable ones.

Three ways to build one: :meth:`Domains.from_labels` (a label per cell, e.g. from a file),
:meth:`Domains.from_planes` (cuts across the part, each widened into a blending slab), and
:meth:`Domains.from_skeleton` (bones; a region grown along each bone while its cells' skinning
weights stay above a threshold, §4's rule; the rest blends).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from torchfem.errors import TorchFEMError

__all__ = ["Domains"]


@dataclass(frozen=True, eq=False)
class Domains:
    """A decomposition of a mesh's cells into scalable (R) and blending (F) domains.

    Attributes
    ----------
    labels : (n_cells,) int domain of every cell.
    kinds : ``"R"`` or ``"F"`` per domain.
    names : one name per domain (edits address domains by name or index).
    origins : (n_domains, 3) origin of each domain's frame (scaling keeps it fixed).
    axes : (n_domains, 3, 3) orthonormal axes of each frame, as columns; axis 0 runs along
        the part (a bone), so the optimizer scales axes 1 and 2 (the cross-section).
    """

    labels: np.ndarray
    kinds: tuple[str, ...]
    names: tuple[str, ...]
    origins: np.ndarray
    axes: np.ndarray

    @property
    def n_domains(self) -> int:
        return len(self.kinds)

    def index(self, domain) -> int:
        """The index of a domain given by name or index."""
        if isinstance(domain, str):
            if domain not in self.names:
                raise TorchFEMError(f"no domain named {domain!r}; domains: {', '.join(self.names)}")
            return self.names.index(domain)
        d = int(domain)
        if not 0 <= d < self.n_domains:
            raise TorchFEMError(f"domain index {d} out of range 0..{self.n_domains - 1}")
        return d

    def scalable(self) -> list[int]:
        return [d for d, k in enumerate(self.kinds) if k == "R"]

    def summary(self) -> str:
        counts = np.bincount(self.labels, minlength=self.n_domains)
        return ", ".join(
            f"{n} ({k}, {c} cells)" for n, k, c in zip(self.names, self.kinds, counts, strict=True)
        )

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_labels(cls, mesh, labels, kinds=None, names=None, axes=None) -> Domains:
        """Domains from a label per cell (0 … n − 1, each used).

        ``kinds`` defaults to every domain that touches two or more others blending (``"F"``)
        and the rest scalable; ``axes`` (n, 3, 3) default to each domain's principal axes
        (the longest first), origins to its centroid.
        """
        labels = np.asarray(labels)
        if labels.shape != (mesh.n_cells,) or not np.issubdtype(labels.dtype, np.integer):
            raise TorchFEMError(
                f"labels must be {mesh.n_cells} integers (one per cell), got shape "
                f"{labels.shape} of {labels.dtype}"
            )
        n = int(labels.max()) + 1 if len(labels) else 0
        used = np.bincount(labels, minlength=n) if n else np.zeros(0)
        if len(labels) and (labels.min() < 0 or (used == 0).any()):
            raise TorchFEMError("labels must number the domains 0 … n − 1, each used at least once")
        touching = _touching(mesh, labels, n)
        if kinds is None:
            kinds = tuple("F" if len(touching[d]) >= 2 else "R" for d in range(n))
        kinds = tuple(str(k).upper() for k in kinds)
        if len(kinds) != n or set(kinds) - {"R", "F"}:
            raise TorchFEMError(f"kinds must be {n} of 'R'/'F', got {kinds}")
        names = tuple(names) if names is not None else _default_names(kinds)
        if len(names) != n or len(set(names)) != n:
            raise TorchFEMError(f"names must be {n} distinct strings, got {names}")
        _check_kinds(kinds, names, touching)
        nodes = mesh.nodes.detach().cpu().numpy()
        centroids = mesh.centroids().detach().cpu().numpy()
        volumes = mesh.volumes().detach().cpu().numpy()
        origins = np.zeros((n, 3))
        frames = np.zeros((n, 3, 3))
        for d in range(n):
            cells = labels == d
            origins[d] = np.average(centroids[cells], axis=0, weights=volumes[cells])
            pts = nodes[np.unique(mesh.cells[cells].cpu().numpy())] - origins[d]
            frames[d] = _principal_axes(pts)
        if axes is not None:
            frames = _orthonormal(np.asarray(axes, dtype=float), n)
        return cls(labels.astype(np.int64), kinds, names, origins, frames)

    @classmethod
    def from_planes(cls, mesh, planes, *, blend: float | None = None, names=None) -> Domains:
        """Cut the part by planes, each widened into a blending slab.

        ``planes`` is a list of ``(point, normal)``; cells whose centroid lies within
        ``blend / 2`` of a plane form its blending domain (default ``blend``: four mean cell
        sizes), and each connected piece in between is a scalable domain whose first axis is
        the mean normal of the cuts around it. Domains are numbered (and ``names`` given) in
        order along the first plane's normal.
        """
        planes = [(np.asarray(p, float), np.asarray(nrm, float)) for p, nrm in planes]
        for p, nrm in planes:
            if p.shape != (3,) or nrm.shape != (3,) or not np.linalg.norm(nrm) > 0:
                raise TorchFEMError(
                    f"a plane is (point (3,), non-zero normal (3,)), got {p}, {nrm}"
                )
        if not planes:
            raise TorchFEMError("from_planes needs at least one plane")
        centroids = mesh.centroids().detach().cpu().numpy()
        size = float(np.cbrt(mesh.volumes().detach().cpu().numpy().mean() * 6 * np.sqrt(2)))
        width = 4 * size if blend is None else float(blend)
        if width <= 0:
            raise TorchFEMError(f"blend must be > 0, got {blend}")
        dist = np.stack([(centroids - p) @ (n / np.linalg.norm(n)) for p, n in planes], 1)
        in_slab = np.abs(dist) <= width / 2
        slab = np.where(in_slab.any(1), np.argmax(in_slab, 1), -1)
        side = (dist > 0).astype(np.int64) @ (2 ** np.arange(len(planes)))
        groups = np.where(slab >= 0, -1 - slab, side)  # slabs, then side patterns
        nearest = -1 - np.argmin(np.abs(dist), 1)  # the slab each cell would join
        cells = mesh.cells.cpu().numpy()
        for _ in range(8):
            labels = _merge_islands(mesh, _components(mesh, groups), groups)
            # a merged sliver takes its new piece's group (the majority of the piece's cells)
            shift = groups - groups.min()
            majority = [np.bincount(shift[labels == d]).argmax() for d in range(labels.max() + 1)]
            groups = (np.array(majority) + groups.min())[labels]
            # a slab thinner than a cell lets the pieces on its two sides share nodes: widen it
            # there, moving the cells at such nodes into the nearest slab
            scalable = groups >= 0
            owner = np.full(mesh.n_nodes, -1)
            clash = np.zeros(mesh.n_nodes, dtype=bool)
            for d in np.unique(labels[scalable]):
                nodes = np.unique(cells[labels == d])
                clash[nodes[owner[nodes] >= 0]] = True
                owner[nodes] = d
            move = scalable & clash[cells].any(1)
            if not move.any():
                break
            groups = np.where(move, nearest, groups)
        # number the pieces in order along the first cut's normal (handle, blend, neck, …)
        n0 = planes[0][1] / np.linalg.norm(planes[0][1])
        position = np.bincount(labels, weights=centroids @ n0) / np.bincount(labels)
        rank = np.empty(len(position), dtype=np.int64)
        rank[np.argsort(position, kind="stable")] = np.arange(len(position))
        labels = rank[labels]
        if len(np.unique(labels)) < 2:
            raise TorchFEMError("the planes do not cut the part: move them inside it")
        kinds = tuple(
            "F" if (groups[labels == d] < 0).all() else "R" for d in range(labels.max() + 1)
        )
        normals = np.array([n / np.linalg.norm(n) for _, n in planes])
        domains = cls.from_labels(mesh, labels, kinds, names)
        axes = domains.axes.copy()
        touching = _touching(mesh, labels, len(kinds))
        for d, kind in enumerate(kinds):
            cuts = [int(-1 - groups[labels == e][0]) for e in touching[d] if kinds[e] == "F"]
            if kind == "R" and cuts:
                axis = normals[cuts[0]]
                for c in cuts[1:]:
                    axis = axis + np.sign(normals[c] @ axis) * normals[c]
                axes[d] = _frame_along(axis / np.linalg.norm(axis), axes[d])
        return cls(domains.labels, kinds, domains.names, domains.origins, axes)

    @classmethod
    def from_skeleton(cls, mesh, bones, *, threshold: float = 0.95, names=None) -> Domains:
        """Domains from a skeleton: ``bones`` is a list of ``(start, end)`` points.

        Each node gets skinning weights from its distances to the bones (inverse fourth
        powers, normalized); a scalable domain grows from the cell nearest each bone's middle
        through shared faces while the mean weight of a cell's corners for that bone exceeds
        ``threshold`` (the paper's rule, 0.95 by default). The remaining cells form blending
        domains, one per connected piece. Frames run along the bones, with origins on them.
        """
        bones = np.asarray(bones, dtype=float)
        if bones.ndim != 3 or bones.shape[1:] != (2, 3) or len(bones) == 0:
            raise TorchFEMError(f"bones must be (n, 2, 3) start/end points, got {bones.shape}")
        if (np.linalg.norm(bones[:, 1] - bones[:, 0], axis=1) == 0).any():
            raise TorchFEMError("a bone has zero length")
        if not 0 < threshold < 1:
            raise TorchFEMError(f"threshold must be in (0, 1), got {threshold}")
        nodes = mesh.nodes.detach().cpu().numpy()
        cells = mesh.cells.cpu().numpy()
        corners = cells[:, :4]
        dist = np.stack([_segment_distance(nodes, a, b) for a, b in bones], 1)
        w = 1.0 / np.maximum(dist, 1e-12 * np.ptp(nodes, 0).max()) ** 4
        w /= w.sum(1, keepdims=True)
        cell_w = w[corners].mean(1)  # (n_cells, n_bones)
        adjacency = _face_adjacency(mesh)
        labels = np.full(mesh.n_cells, -1)
        centroids = mesh.centroids().detach().cpu().numpy()
        for b, (a, e) in enumerate(bones):
            ok = cell_w[:, b] > threshold
            if not ok.any():
                raise TorchFEMError(
                    f"bone {b} has no cell with weight above {threshold}: move it inside the part "
                    "or lower the threshold"
                )
            middle = (a + e) / 2
            candidates = np.nonzero(ok & (labels < 0))[0]
            seed = candidates[np.argmin(np.linalg.norm(centroids[candidates] - middle, axis=1))]
            grown = _grow(adjacency, seed, ok & (labels < 0))
            labels[grown] = b
        rest = labels < 0
        if rest.any():  # the blending pieces, numbered after the bones
            # pieces that share only a node would move it two ways: join them through nodes
            pieces = _components(mesh, np.where(rest, -1, labels), by="nodes")
            ids = np.unique(pieces[rest])
            remap = np.full(pieces.max() + 1, -1)
            remap[ids] = len(bones) + np.arange(len(ids))
            labels = np.where(rest, remap[pieces], labels)
        kinds = tuple(["R"] * len(bones) + ["F"] * (int(labels.max()) + 1 - len(bones)))
        domains = cls.from_labels(mesh, labels, kinds, names)
        axes, origins = domains.axes.copy(), domains.origins.copy()
        for b, (a, e) in enumerate(bones):
            direction = (e - a) / np.linalg.norm(e - a)
            axes[b] = _frame_along(direction, axes[b])
            t = np.clip((origins[b] - a) @ direction, 0, np.linalg.norm(e - a))
            origins[b] = a + t * direction  # on the bone
        return cls(domains.labels, kinds, domains.names, origins, axes)


# ---------------------------------------------------------------------- helpers
def _default_names(kinds) -> tuple[str, ...]:
    count = {"R": 0, "F": 0}
    names = []
    for k in kinds:
        names.append(f"{'part' if k == 'R' else 'blend'}{count[k]}")
        count[k] += 1
    return tuple(names)


def _check_kinds(kinds, names, touching) -> None:
    for d, k in enumerate(kinds):
        for e in touching[d]:
            if e > d and kinds[e] == k:
                what = (
                    "both scalable: scaling one would tear the mesh"
                    if k == "R"
                    else "both blending: each would move the shared nodes its own way"
                )
                raise TorchFEMError(
                    f"domains {names[d]!r} and {names[e]!r} touch and are {what}; put a "
                    f"{'blending' if k == 'R' else 'scalable'} domain between them or merge them"
                )


def _touching(mesh, labels, n) -> list[set[int]]:
    """Domains that share at least one node with each domain."""
    cells = mesh.cells.cpu().numpy()
    node_dom = sp.csr_matrix(
        (np.ones(cells.size), (cells.reshape(-1), np.repeat(labels, cells.shape[1]))),
        shape=(mesh.n_nodes, n),
    )
    node_dom.data[:] = 1
    share = (node_dom.T @ node_dom).tocoo()
    out = [set() for _ in range(n)]
    for a, b in zip(share.row, share.col, strict=True):
        if a != b:
            out[a].add(int(b))
    return out


def _face_adjacency(mesh) -> sp.csr_matrix:
    """Cell–cell adjacency through shared faces (corner triples), (n_cells, n_cells)."""
    corners = mesh.cells[:, :4].cpu().numpy()
    tri = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]])
    faces = np.sort(corners[:, tri], axis=2).reshape(-1, 3)
    owner = np.repeat(np.arange(len(corners)), 4)
    _, inverse = np.unique(faces, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    order = np.argsort(inverse, kind="stable")
    inv_sorted = inverse[order]
    same = inv_sorted[1:] == inv_sorted[:-1]
    a, b = owner[order][:-1][same], owner[order][1:][same]
    n = len(corners)
    adj = sp.csr_matrix((np.ones(len(a)), (a, b)), shape=(n, n))
    return (adj + adj.T).tocsr()


def _node_adjacency(mesh) -> sp.csr_matrix:
    """Cell–cell adjacency through shared nodes, (n_cells, n_cells)."""
    cells = mesh.cells.cpu().numpy()
    m = len(cells)
    incidence = sp.csr_matrix(
        (np.ones(cells.size), (np.repeat(np.arange(m), cells.shape[1]), cells.reshape(-1))),
        shape=(m, mesh.n_nodes),
    )
    return (incidence @ incidence.T).tocsr()


def _components(mesh, groups, by: str = "faces") -> np.ndarray:
    """Label the pieces of cells with equal ``groups`` 0 … k − 1, connected through shared
    faces (or, ``by="nodes"``, through any shared node)."""
    adj = (_face_adjacency(mesh) if by == "faces" else _node_adjacency(mesh)).tocoo()
    keep = groups[adj.row] == groups[adj.col]
    n = mesh.n_cells
    graph = sp.csr_matrix((np.ones(keep.sum()), (adj.row[keep], adj.col[keep])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    return labels


def _merge_islands(mesh, labels: np.ndarray, groups: np.ndarray, ratio: float = 0.1):
    """Merge the slivers a cut leaves beside its slab — pieces under ``ratio`` of the largest
    piece of the same group (side pattern or slab) — into the neighbour they share the most
    faces with; renumber 0 … k − 1."""
    adj = _face_adjacency(mesh).tocoo()
    while True:
        counts = np.bincount(labels)
        alive = np.nonzero(counts)[0]
        group_of = {d: groups[np.argmax(labels == d)] for d in alive}
        largest = {}
        for d in alive:
            largest[group_of[d]] = max(largest.get(group_of[d], 0), counts[d])
        tiny = [d for d in alive if counts[d] < ratio * largest[group_of[d]]]
        if not tiny:
            break
        d = min(tiny, key=lambda k: counts[k])
        cross = (labels[adj.row] == d) & (labels[adj.col] != d)
        if not cross.any():
            break
        labels = np.where(labels == d, np.bincount(labels[adj.col[cross]]).argmax(), labels)
    _, labels = np.unique(labels, return_inverse=True)
    return labels.reshape(-1)


def _grow(adjacency: sp.csr_matrix, seed: int, allowed: np.ndarray) -> np.ndarray:
    """Cells reached from ``seed`` through faces without leaving ``allowed`` (BFS)."""
    n = adjacency.shape[0]
    keep = allowed.astype(float)
    graph = sp.diags(keep) @ adjacency @ sp.diags(keep)
    _, labels = connected_components(graph, directed=False)
    return np.nonzero((labels == labels[seed]) & allowed)[0] if n else np.zeros(0, int)


def _segment_distance(points, a, b) -> np.ndarray:
    ab = b - a
    t = np.clip((points - a) @ ab / (ab @ ab), 0, 1)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def _principal_axes(points) -> np.ndarray:
    """Right-handed orthonormal axes of a point cloud, largest spread first (columns)."""
    if len(points) < 3:
        return np.eye(3)
    _, _, vt = np.linalg.svd(points - points.mean(0), full_matrices=False)
    axes = vt.T
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    return axes


def _frame_along(direction, previous=None) -> np.ndarray:
    """A right-handed frame whose first axis is ``direction``; the second is the global axis
    most nearly perpendicular to it, made perpendicular (so an axis-aligned part gets
    axis-aligned cross-section axes)."""
    k = int(np.argmin(np.abs(direction)))
    if abs(direction[k]) > 0.99 and previous is not None:
        k = None
    ref = np.eye(3)[k] if k is not None else previous[:, 1]
    second = ref - (ref @ direction) * direction
    second /= np.linalg.norm(second)
    third = np.cross(direction, second)
    return np.stack([direction, second, third], 1)


def _orthonormal(axes, n) -> np.ndarray:
    if axes.shape != (n, 3, 3):
        raise TorchFEMError(f"axes must have shape ({n}, 3, 3), got {axes.shape}")
    for d in range(n):
        if not np.allclose(axes[d].T @ axes[d], np.eye(3), atol=1e-8):
            raise TorchFEMError(f"axes[{d}] is not orthonormal")
    return axes
