"""The gamut as a signed distance field on a normalized n-D grid (Zhu et al. 2017, §5.3).

The property points ``p = [ρ, e…]`` of a database are mapped to the unit cube of their box
``[lower, upper]``; a Cartesian grid of ``resolution`` cells per unit length (plus ``margin``
cells outside the cube on every side) holds Φ at its cell centres:

1. **Near the points**, the implicit function of Zhu & Bridson (2005),
   ``Φ(x) = ‖x − x̄‖ − r``, with ``x̄`` the kernel-weighted mean of the points within ``2r`` of
   the cell centre ``x`` (kernel ``max(0, 1 − d²/(2r)²)³``).
2. **The far field**: the paper propagates the zero level set by fast marching. scikit-fmm
   ships only a C++ source distribution, which does not build under this project's
   ``--no-build-isolation`` install, so here the distance of every cell to the nearest cell of
   the other sign comes from SciPy's exact Euclidean distance transform
   (:func:`scipy.ndimage.distance_transform_edt`, any dimension) — an exact distance between
   cell centres where fast marching is first order — less half a cell (the interface lies
   between the two centres). The first layer of cells on either side keeps Zhu & Bridson's
   sub-cell values.
3. **Smoothing**: a few explicit steps of ``∂Φ/∂t = ΔΦ`` (time step ``h²/(4n)``, stable).

Φ is a distance in normalized units (the unit cube's side is 1), ≤ 0 inside. For points that
fill a region, the zero level set lies about 0.6 r outside the outermost points (r the particle
radius, about a grid cell), so every sample lies inside its gamut. Queries
interpolate the grid multilinearly in torch, so ``phi`` is differentiable (autograd through the
interpolation weights: ∇Φ is the interpolant's exact gradient), batched and on any device;
outside the grid the distance to the grid's box is added.
"""

from __future__ import annotations

import itertools
import math
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch
from scipy import ndimage
from scipy.spatial import cKDTree

from torchfem.errors import TorchFEMError

from .gamut import CONSTANTS_2D, Gamut

__all__ = ["GamutSDF", "interpolate", "load_gamut", "signed_distance_grid"]

FORMAT_VERSION = 1
DEFAULT_RESOLUTION = {2: 64, 3: 32, 4: 20, 5: 12}  # cells per unit length, by dimension


def _centres(resolution: int, margin: int, dim: int) -> list[np.ndarray]:
    h = 1.0 / resolution
    axis = (np.arange(resolution + 2 * margin) - margin + 0.5) * h
    return [axis] * dim


