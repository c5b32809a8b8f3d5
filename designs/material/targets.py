"""Target displacements from an independent solve: a finer mesh of the same part, and measurement
noise.

Targets made by the model that then fits them (:meth:`Problem.with_synthetic_targets`) can be
matched to round-off, so their ε_u says nothing about measured data. :func:`fine_targets` solves
the same part on a mesh with every hexahedron split r × r × r (the ground-truth modulus of each
coarse cell passed to its children, the supports and the loads carried over), samples the
displacements at the coarse mesh's observed vertices, which are also vertices of the fine mesh,
and adds Gaussian noise of a stated relative level, seeded. The coarse model then differs from the
data by its discretization error and the noise, as it would from a measurement.

* Supports: a fine vertex is clamped when every coarse vertex its trilinear interpolation uses is
  clamped (the clamped faces and edges refined, nothing more).
* Loads: each coarse nodal force is spread over the fine vertices of the loaded surface (the fine
  boundary vertices whose interpolation uses loaded coarse vertices only), weighted by the
  coarse vertex's shape function there and normalized so that its total is kept. A point load
  stays a point load where no loaded surface surrounds it. The same nodal forces at the same
  points only would put a concentrated load on the fine mesh, whose local displacement grows
  without bound under refinement.
* Noise: independent N(0, σ²) per displacement component with σ = ``noise`` times the case's
  largest target displacement (a vertex's norm), as a measurement system's resolution is a
  fraction of its range.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
import torch

from torchfem import Mesh
from torchfem.elements.hexa import Hexa8
from torchfem.errors import TorchFEMError

__all__ = ["RefinedMesh", "add_noise", "fine_targets", "refine_hex"]

#: Largest refinement factor: r³ fine cells per coarse cell, one direct solve of them.
MAX_REFINE = 4


@dataclasses.dataclass(frozen=True)
class RefinedMesh:
    """A hexahedral mesh with every cell split r × r × r, and how it maps to the coarse one.

    Attributes
    ----------
    mesh : the fine :class:`~torchfem.Mesh`.
    parent : (n_fine_cells,) long, the coarse cell of each fine cell.
    interpolation : scipy CSR (n_fine_nodes, n_coarse_nodes), the coarse trilinear shape functions
        at the fine vertices (rows sum to 1).
    coarse_nodes : (n_coarse_nodes,) long, the fine vertex at each coarse vertex.
    """

    mesh: Mesh
    parent: torch.Tensor
    interpolation: sp.csr_matrix
    coarse_nodes: torch.Tensor


def refine_hex(mesh, r: int = 2) -> RefinedMesh:
    """Split every hexahedron of ``mesh`` into r × r × r by its trilinear map.

    Vertices shared by neighbouring cells are merged by their coordinates (a conforming mesh's
    trilinear maps agree on shared faces), so the fine mesh is conforming as well.

    Examples
    --------
    >>> from torchfem import Grid
    >>> fine = refine_hex(Grid((2, 1, 1)), 2)
    >>> fine.mesh.n_cells, fine.mesh.n_nodes
    (16, 45)
    """
    if mesh.cell_type != "hexahedron":
        raise TorchFEMError(f"refine_hex needs hexahedra, got {mesh.cell_type!r} cells")
    if not (isinstance(r, int) and 1 <= r <= MAX_REFINE):
        raise TorchFEMError(f"refine = {r!r}: choose a whole number 1..{MAX_REFINE}")
    cells = mesh.cells.cpu().numpy()
    nodes = mesh.nodes.detach().cpu().double().numpy()
    m = len(cells)
    t = np.linspace(-1.0, 1.0, r + 1)
    # lattice of (r+1)^3 points per cell, x fastest; index i + (r+1) j + (r+1)^2 k
    k3, j3, i3 = np.meshgrid(t, t, t, indexing="ij")
    xi = np.stack([i3.ravel(), j3.ravel(), k3.ravel()], axis=1)
    N = Hexa8().shape(xi)  # (q, 8)
    coords = np.einsum("qa,mad->mqd", N, nodes[cells])  # (m, q, 3)
    extent = float((nodes.max(0) - nodes.min(0)).max())
    step = 1e-7 * extent
    keys = np.round(coords.reshape(-1, 3) / step).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(m, -1)
    fine_nodes = coords.reshape(-1, 3)[first]
    # interpolation weights of each fine vertex from the first cell that has it
    q = N.shape[0]
    owner, local = np.divmod(first, q)
    rows = np.repeat(np.arange(len(first)), 8)
    cols = cells[owner].reshape(-1)
    vals = N[local].reshape(-1)
    keep = np.abs(vals) > 1e-12
    P = sp.csr_matrix((vals[keep], (rows[keep], cols[keep])), shape=(len(first), mesh.n_nodes))
    # sub-cells in hexahedron node order (bottom face, then top face)
    a = np.arange(r)
    kk, jj, ii = np.meshgrid(a, a, a, indexing="ij")
    ii, jj, kk = ii.ravel(), jj.ravel(), kk.ravel()
    n1 = r + 1

    def lat(di, dj, dk):
        return (ii + di) + n1 * (jj + dj) + n1 * n1 * (kk + dk)

    corners = [
        (0, 0, 0),
        (1, 0, 0),
        (1, 1, 0),
        (0, 1, 0),
        (0, 0, 1),
        (1, 0, 1),
        (1, 1, 1),
        (0, 1, 1),
    ]
    sub = np.stack([lat(*c) for c in corners], axis=1)  # (r^3, 8)
    fine_cells = inverse[:, sub].reshape(-1, 8)
    parent = np.repeat(np.arange(m), r**3)
    corner_local = [
        int(np.flatnonzero(np.all(np.isclose(xi, s), axis=1))[0]) for s in Hexa8.ref_nodes
    ]
    coarse_nodes = np.empty(mesh.n_nodes, dtype=np.int64)
    coarse_nodes[cells.reshape(-1)] = inverse[:, corner_local].reshape(-1)
    dtype, device = mesh.dtype, mesh.device
    fine = Mesh(
        torch.as_tensor(fine_nodes, dtype=dtype, device=device),
        torch.as_tensor(fine_cells, device=device),
        "hexahedron",
    )
    return RefinedMesh(
        mesh=fine,
        parent=torch.as_tensor(parent, device=device),
        interpolation=P,
        coarse_nodes=torch.as_tensor(coarse_nodes, device=device),
    )


def _support(P: sp.csr_matrix, chosen: np.ndarray) -> np.ndarray:
    """Fine vertices whose interpolation uses only coarse vertices in the mask ``chosen``."""
    outside = sp.csr_matrix((P.data * 0 + 1, P.indices, P.indptr), shape=P.shape) @ (~chosen)
    return np.asarray(outside).reshape(-1) == 0


def _fine_forces(fine: RefinedMesh, vertices: np.ndarray, forces: np.ndarray):
    """The coarse nodal ``forces`` at ``vertices`` spread over the fine loaded surface; returns
    (fine vertices, (k, 3) forces), each coarse force's total kept."""
    P = fine.interpolation
    n_coarse = P.shape[1]
    loaded = np.zeros(n_coarse, dtype=bool)
    loaded[vertices] = True
    on_boundary = np.zeros(P.shape[0], dtype=bool)
    on_boundary[fine.mesh.boundary_faces.reshape(-1).cpu().numpy()] = True
    surface = np.flatnonzero(_support(P, loaded) & on_boundary)
    W = P[surface][:, vertices]  # (n_surface, k): coarse shape functions on the loaded surface
    total = np.asarray(W.sum(axis=0)).reshape(-1)
    f = W @ (forces / total[:, None])
    used = np.abs(f).sum(axis=1) > 0
    return surface[used], f[used]


