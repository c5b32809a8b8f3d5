"""Offset-surface frequency design: bells (Musialski et al. 2016, §5.1, §6.1).

A fixed outer surface x̄ and an inner surface x_i = x̄_i − δ'_i ν_i, with ν the outward vertex
normals and δ' = clamp(Γ_m α + s) the wall thickness: Γ_m the first m manifold harmonics of the
outer surface, ``clamp`` the soft clamp into [δ_l, δ_u] (§5.3), s the re-centring shift. The
solid between both surfaces is one layer of quadratic serendipity wedges (Wedge15), differentiable
in α, so ∂λ/∂α flows through the core eigen-solve as for the bars (:class:`OffsetSolid` reuses
:class:`~designs.frequency.bar.ExtrudedBar`'s assembly and modal analysis).

:func:`bell_surface` builds a handbell-like outer surface of revolution (crown, waist, flared
mouth; open at the mouth). Its triangulation has an n-fold rotational symmetry, so the bell's
modes with circumferential wavenumber 1 ≤ m < n/2 come in exactly degenerate pairs; a pair is
tuned as one tone with ``lock`` (Musialski et al. 2016 §6.1, the rabbit bell). The problem is a
:class:`~designs.frequency.Problem` with ``shape="bell"``.
"""

from __future__ import annotations

import numpy as np
import torch

from torchfem.errors import TorchFEMError
from torchfem.harmonics import SoftClamp, manifold_harmonics
from torchfem.materials import Isotropic

from .bar import ExtrudedBar


def bell_surface(
    height: float = 0.08,
    mouth_radius: float = 0.05,
    n_around: int = 24,
    n_profile: int = 8,
) -> tuple[np.ndarray, np.ndarray]:
    """Outer surface of a handbell: the profile r(s) = R (0.55 + 0.45 s^2.2) from the crown
    (s = 0, a flat cap whose centre is one vertex) to the mouth (s = 1), revolved.

    Parameters
    ----------
    height, mouth_radius : metres.
    n_around : vertices per ring (the rotational symmetry order).
    n_profile : rings from the crown edge to the mouth.

    Returns
    -------
    vertices : (1 + n_cap + n_profile · n_around, 3), z up, mouth at z = 0.
    faces : (f, 3), counter-clockwise seen from outside (outward normals).
    """
    if n_around < 6 or n_profile < 2:
        raise TorchFEMError(
            f"a bell needs n_around >= 6 and n_profile >= 2, got {n_around}, {n_profile}"
        )
    if height <= 0 or mouth_radius <= 0:
        raise TorchFEMError(
            f"height and mouth_radius must be positive, got {height}, {mouth_radius}"
        )
    R = mouth_radius
    s = np.linspace(0, 1, n_profile)
    r = R * (0.55 + 0.45 * s**2.2)
    z = height * (1 - s)
    # crown: a flat cap from the pole to the crown edge, rings at 1/2 of its radius
    r = np.concatenate([[0.5 * r[0]], r])
    z = np.concatenate([[z[0]], z])
    t = 2 * np.pi * np.arange(n_around) / n_around
    rings = np.stack(
        [
            np.column_stack([ri * np.cos(t), ri * np.sin(t), np.full(n_around, zi)])
            for ri, zi in zip(r, z, strict=True)
        ]
    )
    V = np.concatenate([[[0.0, 0.0, height]], rings.reshape(-1, 3)])
    idx = 1 + np.arange(len(r) * n_around).reshape(len(r), n_around)
    nxt = np.roll(idx, -1, axis=1)
    fan = np.column_stack([np.zeros(n_around, dtype=np.int64), idx[0], nxt[0]])
    a, b, c, d = idx[:-1], nxt[:-1], nxt[1:], idx[1:]
    quads = np.concatenate(
        [np.stack([a, d, b], -1).reshape(-1, 3), np.stack([b, d, c], -1).reshape(-1, 3)]
    )
    F = np.concatenate([fan, quads]).astype(np.int64)
    # outward: the pole's fan normal must point up (+z)
    p = V[F[0]]
    if np.cross(p[1] - p[0], p[2] - p[0])[2] < 0:
        F = F[:, [0, 2, 1]]
    return V, F


