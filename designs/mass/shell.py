"""Hollowed closed surfaces: the offset-surface model (Musialski et al. 2015/2016, §5.1).

The outer surface x̄ stays fixed; the inner surface is x_i = x̄_i − δ'_i ν_i with ν the outward
vertex normals, δ' = clamp(Γ_m α + s) the wall thickness per vertex, Γ_m the first m manifold
harmonics of the outer surface and ``clamp`` the soft clamp into [min_wall, max_wall_i] (§5.3).
``max_wall_i`` is a fraction of the distance to the opposite side along −ν (a ray cast), so
walls from opposite sides cannot cross. Mass properties of the solid between both surfaces come
from the divergence theorem (:func:`torchfem.quantities.surface_mass_properties`), differentiable
in α.
"""

from __future__ import annotations

import numpy as np
import torch

from torchfem.errors import TorchFEMError
from torchfem.harmonics import SoftClamp, manifold_harmonics
from torchfem.quantities import surface_mass_properties


def load_surface(path_or_mesh):
    """A watertight trimesh from a file or a trimesh; a clear error otherwise."""
    import trimesh

    if isinstance(path_or_mesh, trimesh.Trimesh):
        mesh = path_or_mesh
    else:
        from pathlib import Path

        p = Path(path_or_mesh)
        if not p.exists():
            raise FileNotFoundError(f"shape file not found: {p}")
        try:
            mesh = trimesh.load_mesh(p, process=True)
        except OSError:
            raise
        except Exception as exc:  # an unknown suffix or a corrupt file: trimesh's many errors
            raise TorchFEMError(
                f"{str(p)!r} is not a surface file trimesh can read (STL, OBJ, PLY, OFF, GLB …): "
                f"{type(exc).__name__}: {exc}".replace("\n", " ")
            ) from None
        if not isinstance(mesh, trimesh.Trimesh):
            raise TorchFEMError(f"{p} does not hold a single triangle mesh")
    if len(mesh.faces) == 0:
        raise TorchFEMError("the surface holds no triangles: mass objectives need a closed surface")
    if not mesh.is_watertight:
        broken = trimesh.repair.broken_faces(mesh)
        raise TorchFEMError(
            f"mass objectives need a closed (watertight) surface; this one has {len(broken)} "
            "faces on open or non-manifold edges (repair it, e.g. trimesh.repair.fill_holes)"
        )
    if not mesh.is_winding_consistent:
        raise TorchFEMError("the surface's faces are inconsistently oriented")
    if mesh.volume < 0:
        mesh = mesh.copy()
        mesh.invert()
    return mesh


