"""2.5D metallophone bars: a 2D outline extruded with a varying thickness, as a Wedge15 solid.

The top face is flat (z = 0, the struck face); the bottom is z = −t(x, y). The thickness per
outline vertex is t = clamp(Γ α + s): Γ holds the first m manifold harmonics of the outline's
triangulation, ``clamp`` the soft clamp into [t_min, t_max] (Musialski et al. 2016, §5.3), s
the re-centring shift. One layer of quadratic serendipity wedges through the thickness
represents bending exactly to the element's order (quadratic displacement through the
thickness).

K and M are assembled on all dofs (a free bar: metallophone bars rest on cords at the nodal
lines) and differentiated in the node coordinates by autograd, so ∂λ/∂α flows through the
core eigen-solve.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import torch

from torchfem.assembly import Assembler
from torchfem.elements import Wedge15, bilinear_energies, isotropic_stiffness, modal_energies
from torchfem.errors import TorchFEMError
from torchfem.harmonics import SoftClamp, manifold_harmonics
from torchfem.linalg import eigsh
from torchfem.materials import Isotropic

from ..wedge_layer import WedgeLayer


@dataclass(frozen=True)
class Modes:
    """Free-vibration modes: ``frequencies`` (n,) Hz ascending, ``eigenvalues`` (n,) (rad/s)²,
    ``vectors`` (n_nodes, 3, n) M-orthonormal mode shapes, ``kind`` per mode ("vertical",
    "other"), rigid-body modes excluded; ``vertical_share`` (n,) the z share of each mode's
    kinetic energy, ``even`` (n,) whether it is even about y = 0, and ``stiffness``/``mass``
    the CSR values of K and M they solve."""

    frequencies: torch.Tensor
    eigenvalues: torch.Tensor
    vectors: torch.Tensor
    kind: tuple[str, ...]
    vertical_share: np.ndarray | None = None
    even: np.ndarray | None = None
    stiffness: torch.Tensor | None = None
    mass: torch.Tensor | None = None


class ExtrudedBar:
    """A bar cut from plate along ``points``/``triangles`` with a thickness field.

    Parameters
    ----------
    points : (n, 2) outline triangulation vertices in metres.
    triangles : (t, 3) counter-clockwise.
    material : :class:`~torchfem.materials.Isotropic` (E in Pa, density in kg/m³).
    thickness : initial thickness in metres (float or (n,)).
    bounds : (t_min, t_max) in metres for the soft clamp.
    n_harmonics : m, the number of design parameters.
    symmetric : keep the thickness mirror-symmetric about y = 0 (the outline and triangulation
        must be symmetric); needed to tell vertical bending from torsion exactly.
    """

    def __init__(
        self,
        points,
        triangles,
        material: Isotropic,
        thickness=0.01,
        bounds=(0.002, 0.012),
        n_harmonics: int = 16,
        symmetric: bool = False,
    ):
        self.points = np.asarray(points, dtype=float)
        self.triangles = np.asarray(triangles, dtype=np.int64)
        self.material = material
        self.clamp = SoftClamp(*bounds)
        self.bounds = (float(bounds[0]), float(bounds[1]))
        nv = len(self.points)
        t0 = torch.as_tensor(thickness, dtype=torch.float64).expand(nv).clone()
        if ((t0 <= bounds[0]) | (t0 >= bounds[1])).any():
            raise TorchFEMError(
                f"initial thickness must lie strictly inside the bounds {bounds}, got "
                f"{float(t0.min()):.4g}..{float(t0.max()):.4g}"
            )
        self.mirror = _mirror_map(self.points) if symmetric else None
        if symmetric and self.mirror is None:
            raise TorchFEMError("symmetric=True needs an outline mesh symmetric about y = 0")
        extra = 2 * n_harmonics if symmetric else n_harmonics
        G = manifold_harmonics(self.points, self.triangles, min(extra, nv - 2))
        if symmetric:
            G = 0.5 * (G + G[self.mirror])
            G = G[:, np.sqrt((G**2).mean(0)) > 0.5][:, :n_harmonics]  # even harmonics only
            G = G / np.sqrt((G**2).mean(0))
        if G.shape[1] < n_harmonics:
            raise TorchFEMError(
                f"the triangulation supports only {G.shape[1]} harmonics, asked {n_harmonics}"
            )
        self.basis = torch.as_tensor(G)
        self.shift = self.clamp.inverse(t0)
        self._build_connectivity()

    # ------------------------------------------------------------------ geometry
    @property
    def n_params(self) -> int:
        return self.basis.shape[1]

    def thickness(self, alpha: torch.Tensor) -> torch.Tensor:
        """Thickness per outline vertex (n,) in metres."""
        return self.clamp(self.basis.to(alpha) @ alpha + self.shift.to(alpha))

    def is_valid(self, alpha: torch.Tensor) -> bool:
        """Every thickness field of the soft clamp is a valid bar."""
        return True

    def recentre(self, alpha: torch.Tensor) -> torch.Tensor:
        """Make the current thickness the clamp's origin (Musialski et al. 2016, §5.3); returns
        α = 0."""
        self.shift = self.clamp.inverse(self.thickness(alpha.detach()))
        return torch.zeros_like(alpha)

    def _build_connectivity(self):
        layer = WedgeLayer(self.triangles, len(self.points))
        edges, nv = layer.edges, len(self.points)
        ne = len(edges)
        bot, bmid = np.arange(nv), 2 * nv + np.arange(ne)
        vmid = 2 * nv + 2 * ne + np.arange(nv)
        self.layer = layer
        self.edges = edges
        self.cells = layer.cells
        self.n_nodes = layer.n_nodes
        d = 3
        self.cell_dofs = (self.cells[:, :, None] * d + torch.arange(d)).reshape(len(self.cells), -1)
        xy = np.concatenate(
            [
                self.points,
                self.points,
                self.points[edges].mean(1),
                self.points[edges].mean(1),
                self.points,
            ]
        )
        self.xy = torch.as_tensor(xy)
        # z = −w t: the weights that interpolate the vertex thickness to each node
        self._depth_rows = np.concatenate([bot, bmid, vmid])

    def nodes(self, alpha: torch.Tensor) -> torch.Tensor:
        """Node coordinates (n_nodes, 3): top z = 0, bottom z = −t, mids interpolated."""
        t = self.thickness(alpha)
        nv = len(self.points)
        ne = len(self.edges)
        e = torch.as_tensor(self.edges, device=t.device)
        z = torch.cat(
            [
                -t,
                torch.zeros(nv, dtype=t.dtype, device=t.device),
                -0.5 * (t[e[:, 0]] + t[e[:, 1]]),
                torch.zeros(ne, dtype=t.dtype, device=t.device),
                -0.5 * t,
            ]
        )
        return torch.cat([self.xy.to(t), z[:, None]], dim=1)

    # ------------------------------------------------------------------ physics
    @cached_property
    def assembler(self) -> Assembler:
        return Assembler(self.cell_dofs, torch.ones(3 * self.n_nodes, dtype=torch.bool))

    def matrices(self, alpha: torch.Tensor):
        """CSR values (nnz,) of K and M on :attr:`assembler`'s pattern, differentiable in α."""
        x = self.nodes(alpha)
        coords = x[self.cells]
        el = Wedge15()
        Ke = isotropic_stiffness(el, coords, self.material)
        Me = el.mass(coords, float(self.material.density))
        return self.assembler.values(Ke), self.assembler.values(Me)

    def modes(self, alpha: torch.Tensor, n: int = 12, grad: bool = True) -> Modes:
        """The first ``n`` elastic modes (the 6 rigid-body modes are dropped).

        The eigenvalues are differentiable in α (the vectors are not): the eigen-solve runs on
        detached matrices and ∂λ_i/∂x = v_iᵀ (∂K/∂x − λ_i ∂M/∂x) v_i (first-order
        perturbation, M-orthonormal v_i) comes from :func:`modal_energies`, whose graph is
        a few small tensors per cell instead of the (n_cells, 45, 45) element matrices: the
        k backward passes of a Jacobian cost several times less. For a repeated eigenvalue the
        individual derivatives depend on the basis of the cluster, their sum does not
        (use cluster means, as :class:`~designs.frequency.FrequencyProperties` does).
        ``grad=False`` returns detached eigenvalues; :meth:`eigenvalues_with_grad` then attaches
        the gradient to the few that are needed.
        """
        x = self.nodes(alpha)
        with torch.no_grad():
            coords = x.detach()[self.cells]
            el = Wedge15()
            Ke = isotropic_stiffness(el, coords, self.material)
            Me = el.mass(coords, float(self.material.density))
            K, M = self.assembler.values(Ke), self.assembler.values(Me)
        pattern = self.assembler.pattern
        # a shift well below the spectrum but not at round-off distance from the 6 rigid modes,
        # so that their residuals are measured against a meaningful scale
        dK, dM = pattern.diagonal(K), pattern.diagonal(M)
        sigma = -1e-5 * float((dK / dM).max())
        # ARPACK at machine precision (tol=0): a looser tol lets Lanczos miss one member of a
        # degenerate pair (seen on the bells). M = M₁ ⊗ I₃ (the wedge mass ρ∫NᵀN per
        # component), so ARPACK's M-products use the 9× smaller M₁ (mass_block=3). A trailing
        # cluster cut by the count is dropped (mode pairs of symmetric bars and bells): every
        # returned cluster is whole and its mean exact; the counted modes sit well below the
        # spares at the end (extra_modes), and a caller left with too few says so.
        pairs = eigsh(
            pattern, K, M, n + 6, sigma=sigma, backend="splu", mass_block=3, cut_cluster="drop"
        )
        lam = pairs.eigenvalues[6:]
        if len(lam) == 0:
            raise TorchFEMError(f"no whole cluster of elastic modes among the first {n}: ask more")
        if float(lam[0]) <= 1e-6 * float(lam[-1]):
            raise TorchFEMError("more than 6 zero-frequency modes: the bar is not connected")
        V = pairs.eigenvectors[:, 6:].reshape(self.n_nodes, 3, -1)
        if grad and x.requires_grad:
            e = modal_energies(Wedge15(), x[self.cells], V[self.cells], self.material, lam)
            lam = lam + (e - e.detach())  # value λ, gradient v_iᵀ (dK − λ_i dM) v_i
        freq = torch.sqrt(lam.clamp_min(0)) / (2 * torch.pi)
        share, even = self._vertical_shares(V, M)
        kind = tuple("vertical" if v else "other" for v in (share > 0.5) & even)
        return Modes(freq, lam, V, kind, share, even, K, M)

    def eigenvalues_with_grad(self, alpha: torch.Tensor, modes: Modes, indices) -> torch.Tensor:
        """λ[indices] of ``modes`` (computed at ``alpha``) with their gradient in α attached,
        (len(indices),)."""
        idx = torch.as_tensor(indices, dtype=torch.long)
        lam = modes.eigenvalues.detach()[idx]
        x = self.nodes(alpha)
        if not x.requires_grad or len(idx) == 0:
            return lam
        U = modes.vectors.detach()[:, :, idx]
        e = modal_energies(Wedge15(), x[self.cells], U[self.cells], self.material, lam)
        return lam + (e - e.detach())

    def _vertical_shares(self, V, M) -> tuple[np.ndarray, np.ndarray]:
        """The z share of each mode's kinetic energy (k,) and whether it is even about y = 0
        (k,) bool (all True for asymmetric outlines). A mode is "vertical" when z dominates
        (share > 0.5) and it is even: bending in the struck direction, and longitudinal-free;
        "other" otherwise (torsion, lateral bending, in-plane modes)."""
        # M = M₁ ⊗ I₃, so the kinetic energy of each component is uᵀ_a M₁ u_a (one matmat)
        M1 = self.assembler.pattern.scipy(M)[::3, ::3]
        u = V.detach().cpu().numpy()  # (n_nodes, 3, k)
        e = np.einsum("nak,nak->ak", u, np.stack([M1 @ u[:, a] for a in range(3)], axis=1))
        share = e[2] / e.sum(0)
        even = np.ones(len(share), dtype=bool)
        if self.node_mirror is not None:
            m = u[self.node_mirror] * np.array([1.0, -1.0, 1.0])[:, None]
            d = u.reshape(-1, u.shape[-1])
            m = m.reshape(d.shape)
            even = np.linalg.norm(d - m, axis=0) < np.linalg.norm(d + m, axis=0)
        return share, even

    def vertical_share_with_grad(self, alpha: torch.Tensor, modes: Modes, j: int) -> torch.Tensor:
        """z share of mode ``j``'s kinetic energy, z = vᵀM_z v / vᵀMv, with its gradient in α
        attached (a scalar tensor); ``modes`` computed at ``alpha``, mode j simple.

        The share depends on the mode shape, so its derivative needs the eigenvector's: with
        v M-normalized, dz = 2 vᵀ(M_z − zM) dv + vᵀ(dM_z − z dM) v, and the component of dv
        along v drops out. The adjoint w, (K − λM) w = −(M_z − zM) v with vᵀMw = 0 (one bordered
        sparse solve), turns the first term into 2 wᵀ(dK − λ dM) v, a bilinear modal energy
        like the one of :func:`modal_energies`. Near a veering of two modes w is dominated by
        the partner, whose share moves the other way.
        """
        import scipy.sparse as sp
        from scipy.sparse.linalg import splu

        pattern = self.assembler.pattern
        K, M = pattern.scipy(modes.stiffness), pattern.scipy(modes.mass)
        v = modes.vectors.detach()[:, :, j].cpu().numpy()  # (n_nodes, 3)
        lam = float(modes.eigenvalues[j])
        vf = v.reshape(-1)
        Mv = M @ vf
        vz = np.zeros_like(v)
        vz[:, 2] = v[:, 2]
        Mzv = M @ vz.reshape(-1)
        z = float(vf @ Mzv) / float(vf @ Mv)
        bordered = sp.bmat(
            [[K - lam * M, sp.csr_matrix(Mv[:, None])], [sp.csr_matrix(Mv[None, :]), None]], "csc"
        )
        rhs = np.concatenate([-(Mzv - z * Mv), [0.0]])
        try:
            w = splu(bordered).solve(rhs)[:-1].reshape(v.shape)
        except RuntimeError:
            raise TorchFEMError(
                f"mode {j} is repeated: the vertical share of one member has no gradient"
            ) from None
        x = self.nodes(alpha)
        cells = self.cells
        V = torch.as_tensor(np.stack([v, v], axis=-1)).to(x)[cells]  # (c, a, 3, 2)
        W = torch.as_tensor(np.stack([w, v], axis=-1)).to(x)[cells]
        strain, kinetic, kinetic_z = bilinear_energies(Wedge15(), x[cells], V, W, self.material)
        # pair 0: wᵀ(K − λM)v; pair 1: vᵀ M v and vᵀ M_z v
        s = 2 * (strain[0] - lam * kinetic[0]) + kinetic_z[1] - z * kinetic[1]
        return torch.as_tensor(z, dtype=x.dtype) + (s - s.detach())

    @cached_property
    def node_mirror(self) -> np.ndarray | None:
        """Index of each node's mirror image about y = 0 (None for asymmetric outlines)."""
        if self.mirror is None:
            return None
        x = self.nodes(torch.zeros(self.n_params, dtype=torch.float64)).numpy()
        return _mirror_map(x, axis=1)

    # ------------------------------------------------------------------ outputs
    def surface(self, alpha: torch.Tensor):
        """Closed triangle surface of the bar (vertices (n, 3), faces (f, 3)) for STL output:
        the linear corners of every wedge's boundary faces."""
        x = self.nodes(alpha).detach().cpu().numpy()
        nv = len(self.points)
        tri = self.triangles
        faces = [tri[:, [0, 2, 1]], nv + tri]  # bottom (outward −z), top
        # side walls along boundary edges
        e = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
        key = np.sort(e, axis=1)
        _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        bnd = e[cnt[inv] == 1]  # oriented counter-clockwise around the outline
        a, b = bnd[:, 0], bnd[:, 1]
        faces += [np.column_stack([a, b, nv + b]), np.column_stack([a, nv + b, nv + a])]
        used = np.arange(2 * nv)
        return x[used], np.concatenate(faces)

    def volume(self, alpha: torch.Tensor) -> torch.Tensor:
        x = self.nodes(alpha)
        return Wedge15().volume(x[self.cells]).sum()


def _mirror_map(x: np.ndarray, axis: int = 1) -> np.ndarray | None:
    """For each point, the index of its mirror image about coordinate ``axis`` = 0, or None."""
    from scipy.spatial import cKDTree

    x = np.asarray(x, dtype=float)
    y = x.copy()
    y[:, axis] *= -1
    d, idx = cKDTree(x).query(y)
    scale = float(np.ptp(x, axis=0).max())
    if d.max() > 1e-9 * scale:
        return None
    return idx