class OffsetSolid(ExtrudedBar):
    """The solid between a fixed outer surface and its inward offset by a wall field.

    Parameters
    ----------
    vertices : (n, 3) outer surface in metres; faces : (f, 3) with outward orientation (open
        or closed surface).
    material : :class:`~torchfem.materials.Isotropic`.
    wall : initial wall thickness in metres (float or (n,)).
    bounds : (δ_l, δ_u) wall bounds of the soft clamp (m).
    n_harmonics : m, the design parameters (manifold harmonics of the outer surface).
    directions : (n, 3) unit offset directions ν (default: area-weighted vertex normals).
    """

    def __init__(
        self,
        vertices,
        faces,
        material: Isotropic,
        wall=0.003,
        bounds=(0.001, 0.006),
        n_harmonics: int = 16,
        directions=None,
    ):
        import trimesh

        self.points = np.asarray(vertices, dtype=float)
        self.triangles = np.asarray(faces, dtype=np.int64)
        if self.points.ndim != 2 or self.points.shape[1] != 3:
            raise TorchFEMError(f"the outer surface needs (n, 3) vertices, got {self.points.shape}")
        self.material = material
        self.clamp = SoftClamp(*bounds)
        self.bounds = (float(bounds[0]), float(bounds[1]))
        nv = len(self.points)
        w0 = torch.as_tensor(wall, dtype=torch.float64).expand(nv).clone()
        if ((w0 <= bounds[0]) | (w0 >= bounds[1])).any():
            raise TorchFEMError(f"the initial wall must lie strictly inside the bounds {bounds}")
        if directions is None:
            directions = trimesh.Trimesh(self.points, self.triangles, process=False).vertex_normals
        self.directions = torch.as_tensor(np.array(directions, dtype=float))
        self.mirror = None
        self.basis = torch.as_tensor(manifold_harmonics(self.points, self.triangles, n_harmonics))
        self.shift = self.clamp.inverse(w0)
        self._build_connectivity()

    def inner(self, alpha: torch.Tensor) -> torch.Tensor:
        """Inner surface vertices (n, 3): x̄ − δ' ν."""
        return self.points_t.to(alpha) - self.thickness(alpha)[:, None] * self.directions.to(alpha)

    @property
    def points_t(self) -> torch.Tensor:
        return torch.as_tensor(self.points)

    def nodes(self, alpha: torch.Tensor) -> torch.Tensor:
        """Wedge nodes (n_nodes, 3): inner corners, outer corners, inner and outer edge mids,
        mid-wall nodes (the bar's block order, inner = bottom, outer = top)."""
        return self.layer.nodes(self.inner(alpha), self.points_t.to(alpha))

    def is_valid(self, alpha: torch.Tensor) -> bool:
        """False where an inner triangle flipped against its outer twin (a fold)."""
        f = torch.as_tensor(self.triangles)
        x, y = self.inner(alpha.detach())[f], self.points_t[f]
        ni = torch.linalg.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])
        no = torch.linalg.cross(y[:, 1] - y[:, 0], y[:, 2] - y[:, 0])
        return bool(((ni * no).sum(1) > 0).all())


def rim_amplitudes(bell: OffsetSolid, modes, angle: float = 0.0) -> np.ndarray:
    """Strike amplitudes a_i = |v_i · e_r| at the outer mouth vertex nearest ``angle`` (rad):
    a clapper hits the rim radially (Musialski et al. 2016, §6.1: a_i = Fᵀ|v_i|)."""
    x = bell.points
    rim = np.flatnonzero(np.isclose(x[:, 2], x[:, 2].min()))
    k = rim[np.argmin(np.abs(np.angle(np.exp(1j * (np.arctan2(x[rim, 1], x[rim, 0]) - angle)))))]
    er = np.array([x[k, 0], x[k, 1], 0.0]) / np.hypot(x[k, 0], x[k, 1])
    node = len(x) + k  # the outer-corner block
    v = modes.vectors.detach().cpu().numpy()[node]  # (3, n_modes)
    return np.abs(er @ v)
