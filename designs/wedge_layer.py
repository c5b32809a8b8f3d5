"""One layer of quadratic wedges (Wedge15) between two triangle surfaces of the same topology.

The thin-walled solids of the offset-surface methods (bars, bells, hollowed shells: Musialski et
al. 2016, §7) are the volume between a bottom and a top surface that share one triangulation.
Each triangle spans one serendipity wedge: its corners on both surfaces, mid-edge nodes on both
surfaces and a mid-wall node per vertex. :class:`WedgeLayer` holds that connectivity, computed
once from the triangles; :meth:`WedgeLayer.nodes` places the nodes for given surfaces, so the
mesh follows a design differentiably.

Node blocks, in this order: bottom corners (n), top corners (n), bottom edge mids (e), top edge
mids (e), mid-wall nodes (n); the wedges' local order is VTK's (``torchfem.elements.Wedge15``),
bottom = ζ = −1. With triangles counter-clockwise seen from the top side, the wedges have
positive Jacobians when the top surface lies on that side.
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["WedgeLayer"]


class WedgeLayer:
    """Connectivity of one Wedge15 layer over a triangulation.

    Parameters
    ----------
    triangles : (t, 3) vertex indices, counter-clockwise seen from the top surface.
    n_vertices : n, the vertices per surface.

    Attributes
    ----------
    edges : (e, 2) the unique edges, sorted per row.
    cells : (t, 15) long tensor, node indices per wedge.
    n_nodes : 3 n + 2 e.
    """

    def __init__(self, triangles, n_vertices: int):
        tri = np.asarray(triangles, dtype=np.int64)
        nv = int(n_vertices)
        e = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
        edges, inv = np.unique(e, axis=0, return_inverse=True)
        ne = len(edges)
        t_edges = inv.reshape(3, -1).T  # (t, 3): edges (0,1), (1,2), (2,0)
        bot, top = np.arange(nv), nv + np.arange(nv)
        bmid, tmid = 2 * nv + np.arange(ne), 2 * nv + ne + np.arange(ne)
        vmid = 2 * nv + 2 * ne + np.arange(nv)
        cells = np.concatenate(
            [bot[tri], top[tri], bmid[t_edges], tmid[t_edges], vmid[tri]], axis=1
        )
        self.n_vertices = nv
        self.triangles = tri
        self.edges = edges
        self.cells = torch.as_tensor(cells)
        self.n_nodes = 3 * nv + 2 * ne

    @property
    def n_cells(self) -> int:
        return len(self.triangles)

    def nodes(self, bottom: torch.Tensor, top: torch.Tensor) -> torch.Tensor:
        """Node coordinates (n_nodes, 3) for the bottom and top vertices (n, 3) each: corners,
        edge mids at the midpoints of the surfaces' edges, mid-wall nodes halfway between the
        surfaces (straight-sided wedges); differentiable in both."""
        e = torch.as_tensor(self.edges, device=bottom.device)
        return torch.cat(
            [
                bottom,
                top,
                0.5 * (bottom[e[:, 0]] + bottom[e[:, 1]]),
                0.5 * (top[e[:, 0]] + top[e[:, 1]]),
                0.5 * (bottom + top),
            ]
        )

    def vertex_nodes(self, vertices) -> torch.Tensor:
        """Indices of the nodes through the wall under a set of vertices (n,) bool or indices:
        both corners and the mid-wall node of each, and both edge mids of every edge whose two
        ends are in the set (sorted, long)."""
        mask = np.zeros(self.n_vertices, dtype=bool)
        mask[np.asarray(vertices)] = True
        nv, ne = self.n_vertices, len(self.edges)
        v = np.flatnonzero(mask)
        e = np.flatnonzero(mask[self.edges].all(1))
        idx = np.concatenate([v, nv + v, 2 * nv + e, 2 * nv + ne + e, 2 * nv + 2 * ne + v])
        return torch.as_tensor(np.sort(idx))

    def top_faces(self) -> torch.Tensor:
        """(t, 6) the wedges' top faces as Tri6 node indices (corners, then mids of (0,1), (1,2),
        (2,0)), counter-clockwise seen from above."""
        return self.cells[:, [3, 4, 5, 9, 10, 11]]
