"""Tuning the natural frequencies of a metallophone bar (Musialski et al. 2016, §6.1).

:class:`FrequencyProblem` says what to build (an outline, a material, target frequencies of the
first k counted modes, the parameterization); :func:`frequency_properties` gives the counted
frequencies as a differentiable function of the design parameters; :func:`run` optimizes with
the subspace projection optimizer and returns a :class:`FrequencyResult`.

Which modes count (``modes``): ``"vertical"`` keeps bending in the struck direction only — z
motion dominant and even about the bar's long axis — which is how marimba and glockenspiel
bars are tuned (torsion and lateral bending are barely excited by a central strike);
``"all"`` takes every elastic mode in order (paper Fig. 8, the fish). With ``"vertical"`` each
counted mode must also stay clearly vertical (``purity``): see :class:`FrequencyProperties`.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from torchfem.errors import TorchFEMError
from torchfem.materials import Isotropic
from torchfem.optim.subspace import SubspaceResult, minimize_properties

from .bar import ExtrudedBar, Modes
from .cage import CageBar, make_cage
from .outline import fish, read_outline, rectangle, rectangle_mesh, star, triangulate

#: Aluminium of the issue: E = 69 GPa, ν = 0.33, ρ = 2700 kg/m³.
ALUMINIUM = {"E": 69e9, "nu": 0.33, "density": 2700.0}


@dataclass
class FrequencyProblem:
    """A bar to tune.

    Attributes
    ----------
    shape : ``"bar"`` (rectangle ``length`` × ``width``), ``"fish"``, ``"star"``, or a path to
        an outline file (.csv/.txt x y rows in metres, or .svg; see ``outline_scale``).
    targets : target frequencies in Hz of the first k counted modes, increasing (a pair locked
        with ``lock`` repeats its value).
    modes : ``"vertical"`` (vertical bending only; needs a shape symmetric about y = 0) or
        ``"all"``.
    E, nu, density : material (Pa, –, kg/m³); aluminium by default.
    length, width : size of the built-in bar and of procedural outlines (m).
    thickness : initial uniform thickness (m).
    bounds : (t_min, t_max) thickness bounds of the soft clamp (m).
    n_harmonics : design parameters m (manifold harmonics of the outline) with
        ``param="thickness"``.
    param : ``"thickness"`` (the outline stays, the thickness varies: manifold harmonics) or
        ``"cage"`` (constant thickness, the outline follows a cage of ``cage_points`` control
        points; 2n − 3 parameters, fewer with ``modes="vertical"``, which keeps it symmetric).
    cage_points : n, control points of the cage.
    cage_bound : largest cage-dof displacement, a fraction of the mean cage edge.
    mesh_size : target triangle edge (m); the built-in bar uses a structured grid of this size.
    lock : pairs (i, j) of counted modes driven to one frequency (mean to the target, split to 0).
    method, subspace, tau, tol, max_evals : optimizer settings (tol: relative frequency error).
    start : initial α: ``"zero"`` or ``"random"`` (uniform in ±``start_amplitude`` metres).
    seed : random seed for ``start="random"``.
    extra_modes : spare modes computed beyond the counted ones (whole clusters, classification).
    purity : with ``modes="vertical"``, the z share of kinetic energy every counted mode must
        keep, while the other even modes below the last counted one keep at most 1 − purity
        (0.5 < purity < 1; 0 turns it off). Bending couples with the bar's first longitudinal
        mode (the top is flat, the bottom carved); where the two veer, both hybrids sit near a
        share of 0.5 and the vertical/other split flips between them. The shortfalls join the
        residuals (:class:`FrequencyProperties`) and steer the optimizer off the veering
        instead of onto it.
    """

    shape: str = "bar"
    targets: tuple = (440.0, 1760.0, 4400.0)
    modes: str = "vertical"
    E: float = ALUMINIUM["E"]
    nu: float = ALUMINIUM["nu"]
    density: float = ALUMINIUM["density"]
    length: float = 0.24
    width: float = 0.04
    thickness: float = 0.01
    bounds: tuple = (0.0015, 0.014)
    n_harmonics: int = 16
    param: str = "thickness"
    cage_points: int = 9
    cage_bound: float = 0.3
    mesh_size: float = 0.01
    outline_scale: float = 1.0
    lock: tuple = ()
    method: str = "lm"
    subspace: bool = True
    tau: float = 0.75
    tol: float = 1e-3
    max_evals: int = 200
    start: str = "zero"
    start_amplitude: float = 0.002
    seed: int | None = None
    extra_modes: int = 8
    purity: float = 0.6

    def __post_init__(self):
        t = np.asarray(self.targets, dtype=float)
        if t.ndim != 1 or len(t) == 0 or not np.isfinite(t).all() or (t <= 0).any():
            raise TorchFEMError(f"targets must be positive frequencies in Hz, got {self.targets}")
        locked = {j for _, j in self.lock}
        for i, j in self.lock:
            if not (0 <= i < len(t) and j == i + 1 < len(t)):
                raise TorchFEMError(f"lock pairs must be neighbouring mode indices, got {(i, j)}")
            if t[i] != t[j]:
                raise TorchFEMError(f"a locked pair needs equal targets, got {t[i]} and {t[j]}")
        for a in range(1, len(t)):
            if t[a] <= t[a - 1] and a not in locked:
                raise TorchFEMError(
                    f"targets must be increasing, got {t[a - 1]:g} then {t[a]:g} Hz "
                    "(repeat a value only for a pair given in lock)"
                )
        if self.modes not in ("vertical", "all"):
            raise TorchFEMError(f"modes must be 'vertical' or 'all', got {self.modes!r}")
        if self.param not in ("thickness", "cage"):
            raise TorchFEMError(f"param must be 'thickness' or 'cage', got {self.param!r}")
        if not (self.purity == 0 or 0.5 < self.purity < 1):
            raise TorchFEMError(
                f"purity must lie in (0.5, 1), or be 0 to turn it off, got {self.purity!r}"
            )
        if self.start not in ("zero", "random"):
            raise TorchFEMError(f"start must be 'zero' or 'random', got {self.start!r}")
        if self.shape not in ("bar", "fish", "star") and not Path(self.shape).exists():
            raise FileNotFoundError(f"shape file not found: {self.shape}")
        self.targets = tuple(float(v) for v in t)
        self.lock = tuple(tuple(int(v) for v in p) for p in self.lock)
        self.bounds = tuple(float(v) for v in self.bounds)

    def to_dict(self) -> dict:
        return asdict(self)


def build_bar(problem: FrequencyProblem) -> ExtrudedBar:
    """The extruded-bar model of a problem (a :class:`~designs.frequency.cage.CageBar` for
    ``param="cage"``)."""
    mat = Isotropic(problem.E, problem.nu, problem.density)
    symmetric = problem.modes == "vertical"
    h = problem.mesh_size
    if problem.shape == "bar":
        nx = 2 * max(1, round(problem.length / h / 2))
        ny = 2 * max(1, round(problem.width / h / 2))
        pts, tri = rectangle_mesh(problem.length, problem.width, nx, ny)
        poly = rectangle(problem.length, problem.width)
    else:
        if problem.shape == "fish":
            poly = fish(problem.length)
        elif problem.shape == "star":
            poly = star(problem.length / 2, 0.55 * problem.length / 2)
        else:
            poly = read_outline(problem.shape, problem.outline_scale)
        if symmetric:
            poly = _symmetrize(poly)
        pts, tri = triangulate(poly, h)
        if symmetric:
            pts, tri = _mirror_triangulation(pts, tri, poly, h)
    if problem.param == "cage":
        cage = make_cage(poly, problem.cage_points, symmetric=symmetric)
        return CageBar(
            pts,
            tri,
            mat,
            cage,
            thickness=problem.thickness,
            bound=problem.cage_bound,
            symmetric=symmetric,
        )
    return ExtrudedBar(
        pts,
        tri,
        mat,
        thickness=problem.thickness,
        bounds=problem.bounds,
        n_harmonics=problem.n_harmonics,
        symmetric=symmetric,
    )


def _symmetrize(poly):
    from shapely.affinity import scale
    from shapely.geometry import Polygon

    p = Polygon(poly)
    m = scale(p, 1, -1, origin=(0, 0))
    if p.symmetric_difference(m).area > 1e-6 * p.area:
        raise TorchFEMError(
            "modes='vertical' needs an outline symmetric about y = 0; use modes='all'"
        )
    return poly


def _mirror_triangulation(pts, tri, poly, h):
    """Re-triangulate the upper half and mirror it, so the mesh is exactly symmetric."""
    from shapely.geometry import Polygon, box

    p = Polygon(poly)
    lo, hi = np.asarray(p.bounds[:2]), np.asarray(p.bounds[2:])
    half = p.intersection(box(lo[0] - 1, 0.0, hi[0] + 1, hi[1] + 1))
    up, tu = triangulate(np.asarray(half.exterior.coords)[:-1], h)
    on_axis = np.abs(up[:, 1]) < 1e-12 * max(1.0, np.abs(up).max())
    n = len(up)
    mirror_idx = np.where(on_axis, np.arange(n), n + np.cumsum(~on_axis) - 1)
    low = up[~on_axis] * np.array([1.0, -1.0])
    points = np.concatenate([up, low])
    tl = mirror_idx[tu][:, [0, 2, 1]]
    return points, np.concatenate([tu, tl])


# ---------------------------------------------------------------------------------------------
@dataclass
class FrequencyProperties:
    """φ(α): the counted frequencies (Hz) of the bar, with locked pairs as (mean, split).

    Call it with α (m,) to get φ (k,), or (2k,) with ``purity``: then the k frequencies are
    followed by one classification shortfall per counted mode (target 0;
    :meth:`targets_and_scales` gives targets and scales of the whole vector): how far its z share
    of kinetic energy lies below ``purity``, plus how far the share of any other even mode
    between it and the previous counted one lies above 1 − ``purity``. ``last`` keeps the modes
    of the latest call.

    Why: with ``modes="vertical"`` a mode counts when its share z > 0.5. Where a bending mode
    veers with the first longitudinal mode (they couple because the bar is carved from below
    only), both hybrids sit near z = 0.5 and the vertical/other split flips between them from
    one step to the next, so φ jumps; worse, a target beyond the counted branch's turning point
    drives the optimizer onto that ridge from either side, and it stalls there. The shortfalls
    are 0 (without gradient) while the split is clear; on a hybrid their exact gradients
    (:meth:`~designs.frequency.ExtrudedBar.vertical_share_with_grad`) separate the pair. Members
    of a repeated cluster (basis-dependent shares) are not held.
    """

    bar: ExtrudedBar
    n_targets: int
    modes: str = "vertical"
    lock: tuple = ()
    extra_modes: int = 8
    purity: float = 0.0
    last: Modes | None = field(default=None, repr=False)

    def counted(self, m: Modes) -> torch.Tensor:
        """Indices of the counted modes among the computed ones."""
        if self.modes == "all":
            idx = list(range(len(m.kind)))
        else:
            idx = [i for i, k in enumerate(m.kind) if k == "vertical"]
        return torch.as_tensor(idx[: self.n_targets], dtype=torch.long)

    def __call__(self, alpha: torch.Tensor) -> torch.Tensor:
        from torchfem.linalg.eigen import cluster_means, eigenvalue_clusters

        n = self.n_targets * (3 if self.modes == "vertical" else 1) + self.extra_modes
        if not self.bar.is_valid(alpha):
            # a folded outline (cage): no physical spectrum; the optimizer rejects the step
            return torch.full((self.n_targets,), torch.nan, dtype=alpha.dtype)
        m = self.bar.modes(alpha, n, grad=False)
        self.last = m
        idx = self.counted(m)
        if len(idx) < self.n_targets:
            raise TorchFEMError(
                f"only {len(idx)} {self.modes} modes among the first {n}: raise extra_modes"
            )
        # repeated eigenvalues: only symmetric functions of a cluster are differentiable
        clusters = eigenvalue_clusters(m.eigenvalues.detach(), 1e-7)
        counted = set(idx.tolist())
        need = sorted(counted | {i for c in clusters if counted.intersection(c) for i in c})
        need_t = torch.as_tensor(need, dtype=torch.long)
        lam = (
            m.eigenvalues.detach()
            .to(alpha)
            .index_put((need_t,), self.bar.eigenvalues_with_grad(alpha, m, need))
        )
        lam = cluster_means(lam, clusters)
        f = torch.sqrt(lam[idx].clamp_min(0)) / (2 * torch.pi)
        out = list(f.unbind())
        for i, j in self.lock:
            mean, split = 0.5 * (f[i] + f[j]), f[j] - f[i]
            out[i], out[j] = mean, split
        if self._holds_purity:
            out += self._shortfalls(alpha, m, idx.tolist(), clusters)
        return torch.stack(out)

    def _shortfalls(self, alpha, m: Modes, counted: list, clusters) -> list:
        """Per counted mode c_i: max(0, purity − z) of its own share, plus max(0, z − (1 −
        purity)) of every other even mode between c_{i−1} and c_i (the modes that would take
        its place if their share crossed 0.5)."""
        skip = {i for c in clusters for i in c}  # shares of cluster members depend on the basis
        share, even = m.vertical_share, m.even
        out, prev = [], -1
        for c in counted:
            terms = []
            if share[c] < self.purity and c not in skip:
                terms.append(self.purity - self.bar.vertical_share_with_grad(alpha, m, c))
            for j in range(prev + 1, c):
                if even[j] and share[j] > 1 - self.purity and j not in skip:
                    z = self.bar.vertical_share_with_grad(alpha, m, j)
                    terms.append(z - (1 - self.purity))
            out.append(torch.stack(terms).sum() if terms else torch.zeros((), dtype=alpha.dtype))
            prev = c
        return out

    @property
    def _holds_purity(self) -> bool:
        return self.modes == "vertical" and self.purity > 0

    def targets_and_scales(self, targets) -> tuple[torch.Tensor, torch.Tensor]:
        """Targets and scales of φ: the frequencies relative to their targets (a locked pair's
        split to 0 relative to its pitch), the purity shortfalls to 0 in units of 1."""
        t = torch.as_tensor(targets, dtype=torch.float64).clone()
        s = t.clone()
        for _i, j in self.lock:
            t[j] = 0.0  # the split of a locked pair goes to zero, measured relative to its pitch
        if self._holds_purity:
            t = torch.cat([t, torch.zeros(len(t), dtype=t.dtype)])
            s = torch.cat([s, torch.ones(len(s), dtype=s.dtype)])
        return t, s


def frequency_properties(problem: FrequencyProblem, bar: ExtrudedBar | None = None):
    """The property function φ(α) of a problem (and the bar it uses)."""
    bar = build_bar(problem) if bar is None else bar
    return FrequencyProperties(
        bar, len(problem.targets), problem.modes, problem.lock, problem.extra_modes, problem.purity
    )


@dataclass(frozen=True)
class FrequencyResult:
    """A tuned bar: parameters, thickness (m, per outline vertex), the spectrum, the targets
    and how the optimizer got there."""

    problem: FrequencyProblem
    bar: ExtrudedBar
    alpha: torch.Tensor
    thickness: np.ndarray
    frequencies: np.ndarray  # all computed elastic modes, Hz
    kinds: tuple
    counted: np.ndarray  # indices of the counted modes
    achieved: np.ndarray  # counted frequencies, Hz
    targets: np.ndarray
    optimizer: SubspaceResult
    seconds: float

    @property
    def rel_errors(self) -> np.ndarray:
        return (self.achieved - self.targets) / self.targets

    def summary(self) -> dict:
        return {
            "targets_hz": self.targets.tolist(),
            "achieved_hz": self.achieved.tolist(),
            "rel_errors": self.rel_errors.tolist(),
            "max_rel_error": float(np.abs(self.rel_errors).max()),
            "converged": bool(self.optimizer.converged),
            "reason": self.optimizer.reason,
            "iterations": self.optimizer.iterations,
            "outer_iterations": self.optimizer.outer_iterations,
            "n_full_evaluations": self.optimizer.n_full,
            "n_subspace_evaluations": self.optimizer.n_sub,
            "time_s": self.seconds,
            "thickness_min_m": float(self.thickness.min()),
            "thickness_max_m": float(self.thickness.max()),
            "mass_kg": float(self.bar.volume(self.alpha)) * self.problem.density,
        }


def run(problem: FrequencyProblem, callback=None) -> FrequencyResult:
    """Tune a bar: build the model, optimize the thickness, return the result."""
    t0 = time.perf_counter()
    bar = build_bar(problem)
    props = frequency_properties(problem, bar)
    targets, scales = props.targets_and_scales(problem.targets)
    if problem.start == "random":
        g = torch.Generator().manual_seed(0 if problem.seed is None else problem.seed)
        a0 = 2 * torch.rand(bar.n_params, generator=g, dtype=torch.float64) - 1
        a0 = a0 * problem.start_amplitude
    else:
        a0 = torch.zeros(bar.n_params, dtype=torch.float64)
    opt = minimize_properties(
        props,
        a0,
        targets=targets,
        scales=scales,
        method=problem.method,
        subspace=problem.subspace,
        tau=problem.tau,
        tol=problem.tol,
        max_evals=problem.max_evals,
        recentre=bar.recentre,
        callback=callback,
    )
    alpha = opt.x
    m = bar.modes(alpha, props.n_targets * 3 + problem.extra_modes)
    idx = props.counted(m).numpy()
    freqs = m.frequencies.detach().numpy()
    achieved = freqs[idx]
    return FrequencyResult(
        problem=problem,
        bar=bar,
        alpha=alpha,
        thickness=bar.thickness(alpha).detach().numpy(),
        frequencies=freqs,
        kinds=m.kind,
        counted=idx,
        achieved=achieved,
        targets=np.asarray(problem.targets),
        optimizer=opt,
        seconds=time.perf_counter() - t0,
    )
