"""Building a microstructure database by the discrete–continuous sampling of Zhu et al. 2017 (§5).

2D square-symmetric (cubic) cells of ``resolution²`` voxels, two base materials (a soft one or
void, and a stiff one, both of Poisson ratio ``nu``), each cell made from its fundamental
triangle (:mod:`designs.twoscale.cells`), so every cell is exactly cubic; ``p = [ρ, E, ν, G]``.

The initial population: the uniform cells of each base material (void excluded) and
``initial`` random cells. Then, **cycle** after cycle:

1. The gamut's signed distance field from the points so far
   (:class:`~designs.twoscale.sdf.GamutSDF`, in the fixed box of physically possible
   properties, so that its volume is comparable from cycle to cycle).
2. **Stochastic step** (§5.1): every cell within ``band`` of the boundary (Φ ≥ −band) scores
   ``s = (Φ + band)/band · 1/D²`` — eq. 6, with Φ shifted so that scores are non-negative and
   largest on the boundary — where ``D(p) = Σ_k (1 − ‖p − p_k‖²/h²)⁴`` is the local sample
   density (eq. 7, h a tenth of the unit cube). Systematic resampling (Douc 2005) picks
   ``samples`` particles by score; each is perturbed (1–3 voxel flips of its triangle, or a
   periodic dilation or erosion by one voxel) and homogenized.
3. **Continuous step** (§5.2): ``continuous`` boundary cells drawn by score (each once) start
   inverse homogenizations towards targets ``q = p + ℓ d`` outside the gamut (d the normal
   ∇Φ/‖∇Φ‖ turned by a random ~17°, ℓ from 0.5 to 1.5 ``step``): MMA
   (:class:`torchfem.optim.MMA`) on the triangle's densities from ``0.5 ± 0.3``, SIMP (exponent
   3) moduli, the objective of eq. 8 (relative tensor misfit plus ``w_ρ (ρ − ρ₀)²``); then
   thresholded at 1/2 and homogenized again.
4. Growth: the volume of ``Φ ≤ 0``; sampling stops when it grows by less than ``tol``.

With void, every new cell is first repaired where a small change does it
(:func:`~designs.twoscale.cells.repair`: pores under ``min_pore`` voxels and corner-only contacts
filled, solid islands removed); cells whose solid is still not one face-connected,
load-carrying component, or that keep a corner-only contact or a small pore, are left out (the
paper filters disconnected cells). Duplicates are dropped.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np
import torch
from scipy.spatial import cKDTree

from torchfem.errors import TorchFEMError
from torchfem.optim import MMA

from .cells import (
    connected,
    corner_contacts,
    cubic_constants,
    expand,
    homogenize_small,
    n_triangle,
    repair,
    small_pores,
    triangle_of,
)
from .database import ORIGINS, VOID_E, Database
from .gamut import stiffness_2d
from .sdf import GamutSDF

__all__ = ["SamplingSettings", "build_database", "cell_properties", "physical_box"]


@dataclass(frozen=True)
class SamplingSettings:
    """The settings of :func:`build_database` (see the module's description)."""

    resolution: int = 16
    materials: tuple[float, float] = (VOID_E, 1.0)
    nu: float = 0.3
    initial: int = 1000
    samples: int = 500
    continuous: int = 24
    mma_steps: int = 40
    cycles: int = 8
    tol: float = 0.01
    step: float = 0.2  # target distance beyond the boundary (normalized units)
    band: float = 0.1  # boundary band of the stochastic step (normalized units)
    density_weight: float = 1.0
    sdf_resolution: int = 16
    min_pore: int = 5  # void: pores of fewer voxels are left out (see cells.small_pores)
    seed: int = 0
    progress: bool = True

    def __post_init__(self):
        if self.resolution < 4 or self.resolution % 2:
            raise TorchFEMError(f"resolution must be even and >= 4, got {self.resolution}")
        if min(self.initial, self.cycles + 1) < 1 or min(self.samples, self.continuous) < 0:
            raise TorchFEMError("initial must be >= 1, cycles, samples and continuous >= 0")
        soft, stiff = (float(v) for v in self.materials)
        if not 0 < soft < stiff:
            raise TorchFEMError(f"materials must be 0 < soft < stiff, got {self.materials}")
        object.__setattr__(self, "materials", (soft / stiff, 1.0))  # relative to the stiff one
        if not -1 < self.nu < 0.5:
            raise TorchFEMError(f"nu must lie in (-1, 0.5), got {self.nu}")

    @property
    def is_void(self) -> bool:
        return self.materials[0] <= 10 * VOID_E


def physical_box(materials, nu: float) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) of ``[ρ, E, ν, G]`` that any cell of these materials lies in: density in
    [0, 1], E and G at most the stiff phase's (Voigt bound), ν in (−1, 1) (2D)."""
    stiff = float(materials[1])
    return (
        np.array([0.0, 0.0, -1.0, 0.0]),
        np.array([1.0, stiff, 1.0, stiff / (2 * (1 + nu))]),
    )