def signed_distance_grid(
    points, resolution: int, margin: int = 3, radius: float | None = None, smoothing: int = 3
) -> tuple[np.ndarray, float]:
    """Φ (float64, ``resolution + 2 margin`` cells per axis) of points in the unit cube.

    Parameters
    ----------
    points : (n_points, dim) coordinates in [0, 1]^dim.
    resolution : grid cells per unit length (cell size h = 1/resolution).
    margin : cells outside the unit cube on every side.
    radius : Zhu & Bridson's particle radius r; default ``max(0.75 √dim h, d_nn)``, d_nn the
        median distance from a point to its nearest neighbour (so that a lone point's cell
        corners lie inside, and neighbouring points' balls overlap).
    smoothing : explicit steps of ∂Φ/∂t = ΔΦ.

    Returns
    -------
    phi, radius : the grid (``[i_1, …, i_dim]``, cell centre ``(i − margin + 1/2) h``) and the
        radius used.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> pts = rng.random((4000, 2)) * 0.5 + 0.25            # the square [1/4, 3/4]²
    >>> phi, r = signed_distance_grid(pts, 32)
    >>> bool(phi[16 + 3, 16 + 3] < -0.2), bool(phi[1, 1] > 0.2)   # centre inside, corner out
    (True, True)
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or len(pts) == 0 or not np.isfinite(pts).all():
        raise TorchFEMError(f"points must be a finite (n, dim) array, got shape {pts.shape}")
    dim = pts.shape[1]
    h = 1.0 / resolution
    tree = cKDTree(pts)
    if radius is None:
        d_nn = np.median(tree.query(pts, k=2)[0][:, 1]) if len(pts) > 1 else 0.0
        radius = max(0.75 * math.sqrt(dim) * h, float(d_nn))
    R = 2.0 * radius
    axes = _centres(resolution, margin, dim)
    shape = tuple(len(a) for a in axes)
    grids = np.meshgrid(*axes, indexing="ij")
    centres = np.stack([g.reshape(-1) for g in grids], axis=1)
    pairs = cKDTree(centres).sparse_distance_matrix(tree, R, output_type="coo_matrix")
    ci, pj, d = pairs.row, pairs.col, pairs.data
    w = np.clip(1 - (d / R) ** 2, 0, None) ** 3
    wsum = np.bincount(ci, w, minlength=len(centres))
    defined = wsum > 0
    mean = np.stack([np.bincount(ci, w * pts[pj, a], minlength=len(centres)) for a in range(dim)])
    mean = mean.T[defined] / wsum[defined, None]
    near = np.full(len(centres), np.inf)
    near[defined] = np.linalg.norm(centres[defined] - mean, axis=1) - radius
    near = near.reshape(shape)
    inside = near < 0
    if not inside.any():
        raise TorchFEMError("no grid cell lies inside the points' surface: refine the grid")
    # far field: the exact distance to the nearest cell centre of the other sign, corrected by
    # that cell's own (sub-cell) value, as fast marching from the band would
    out_d, out_i = ndimage.distance_transform_edt(~inside, sampling=h, return_indices=True)
    in_d, in_i = ndimage.distance_transform_edt(inside, sampling=h, return_indices=True)
    at_in = np.clip(near[tuple(out_i)], -radius, 0.0)  # the nearest inside cell's depth
    at_out = np.clip(near[tuple(in_i)], 0.0, 0.5 * h)  # the nearest outside cell's height
    phi = np.where(inside, -(in_d - at_out), out_d + at_in)
    # cells beside the interface keep Zhu & Bridson's sub-cell values
    band = np.isfinite(near) & (np.where(inside, in_d, out_d) <= h * (1 + 1e-9))
    phi[band] = near[band]
    for _ in range(int(smoothing)):  # ∂Φ/∂t = ΔΦ, explicit: Φ += dt/h² · (Σ second differences)
        phi = phi + (0.25 / dim) * ndimage.laplace(phi, mode="nearest")
    return phi, float(radius)


def interpolate(values: torch.Tensor, n: int, u: torch.Tensor, resolution: int, margin: int):
    """Multilinear interpolation of a cell-centred grid at normalized points.

    Parameters
    ----------
    values : the grid flattened in C order, ``n`` cells per axis (``n^dim`` values).
    u : (m, dim) points in normalized coordinates; cell ``i`` of an axis is centred at
        ``(i − margin + 1/2) / resolution``.

    Returns
    -------
    (m,) values, differentiable in ``u`` (the interpolant's exact gradient); points beyond the
    outermost cell centres get the value there plus their distance to that box.

    Examples
    --------
    >>> axis = (torch.arange(4) - 1 + 0.5) / 2           # 4 cells, resolution 2, margin 1
    >>> grid = (axis[:, None] + 2 * axis[None, :]).reshape(-1).double()   # f = x + 2y
    >>> u = torch.tensor([[0.3, 0.6]], dtype=torch.float64)
    >>> round(float(interpolate(grid, 4, u, 2, 1)[0]), 12)
    1.5
    """
    if u.dim() != 2 or n ** u.shape[1] != values.numel():
        raise TorchFEMError(
            f"points need shape (m, dim) with n^dim = {values.numel()} grid values, got "
            f"{tuple(u.shape)}"
        )
    dim = u.shape[1]
    h = 1.0 / resolution
    first, last = (0.5 - margin) * h, (n - 0.5 - margin) * h  # the outermost cell centres
    uc = u.clamp(first, last)
    g = (uc - first) / h  # continuous index in [0, n − 1]
    i0 = g.detach().floor().clamp(0, n - 2)
    t = g - i0
    i0 = i0.long()
    strides = torch.tensor([n ** (dim - 1 - a) for a in range(dim)], device=u.device)
    base = (i0 * strides).sum(dim=1)
    out = u.new_zeros(u.shape[0])
    for corner in itertools.product((0, 1), repeat=dim):
        c = torch.tensor(corner, device=u.device, dtype=torch.bool)
        w = torch.where(c, t, 1 - t).prod(dim=1)
        out = out + w * values[base + int((c.long() * strides).sum())]
    return out + (u - uc).norm(dim=1)


class GamutSDF(Gamut):
    """A gamut ``Φ(p) ≤ 0`` stored as a signed distance field on a normalized grid.

    Parameters
    ----------
    values : Φ on the grid, ``(resolution + 2 margin,) * dim``, in normalized units.
    lower, upper : (dim,) the box of ``p`` mapped onto the unit cube (the optimizer's box).
    symmetry : ``"isotropic"``, ``"cubic"`` or ``"orthotropic"``: ``p = [density, constants]``
        in the order of :data:`~designs.twoscale.gamut.CONSTANTS_2D`.
    resolution, margin : grid cells per unit length and cells outside the unit cube per side.
    radius : the particle radius the field was built with (normalized units; information).

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> p = rng.random((3000, 3)) * [1.0, 0.5, 0.4]          # a box of ρ, E, ν
    >>> g = GamutSDF.from_points(p, symmetry="isotropic")
    >>> q = torch.tensor([[0.5, 0.25, 0.2], [0.5, 0.25, 2.0]], dtype=torch.float64)
    >>> (g.phi(q) <= 0).tolist()
    [True, False]
    """

    def __init__(self, values, lower, upper, symmetry: str, resolution: int, margin: int,
                 radius: float = float("nan")):  # fmt: skip
        if symmetry not in CONSTANTS_2D:
            raise TorchFEMError(f"symmetry must be one of {sorted(CONSTANTS_2D)}, got {symmetry!r}")
        self.symmetry = symmetry
        dim = len(self.names)
        v = torch.as_tensor(np.asarray(values), dtype=torch.float64)
        if v.dim() != dim or set(v.shape) != {resolution + 2 * margin}:
            raise TorchFEMError(
                f"a {symmetry} gamut's grid has {dim} axes of resolution + 2 margin = "
                f"{resolution + 2 * margin} cells, got shape {tuple(v.shape)}"
            )
        self.values = v
        self.lower = torch.as_tensor(lower, dtype=torch.float64).reshape(dim)
        self.upper = torch.as_tensor(upper, dtype=torch.float64).reshape(dim)
        if not bool((self.upper > self.lower).all()):
            raise TorchFEMError("upper must exceed lower in every coordinate")
        self.resolution, self.margin, self.radius = int(resolution), int(margin), float(radius)
        self._on: dict = {}

    # ------------------------------------------------------------------------- construction
    @classmethod
    def from_points(cls, points, symmetry: str = "cubic", lower=None, upper=None,
                    resolution: int | None = None, margin: int = 3, radius=None,
                    smoothing: int = 3) -> GamutSDF:  # fmt: skip
        """The SDF of property points (n, dim); the box defaults to the points' bounding box."""
        pts = np.asarray(points, dtype=np.float64)
        dim = len(CONSTANTS_2D.get(symmetry, ())) + 1
        if pts.ndim != 2 or pts.shape[1] != dim:
            raise TorchFEMError(f"{symmetry} points need shape (n, {dim}), got {pts.shape}")
        lo = pts.min(0) if lower is None else np.asarray(lower, dtype=np.float64)
        hi = pts.max(0) if upper is None else np.asarray(upper, dtype=np.float64)
        hi = np.where(hi > lo, hi, lo + 1e-12)
        res = resolution or DEFAULT_RESOLUTION.get(dim, 10)
        phi, r = signed_distance_grid((pts - lo) / (hi - lo), res, margin, radius, smoothing)
        return cls(phi, lo, hi, symmetry, res, margin, r)

    @classmethod
    def from_database(cls, database, **options) -> GamutSDF:
        """The SDF of a :class:`~designs.twoscale.database.Database`'s property points."""
        return cls.from_points(database.properties, database.symmetry, **options)

    # ------------------------------------------------------------------------- queries
    @property
    def h(self) -> float:
        """Grid cell size in normalized units."""
        return 1.0 / self.resolution

    def _grid(self, like: torch.Tensor) -> torch.Tensor:
        key = (like.dtype, like.device)
        if key not in self._on:
            self._on[key] = self.values.to(dtype=like.dtype, device=like.device).reshape(-1)
        return self._on[key]

    def phi_normalized(self, u: torch.Tensor) -> torch.Tensor:
        """Φ (n,) at normalized points ``u`` (n, dim) (see :func:`interpolate`)."""
        return interpolate(self._grid(u), self.values.shape[0], u, self.resolution, self.margin)

    def phi(self, p: torch.Tensor) -> torch.Tensor:
        """Φ (n,) of property rows ``p`` (n, dim): ≤ 0 inside; normalized distance units;
        differentiable in ``p``."""
        p = torch.as_tensor(p)
        if not torch.is_floating_point(p):
            p = p.double()
        return self.phi_normalized(self.normalize(p))

    def grad(self, p: torch.Tensor) -> torch.Tensor:
        """∇Φ (n, dim) with respect to ``p`` (autograd through the interpolation)."""
        q = torch.as_tensor(p).detach().double().requires_grad_(True)
        (g,) = torch.autograd.grad(self.phi(q).sum(), q)
        return g

    def volume(self) -> float:
        """Volume of ``Φ ≤ 0`` in normalized units (cells inside times hⁿ): the gamut's size."""
        return float((self.values <= 0).sum()) * self.h ** self.values.dim()

    # ------------------------------------------------------------------------- files
    def arrays(self, prefix: str = "sdf_") -> dict:
        """The arrays :meth:`save` writes (for storing beside a database)."""
        return {
            f"{prefix}values": self.values.numpy().astype(np.float32),
            f"{prefix}lower": self.lower.numpy(),
            f"{prefix}upper": self.upper.numpy(),
            f"{prefix}meta": np.array(
                [FORMAT_VERSION, self.resolution, self.margin, self.radius], dtype=np.float64
            ),
            f"{prefix}symmetry": np.array(self.symmetry),
        }

    @classmethod
    def from_arrays(cls, data, prefix: str = "sdf_") -> GamutSDF:
        meta = np.asarray(data[f"{prefix}meta"])
        if int(meta[0]) > FORMAT_VERSION:
            raise TorchFEMError(f"gamut format {int(meta[0])} is newer than {FORMAT_VERSION}")
        return cls(
            np.asarray(data[f"{prefix}values"], dtype=np.float64),
            data[f"{prefix}lower"],
            data[f"{prefix}upper"],
            str(data[f"{prefix}symmetry"]),
            int(meta[1]),
            int(meta[2]),
            float(meta[3]),
        )

    def save(self, path) -> Path:
        """Write the field alone as ``.npz`` (atomically: a temporary file, then a rename)."""
        from .database import write_npz

        return write_npz(path, self.arrays())

    @classmethod
    def load(cls, path) -> GamutSDF:
        """Read a field written by :meth:`save`, or the one stored in a database file (or, when
        the database file has none, build it from its points)."""
        return load_gamut(path)


@lru_cache(maxsize=4)
def _shipped_gamut(name: str) -> GamutSDF:
    from .database import load_database

    return GamutSDF.from_database(load_database(name))


def load_gamut(name_or_path) -> Gamut:
    """The gamut of a shipped database (``"2d-cubic"``) or of an ``.npz`` file: a field saved by
    :meth:`GamutSDF.save`, or a database file (its stored field, else one built from its
    points).

    Examples
    --------
    >>> g = load_gamut("2d-cubic")
    >>> g.names
    ('density', 'E', 'nu', 'G')
    """
    from .database import SHIPPED, load_database

    if str(name_or_path) in SHIPPED:
        return _shipped_gamut(str(name_or_path))
    path = Path(name_or_path)
    if not path.is_file():
        raise TorchFEMError(
            f"{str(name_or_path)!r} is neither a shipped gamut ({', '.join(SHIPPED)}) nor a file"
        )
    try:
        with np.load(path, allow_pickle=False) as data:
            if "sdf_values" in data.files:
                return GamutSDF.from_arrays(data)
    except (OSError, ValueError, KeyError) as exc:
        raise TorchFEMError(f"{path}: not a gamut or database .npz file ({exc})") from None
    return GamutSDF.from_database(load_database(path))