class OffsetShell:
    """A hollow version of a closed surface with a wall-thickness field.

    Parameters
    ----------
    mesh : watertight trimesh (the outer surface, model units).
    n_harmonics : m, the number of design parameters.
    min_wall : smallest wall thickness (model units).
    max_fraction : largest wall as a fraction of the inner distance along −ν (< 0.5).
    initial : initial wall as a fraction between min and max wall (0.5: the clamp's centre).
    smoothing : iterations of neighbour averaging of the vertex normals for the offset
        directions ν (a discrete stand-in for the smoothed mean-curvature-flow field of
        Musialski et al. 2016: directions bend towards the inside at sharp rims, so inner walls
        do not cross).
    """

    def __init__(
        self,
        mesh,
        n_harmonics: int = 72,
        min_wall: float | None = None,
        max_fraction: float = 0.35,
        initial: float = 0.5,
        smoothing: int = 20,
    ):
        self.mesh = load_surface(mesh)
        V = np.asarray(self.mesh.vertices, dtype=float)
        F = np.asarray(self.mesh.faces, dtype=np.int64)
        self.outer = torch.as_tensor(V)
        self.faces = torch.as_tensor(F)
        self._outer_properties = None
        directions = offset_directions(self.mesh, smoothing)
        self.normals = torch.as_tensor(directions)
        size = float(np.ptp(V, axis=0).max())
        self.size = size
        depth = _inner_depth(self.mesh, directions)
        # a wall may not outgrow its neighbours' room: that folds the inner surface at rims
        nb = self.mesh.vertex_neighbors
        depth = np.array([min(depth[i], *(depth[j] for j in nb[i])) for i in range(len(V))])
        lo = 0.01 * size if min_wall is None else float(min_wall)
        # an offset beyond the local radius of curvature makes a swallowtail (a fold)
        hi = np.minimum(
            max_fraction * depth, 0.8 / np.maximum(_max_curvature(V, directions, nb), 1e-12 / size)
        )
        if (hi <= lo * 1.05).any():
            bad = int((hi <= lo * 1.05).sum())
            raise TorchFEMError(
                f"{bad} vertices have no room for a wall of min_wall={lo:.3g}: the shape is too "
                "thin there; lower min_wall"
            )
        self.clamp = SoftClamp(torch.full((len(V),), lo, dtype=torch.float64), torch.as_tensor(hi))
        self.basis = torch.as_tensor(manifold_harmonics(V, F, n_harmonics))
        w0 = self.clamp.lower + initial * (self.clamp.upper - self.clamp.lower)
        self.shift = self.clamp.inverse(w0)

    @property
    def n_params(self) -> int:
        return self.basis.shape[1]

    def wall(self, alpha: torch.Tensor) -> torch.Tensor:
        """Wall thickness per vertex (n,)."""
        return self.clamp(self.basis.to(alpha) @ alpha + self.shift.to(alpha))

    def recentre(self, alpha: torch.Tensor) -> torch.Tensor:
        """Re-centre the clamp on the current walls (Musialski et al. 2016, §5.3); returns α = 0."""
        self.shift = self.clamp.inverse(self.wall(alpha.detach()))
        return torch.zeros_like(alpha)

    def inner(self, alpha: torch.Tensor) -> torch.Tensor:
        """Inner surface vertices (n, 3)."""
        return self.outer.to(alpha) - self.wall(alpha)[:, None] * self.normals.to(alpha)

    def surfaces(self, alpha: torch.Tensor):
        """Vertices (2n, 3) and faces (2f, 3) of the hollow solid: the outer surface and the
        inner one with flipped faces (normals into the cavity)."""
        n = len(self.outer)
        V = torch.cat([self.outer.to(alpha), self.inner(alpha)])
        F = torch.cat([self.faces, self.faces[:, [0, 2, 1]] + n])
        return V, F

    def mass_properties(self, alpha: torch.Tensor, density: float = 1.0) -> dict:
        """Volume, mass, centre, inertia (about the centre) and surface area of the hollow
        solid, differentiable in α.

        The solid inside the outer surface minus the cavity inside the inner one: the outer
        surface is fixed, so its moments are integrated once and only the inner surface per
        call (half the work of integrating both surfaces of :meth:`surfaces`). Volumes, first
        moments and second moments about the origin subtract; the inertia about the new centre
        follows from the parallel-axis theorem."""
        outer = self.outer_properties()
        cavity = surface_mass_properties(self.inner(alpha), self.faces, 1.0, check=False)
        eye = torch.eye(3, dtype=alpha.dtype, device=alpha.device)

        def second_moment(mp):  # ∫ x xᵀ dV about the origin, from the inertia about the centre
            inertia, c, v = mp["inertia"].to(alpha), mp["center"].to(alpha), mp["volume"]
            sigma = 0.5 * torch.trace(inertia) * eye - inertia
            return sigma + v.to(alpha) * torch.outer(c, c)

        volume = outer["volume"].to(alpha) - cavity["volume"]
        first = outer["volume"].to(alpha) * outer["center"].to(alpha)
        center = (first - cavity["volume"] * cavity["center"]) / volume
        sigma = second_moment(outer) - second_moment(cavity) - volume * torch.outer(center, center)
        rho = torch.as_tensor(density, dtype=alpha.dtype, device=alpha.device)
        return {
            "volume": volume,
            "mass": rho * volume,
            "center": center,
            "inertia": rho * (torch.trace(sigma) * eye - sigma),
            "area": outer["area"].to(alpha) + cavity["area"],
        }

    def folded_faces(self, alpha: torch.Tensor) -> int:
        """Inner-surface triangles whose orientation flipped against their outer twin (a fold
        of the offset surface, which would make the solid invalid)."""
        x = self.inner(alpha.detach()).numpy()
        y = self.outer.numpy()
        f = self.faces.numpy()
        ni = np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]])
        no = np.cross(y[f[:, 1]] - y[f[:, 0]], y[f[:, 2]] - y[f[:, 0]])
        return int(((ni * no).sum(1) <= 0).sum())

    def outer_properties(self) -> dict:
        """Mass properties of the full solid inside the outer surface (centre of buoyancy);
        computed once."""
        if self._outer_properties is None:
            self._outer_properties = surface_mass_properties(self.outer, self.faces, 1.0)
        return self._outer_properties