def cell_properties(cells, materials=(VOID_E, 1.0), nu: float = 0.3, chunk: int = 256):
    """``[ρ, E, ν, G]`` (b, 4) float64 of square-symmetric cells (b, r, r) of two phases
    (True: the stiff one), E and G relative to the stiff modulus."""
    x = torch.as_tensor(np.asarray(cells, dtype=np.float64))
    soft, stiff = (float(v) / float(materials[1]) for v in materials)
    modulus = soft + x * (stiff - soft)
    C = homogenize_small(modulus, nu=nu, chunk=chunk)
    return torch.cat([x.mean(dim=(1, 2))[:, None], cubic_constants(C)], dim=1).numpy()


class _Sampler:
    """The growing set of cells (triangles as bits) and their properties."""

    def __init__(self, s: SamplingSettings):
        self.s = s
        self.rng = np.random.default_rng(s.seed)
        self.nt = n_triangle(s.resolution)
        self.tri = np.zeros((0, self.nt), dtype=bool)
        self.props = np.zeros((0, 4))
        self.origin = np.zeros(0, np.int8)
        self.cycle = np.zeros(0, np.int16)
        self.seen: set[bytes] = set()
        self.started: set[int] = set()  # cells that started an inverse homogenization
        self.lower, self.upper = physical_box(s.materials, s.nu)
        self.evaluated = 0

    # ------------------------------------------------------------------------- adding cells
    def add(self, tri: np.ndarray, origin: str, cycle: int) -> int:
        """Filter, deduplicate, homogenize and keep new cells; the number kept."""
        tri = np.asarray(tri, dtype=bool)
        if self.s.is_void and len(tri):  # small fixes first (the same rule in every direction)
            tri = triangle_of(repair(expand(tri, self.s.resolution), self.s.min_pore))
        keys = [t.tobytes() for t in np.packbits(tri, axis=1)]
        fresh, batch_keys = [], set()
        for i, k in enumerate(keys):
            if k not in self.seen and k not in batch_keys:
                fresh.append(i)
                batch_keys.add(k)
        tri = tri[fresh]
        self.seen.update(keys[i] for i in fresh)  # rejected cells are not tried again either
        if not len(tri):
            return 0
        cells = expand(tri, self.s.resolution)
        ok = np.ones(len(cells), dtype=bool)
        if self.s.is_void:
            ok &= cells.reshape(len(cells), -1).any(1)  # the empty cell carries nothing
            ok &= ~corner_contacts(cells)
            ok[ok] = connected(cells[ok]) & ~small_pores(cells[ok], self.s.min_pore)
        tri, cells = tri[ok], cells[ok]
        if not len(tri):
            return 0
        props = cell_properties(cells, self.s.materials, self.s.nu)
        self.evaluated += len(tri)
        good = np.isfinite(props).all(1) & (props[:, 1] > 0) & (props[:, 3] > 0)
        if self.s.is_void:  # a connected but non-percolating solid carries no load
            good &= props[:, 1] > 1e3 * self.s.materials[0]
        self.tri = np.concatenate([self.tri, tri[good]])
        self.props = np.concatenate([self.props, props[good]])
        self.origin = np.concatenate([self.origin, np.full(good.sum(), ORIGINS.index(origin))])
        self.cycle = np.concatenate([self.cycle, np.full(good.sum(), cycle)])
        return int(good.sum())

    # ------------------------------------------------------------------------- the steps
    def random_cells(self, n: int) -> np.ndarray:
        """Triangles of random cells: half voxel noise at a random density, half smoothed
        periodic noise thresholded at a random density (more often connected)."""
        from scipy.ndimage import gaussian_filter

        r, nt = self.s.resolution, self.nt
        rho = self.rng.uniform(0.1, 0.95, size=(n, 1))
        noise = self.rng.random((n, nt)) < rho
        half = n // 2
        smooth = expand(self.rng.random((half, nt)), r)
        for k in range(half):
            sigma = self.rng.uniform(0.6, 2.0)
            f = gaussian_filter(smooth[k], sigma, mode="wrap")  # commutes with D4: stays symmetric
            smooth[k] = f < np.quantile(f, rho[k, 0])
        noise[:half] = triangle_of(smooth > 0.5)
        return noise

    def gamut(self) -> GamutSDF:
        return GamutSDF.from_points(
            self.props, "cubic", self.lower, self.upper, resolution=self.s.sdf_resolution
        )

    def scores(self, gamut: GamutSDF) -> np.ndarray:
        """Eq. 6 for every cell: (Φ + band)/band · 1/D², zero deeper inside than the band."""
        u = torch.as_tensor(gamut.normalize(torch.as_tensor(self.props)))
        phi = gamut.phi_normalized(u).numpy()
        h = 0.1
        un = u.numpy()
        tree = cKDTree(un)  # eq. 7 over the neighbours within h (the kernel vanishes beyond)
        pairs = tree.sparse_distance_matrix(tree, h, output_type="coo_matrix")
        w = np.clip(1 - (pairs.data / h) ** 2, 0, None) ** 4
        D = np.bincount(pairs.row, w, minlength=len(un))
        w = np.clip(phi + self.s.band, 0, None) / self.s.band
        return w / D**2

    def systematic(self, weights: np.ndarray, n: int) -> np.ndarray:
        """Systematic resampling: n indices, index i about n · w_i / Σw times."""
        c = np.cumsum(weights)
        if c[-1] <= 0:
            return self.rng.integers(0, len(weights), n)
        u = (self.rng.random() + np.arange(n)) / n * c[-1]
        return np.minimum(np.searchsorted(c, u, side="right"), len(weights) - 1)

    def perturb(self, tri: np.ndarray) -> np.ndarray:
        """1–3 distinct voxel flips of the triangle (70 %), or a periodic dilation or erosion of
        the cell by one voxel (15 % each): both keep the D4 symmetry."""
        out = tri.copy()
        r = self.s.resolution
        kind = self.rng.random(len(tri))
        for k in np.flatnonzero(kind < 0.7):
            flips = self.rng.choice(self.nt, size=self.rng.integers(1, 4), replace=False)
            out[k, flips] ^= True
        morph = np.flatnonzero(kind >= 0.7)
        if len(morph):
            cells = expand(tri[morph], r)
            near = [np.roll(cells, s, axis=a) for a in (1, 2) for s in (1, -1)]
            dil = cells | near[0] | near[1] | near[2] | near[3]
            ero = cells & near[0] & near[1] & near[2] & near[3]
            grow = kind[morph] < 0.85
            out[morph] = triangle_of(np.where(grow[:, None, None], dil, ero))
        return out

    def starts(self, scores: np.ndarray) -> np.ndarray:
        """Up to ``continuous`` boundary cells to start inverse homogenizations from: drawn by
        score (systematic resampling, each once), none that started one before (the same start
        and target would give the same cell again)."""
        free = scores.copy()
        free[list(self.started)] = 0.0
        n = min(self.s.continuous, int((free > 0).sum()))
        if n == 0:
            return np.zeros(0, dtype=np.int64)
        pick = np.unique(self.systematic(free, 4 * n))[:n]
        self.started.update(int(i) for i in pick)
        return pick

    def continuous(self, gamut: GamutSDF, start: np.ndarray) -> np.ndarray:
        """Inverse homogenization (MMA) of the cells ``start`` towards targets beyond the
        boundary along ∇Φ; the thresholded triangles."""
        s = self.s
        if not len(start):
            return np.zeros((0, self.nt), dtype=bool)
        p = torch.as_tensor(self.props[start])
        g = gamut.grad(p)
        lo, hi = gamut.lower, gamut.upper
        gn = g * (hi - lo)  # ∇ in normalized coordinates
        direction = gn / gn.norm(dim=1, keepdim=True).clamp_min(1e-12)
        # targets spread about the normal (lengths 0.5–1.5 step, directions within ~17°), so
        # neighbouring starts reach for different points
        noise = torch.as_tensor(self.rng.normal(scale=0.3, size=direction.shape))
        direction = direction + noise - (noise * direction).sum(1, keepdim=True) * direction
        direction = direction / direction.norm(dim=1, keepdim=True).clamp_min(1e-12)
        length = torch.as_tensor(self.rng.uniform(0.5, 1.5, size=(len(p), 1))) * s.step
        q = lo + (gamut.normalize(p) + length * direction) * (hi - lo)
        q[:, 0] = q[:, 0].clamp(0.02, 0.98)
        q[:, 1] = q[:, 1].clamp_min(1e-4)
        q[:, 2] = q[:, 2].clamp(-0.95, 0.95)
        q[:, 3] = q[:, 3].clamp_min(1e-4)
        C0 = stiffness_2d("cubic", q[:, 1:])
        rho0 = q[:, 0]
        m = torch.tensor([1.0, 1.0, math.sqrt(2.0)], dtype=torch.float64)
        W = m[:, None] * m[None, :]  # Mandel weights: the tensor norm
        scale0 = (C0 * W).norm(dim=(1, 2)) ** 2
        x = torch.where(torch.as_tensor(self.tri[start]), 0.8, 0.2).double().requires_grad_(True)
        soft, stiff = (float(v) / float(s.materials[1]) for v in s.materials)
        opt = MMA([x], lower=0.0, upper=1.0, move=0.2)

        def closure():
            cells = expand(x, s.resolution)
            C = homogenize_small(soft + cells**3 * (stiff - soft), nu=s.nu)
            misfit = ((C - C0) * W).norm(dim=(1, 2)) ** 2 / scale0
            rho = cells.mean(dim=(1, 2))
            return (misfit + s.density_weight * (rho - rho0) ** 2).sum()

        for _ in range(s.mma_steps):
            opt.step(closure)
        self.evaluated += len(start) * s.mma_steps
        return x.detach().numpy() > 0.5

    # ------------------------------------------------------------------------- result
    def database(self, info: dict) -> Database:
        cells = expand(self.tri, self.s.resolution)
        return Database(cells, self.props, "cubic", self.s.materials, self.s.nu,
                        self.origin, self.cycle, info)  # fmt: skip