def fine_targets(problem, refine: int = 2, noise: float = 0.0, seed: int = 0, E_true=None):
    """A copy of ``problem`` whose targets come from a solve on a mesh refined ``refine`` times
    per axis, with Gaussian noise of relative level ``noise`` (seeded by ``seed``).

    Parameters
    ----------
    problem : the coarse :class:`~designs.material.Problem`.
    refine : cells per coarse cell edge (2: every hexahedron split 2 × 2 × 2).
    noise : σ / max‖ū‖, the noise's standard deviation per component relative to each case's
        largest target displacement (0: none). The copy's ``noise`` field is set to it, the
        level the discrepancy principle aims at.
    seed : seed of the noise's generator (numpy's PCG64).
    E_true : ground truth (n_cells,) in Pa on the coarse mesh; default ``problem.E_true``.

    Returns
    -------
    Problem with the new targets and ``E_true`` set.
    """
    from .fidelity import Fidelity
    from .problem import LoadCase, Problem

    E = problem.E_true if E_true is None else torch.as_tensor(E_true, dtype=torch.float64)
    if E is None:
        raise TorchFEMError("fine-mesh targets need a ground-truth E (E_true)")
    E = E.to(problem.mesh.device, problem.mesh.dtype)
    fine = refine_hex(problem.mesh, int(refine))
    P = fine.interpolation
    clamped = np.zeros(problem.mesh.n_nodes, dtype=bool)
    clamped[problem.fixed.cpu().numpy()] = True
    fixed = np.flatnonzero(_support(P, clamped))
    device = problem.mesh.device
    cases = []
    for lc in problem.load_cases:
        fv, f = _fine_forces(
            fine, lc.force_vertices.cpu().numpy(), lc.forces.detach().cpu().double().numpy()
        )
        tv = fine.coarse_nodes[lc.target_vertices.to(device)]
        cases.append(LoadCase(torch.as_tensor(fv, device=device), torch.as_tensor(f), tv))
    fine_problem = Problem(
        mesh=fine.mesh,
        fixed=torch.as_tensor(fixed, device=device),
        load_cases=tuple(cases),
        nu=problem.nu,
        E_min=problem.E_min,
        E_max=problem.E_max,
        E_ref=problem.e_ref,
    )
    fid = Fidelity(fine_problem, need_targets=False)
    with torch.no_grad():
        u = fid.displacements(E[fine.parent] / problem.e_ref)
    targets = [u[k, c.target_vertices].detach().clone() for k, c in enumerate(cases)]
    out = problem.replace(
        load_cases=tuple(
            dataclasses.replace(lc, targets=t)
            for lc, t in zip(problem.load_cases, targets, strict=True)
        ),
        E_true=E,
    )
    return add_noise(out, noise, seed) if noise > 0 else out


def add_noise(problem, noise: float, seed: int = 0):
    """A copy of ``problem`` with N(0, σ²) added to every target component, σ = ``noise`` times
    each case's largest target displacement; its ``noise`` field set to ``noise``."""
    if not noise >= 0:
        raise TorchFEMError(f"noise = {noise!r}: give a relative level >= 0 (0.01 is 1 %)")
    rng = np.random.default_rng(seed)
    cases = []
    for lc in problem.load_cases:
        if lc.targets is None:
            raise TorchFEMError("noise needs targets (measured, or from a forward solve)")
        t = lc.targets
        sigma = noise * float(t.norm(dim=1).max())
        e = torch.as_tensor(rng.standard_normal(tuple(t.shape)), dtype=t.dtype, device=t.device)
        cases.append(dataclasses.replace(lc, targets=t + sigma * e))
    return problem.replace(load_cases=tuple(cases), noise=float(noise))