def _max_curvature(V, directions, neighbours) -> np.ndarray:
    """Largest normal curvature per vertex from its 1-ring, κ_ij = 2 ν_i·(x_i − x_j)/|x_i − x_j|²
    (positive where the surface is convex)."""
    out = np.zeros(len(V))
    for i, nb in enumerate(neighbours):
        d = V[i] - V[np.asarray(nb)]
        out[i] = (2 * (d @ directions[i]) / (d * d).sum(1)).max()
    return out


def offset_directions(mesh, iterations: int = 20) -> np.ndarray:
    """Unit outward offset directions (n, 3): vertex normals averaged over the 1-ring
    ``iterations`` times (uniform Laplacian smoothing of the normal field)."""
    import scipy.sparse as sp

    n = np.array(mesh.vertex_normals, dtype=float)
    e = np.asarray(mesh.edges_unique)
    nv = len(n)
    A = sp.coo_matrix(
        (np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(nv, nv)
    ).tocsr()
    A = A + sp.identity(nv)
    A = sp.diags(1.0 / np.asarray(A.sum(1)).ravel()) @ A
    for _ in range(iterations):
        n = A @ n
        n /= np.linalg.norm(n, axis=1, keepdims=True)
    return n


def _inner_depth(mesh, directions) -> np.ndarray:
    """Distance from each vertex to the surface's other side along −direction: the nearest
    Möller–Trumbore hit over all triangles.

    Every triple product of the test is bilinear in (ray, triangle) data, so each one is a
    (rays, 3) @ (3, triangles) matrix product of per-ray and per-triangle vectors: no
    (rays, triangles, 3) temporaries (5× faster than the broadcast form at 1280 triangles).
    """
    n = np.asarray(directions, dtype=float)
    V = np.asarray(mesh.vertices, dtype=float)
    F = np.asarray(mesh.faces)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    e1, e2 = b - a, c - a
    N = np.cross(e1, e2)
    a_x_e1 = np.cross(a, e1)
    e2_x_a = np.cross(e2, a)
    a_x_e1_e2 = (a_x_e1 * e2).sum(1)  # e2 · (a × e1), per triangle
    size = float(np.ptp(V, axis=0).max())
    depth = np.full(len(V), np.inf)
    chunk = max(1, 2_000_000 // len(F))  # rays per block: (chunk, n_faces) arrays of ≤ 16 MB
    for s in range(0, len(V), chunk):
        o, d = V[s : s + chunk], -n[s : s + chunk]
        o_x_d = np.cross(o, d)
        # Möller–Trumbore with p = d × e2, q = (o − a) × e1, t0 = o − a:
        det = -(d @ N.T)  # e1 · (d × e2)
        ok = np.abs(det) > 1e-14 * size * size
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        u = (o_x_d @ e2.T - d @ e2_x_a.T) * inv  # t0 · (d × e2)
        v = (-(o_x_d @ e1.T) - d @ a_x_e1.T) * inv  # d · (t0 × e1)
        t = (o @ N.T - a_x_e1_e2[None]) * inv  # e2 · (t0 × e1)
        # a ray through an edge or a vertex must hit one of the triangles sharing it: accept
        # barycentric coordinates a round-off outside [0, 1]
        eps = 1e-10
        hit = ok & (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps) & (t > 1e-6 * size)
        depth[s : s + chunk] = np.where(hit, t, np.inf).min(1)
    if np.isinf(depth).any():
        # grazing rays that slip between triangles: the median depth is a safe bound
        depth[np.isinf(depth)] = np.median(depth[np.isfinite(depth)])
    return depth