def build_database(
    settings: SamplingSettings | None = None,
    *,
    callback: Callable[[dict], None] | None = None,
    **options,
) -> Database:
    """A database of 2D cubic microstructures by the discrete–continuous sampling of §5.

    Parameters
    ----------
    settings : :class:`SamplingSettings`; or its fields by keyword (``options``).
    callback : called after each cycle with that cycle's record (also kept in
        ``database.info["history"]``): cycle, cells, kept by each step, gamut volume, growth,
        seconds.

    Returns
    -------
    Database, with ``info`` holding the settings, the history and the total time.

    Examples
    --------
    >>> db = build_database(initial=100, samples=40, continuous=2, mma_steps=3, cycles=1,
    ...                     resolution=12, sdf_resolution=8, progress=False)
    >>> db.names, db.voxels.shape[1:], set(db.provenance["origin"]) <= set(ORIGINS)
    (('density', 'E', 'nu', 'G'), (12, 12), True)
    """
    from tqdm.auto import tqdm

    s = settings if settings is not None else SamplingSettings(**options)
    if settings is not None and options:
        raise TorchFEMError("give settings or keyword options, not both")
    start = time.perf_counter()
    smp = _Sampler(s)
    history = []
    # the base materials themselves: the solid cell (and, with two materials, the soft one)
    smp.add(np.ones((1, smp.nt), bool), "random", 0)
    if not s.is_void:
        smp.add(np.zeros((1, smp.nt), bool), "random", 0)
    for _ in range(20):  # random cells until `initial` of them are valid (or 20 rounds)
        if len(smp.props) >= s.initial:
            break
        spare = 2 if s.is_void else 1  # with void, about half the random cells are invalid
        smp.add(smp.random_cells(spare * (s.initial - len(smp.props))), "random", 0)
    if len(smp.props) < 2:
        raise TorchFEMError(
            f"{len(smp.props)} of {s.initial} random cells are valid microstructures: "
            "raise initial (or the resolution)"
        )
    gamut = smp.gamut()
    volume = gamut.volume()
    history.append({"cycle": 0, "cells": len(smp.props), "volume": volume, "growth": None,
                    "seconds": time.perf_counter() - start})  # fmt: skip
    bar = tqdm(total=s.cycles, desc="gamut cycles", disable=not s.progress, leave=False)
    for c in range(1, s.cycles + 1):
        t0 = time.perf_counter()
        kept = {}
        if s.samples:
            pick = smp.systematic(smp.scores(gamut), s.samples)
            kept["resampled"] = smp.add(smp.perturb(smp.tri[pick]), "resampled", c)
            gamut = smp.gamut()
        if s.continuous:
            kept["continuous"] = smp.add(
                smp.continuous(gamut, smp.starts(smp.scores(gamut))), "continuous", c
            )
            gamut = smp.gamut()
        new_volume = gamut.volume()
        growth = (new_volume - volume) / volume if volume > 0 else math.inf
        volume = new_volume
        record = {"cycle": c, "cells": len(smp.props), **kept, "volume": volume,
                  "growth": growth, "seconds": time.perf_counter() - t0}  # fmt: skip
        history.append(record)
        bar.update(1)
        bar.set_postfix(cells=len(smp.props), volume=f"{volume:.4f}")
        if callback is not None:
            callback(record)
        if growth < s.tol:
            break
    bar.close()
    info = {
        "settings": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(s).items()},
        "history": history,
        "homogenized": smp.evaluated,
        "seconds": time.perf_counter() - start,
        "method": "Zhu et al. 2017 §5: stochastic resampling + MMA inverse homogenization",
    }
    return smp.database(info)
