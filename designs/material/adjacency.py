"""Face adjacency of hexahedra and the material regions over it."""

from __future__ import annotations

import numpy as np
import torch

from torchfem import Mesh
from torchfem.errors import TorchFEMError


def face_adjacency(mesh: Mesh) -> torch.Tensor:
    """Pairs of cells that share a face, (n_pairs, 2) long with ``i < j``, sorted.

    These are the index pairs N of the paper's eq. (9). Raises :class:`TorchFEMError` for a face
    shared by more than two cells (a non-manifold mesh).
    """
    local = torch.as_tensor(mesh.element.faces, device=mesh.device)  # (n_faces_per_cell, nf)
    faces = mesh.cells[:, local]  # (m, fpc, nf)
    key = torch.sort(faces.reshape(-1, local.shape[1]), dim=1).values
    owner = torch.arange(mesh.n_cells, device=mesh.device).repeat_interleave(local.shape[0])
    _, inverse, counts = torch.unique(key, dim=0, return_inverse=True, return_counts=True)
    if len(counts) and int(counts.max()) > 2:
        raise TorchFEMError(
            f"{int((counts > 2).sum())} faces are shared by more than two cells (non-manifold mesh)"
        )
    order = torch.argsort(inverse, stable=True)
    inv_s, own_s = inverse[order], owner[order]
    same = inv_s[1:] == inv_s[:-1]
    pairs = torch.stack([own_s[:-1][same], own_s[1:][same]], dim=1)
    pairs = torch.sort(pairs, dim=1).values
    if len(pairs) == 0:
        return pairs.reshape(0, 2)
    return pairs[torch.argsort(pairs[:, 0] * mesh.n_cells + pairs[:, 1])]


def regions(values: torch.Tensor, pairs: torch.Tensor, tol: float) -> tuple[int, np.ndarray]:
    """Connected components of cells with equal material over face adjacency.

    Two face-neighbours belong to one region when ``|values_i − values_j| <= tol``.

    Parameters
    ----------
    values : (n_cells,) per-cell material values.
    pairs : (n_pairs, 2) face-adjacent cells (:func:`face_adjacency`).
    tol : equality tolerance in the units of ``values``.

    Returns
    -------
    n_regions, labels (n_cells,) int array in 0 … n_regions − 1.
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    v = values.detach().cpu().numpy()
    p = pairs.cpu().numpy()
    keep = np.abs(v[p[:, 0]] - v[p[:, 1]]) <= tol
    p = p[keep]
    n = len(v)
    graph = sp.coo_matrix((np.ones(len(p)), (p[:, 0], p[:, 1])), shape=(n, n))
    n_regions, labels = connected_components(graph, directed=False)
    return int(n_regions), labels


def distinct_values(values: torch.Tensor, tol: float) -> int:
    """Number of distinct material values: sorted values split where consecutive ones differ by
    more than ``tol``."""
    v = np.sort(values.detach().cpu().numpy())
    return int(1 + np.count_nonzero(np.diff(v) > tol)) if len(v) else 0
