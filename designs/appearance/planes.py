"""Interleaved planes in 3D (paper 001 §5.3): two vertical planks, one cell thick, crossing in a
"+" and solved as ONE 3D problem.

Plank A lies in the x–z plane at the middle row ``iy = m`` of an (n, n, h) hex grid, plank B in
the y–z plane at the middle column ``ix = m`` (``m = n // 2``); they share the column of cells
``(m, m, iz)`` where they cross. The finite-element model is the hex :class:`~torchfem.Mesh` of
the union of both planks (``2 n h − h`` cells), one design variable per hex, so a shared cell is
one variable seen by both planks. The compliance is the 3D one (SIMP), bounded by ``α C_opt``
with C_opt from plain SIMP + MMA on the same mesh; the appearance energy is the sum of the 2D
energies (paper eq. 2) of each plank's density image, an (n, h) image indexed ``[i, iz]`` along
the plank. A shared cell's derivative is the sum of both planks' derivatives there, which is how
"pattern features flow from one plane to another".

The scenario is a small table: the four bottom ends of the planks are clamped and a downward load
is spread over every top node. The optimization is the block-coordinate descent of
:mod:`designs.appearance.solver` (PatchMatch per plank, then one GCMMA step under the compliance
and volume constraints) on a single resolution level.
"""

from __future__ import annotations

import io
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from torchfem import Elasticity, Grid, Isotropic, Mesh, linalg
from torchfem.errors import TorchFEMError
from torchfem.interpolation import simp
from torchfem.optim import GCMMA

from .energy import binary_appearance_energy, match_counts
from .exemplars import make_exemplar
from .matching import ExemplarIndex, occurrence_map, patchmatch, random_matches
from .solver import (
    AppearanceSettings,
    _measure_appearance,
    _surrogate,
    _value_and_grad,
    compliance_optimum,
)

__all__ = [
    "PlanesModel",
    "PlanesProblem",
    "PlanesResult",
    "planes_energy",
    "planes_png",
    "planes_svg",
    "run_planes",
]


@dataclass(frozen=True)
class PlanesProblem:
    """Two crossing vertical planks of a table (paper 001 §5.3, Fig. 9/13).

    Parameters
    ----------
    n : cells along each plank (odd, >= 5, so the planks cross at the middle cell).
    height : cells along z (>= 2).
    load : total downward force on the top nodes (force units; unit cell size).
    vmin, vmax : bounds on the volume fraction of the planks' cells.
    E0, E_min, nu, penal : material and SIMP interpolation.
    rmin : radius of the sensitivity filter of the C_opt run, in cells.
    top_solid : the top layer of cells is passive solid (the table top the load rests on).
    """

    n: int = 21
    height: int = 14
    load: float = 1.0
    vmin: float = 0.0
    vmax: float = 0.4
    E0: float = 1.0
    E_min: float = 1e-9
    nu: float = 0.3
    penal: float = 3.0
    rmin: float = 1.5
    top_solid: bool = True

    # read by solver.compliance_optimum: this scenario has no self-weight
    self_weight = 0.0

    def __post_init__(self):
        if int(self.n) != self.n or self.n < 5 or self.n % 2 == 0:
            raise TorchFEMError(
                f"n must be an odd integer >= 5 (planks cross mid-way), got {self.n}"
            )
        if int(self.height) != self.height or self.height < 2:
            raise TorchFEMError(f"height must be an integer >= 2, got {self.height}")
        if not (0 <= self.vmin <= self.vmax <= 1) or self.vmax <= 0:
            raise TorchFEMError(
                f"need 0 <= vmin <= vmax <= 1 and vmax > 0, got vmin={self.vmin}, vmax={self.vmax}"
            )
        if not (math.isfinite(self.load) and self.load > 0):
            raise TorchFEMError(f"load must be a positive force, got {self.load}")
        if not (self.E0 > 0 and 0 < self.E_min < self.E0 and -1 < self.nu < 0.5):
            raise TorchFEMError("need E0 > 0, 0 < E_min < E0 and -1 < nu < 0.5")


class _SparseSensitivity(torch.autograd.Function):
    """Identity forward; backward applies Sigmund's filter
    ``g̃_e = Σ_i H_ei x_i g_i / (max(ε, x_e) Σ_i H_ei)`` with a sparse ``H`` over mesh cells."""

    @staticmethod
    def forward(ctx, x, H, Hs, eps):
        ctx.save_for_backward(x, H, Hs)
        ctx.eps = eps
        return x.clone()

    @staticmethod
    def backward(ctx, g):
        x, H, Hs = ctx.saved_tensors
        num = torch.sparse.mm(H, (x * g)[:, None])[:, 0]
        return num / (Hs * torch.clamp(x, min=ctx.eps)), None, None, None


def _cone_matrix(centroids: torch.Tensor, r_min: float) -> torch.Tensor:
    """Sparse (n, n) cone weights ``max(0, r_min − ‖c_i − c_j‖)`` between cell centroids."""
    from scipy.spatial import cKDTree

    c = centroids.detach().cpu().numpy()
    d = cKDTree(c).sparse_distance_matrix(cKDTree(c), r_min, output_type="coo_matrix")
    i, j, v = d.row, d.col, r_min - d.data
    diag = np.arange(len(c))  # the zero self-distance is not stored
    i, j, v = (
        np.concatenate([i, diag]),
        np.concatenate([j, diag]),
        np.concatenate([v, [r_min] * len(c)]),
    )
    keep = v > 0
    idx = torch.as_tensor(np.stack([i[keep], j[keep]]), device=centroids.device)
    val = torch.as_tensor(v[keep], dtype=centroids.dtype, device=centroids.device)
    H = torch.sparse_coo_tensor(idx, val, (len(c), len(c)), check_invariants=True)
    return H.coalesce()


class PlanesModel:
    """The FE model of the crossing planks and the maps from cells to plank images.

    Attributes
    ----------
    mesh : hex Mesh of the union of both planks, ``n_cells = 2 n h − h`` cells.
    fe : :class:`torchfem.Elasticity` on ``mesh`` (supports fixed).
    image_cells : list of two (n·h,) long tensors: the mesh cell of every pixel of plank A's and
        plank B's image, (n, h) in C order ``[i, iz]``.
    shared : (h,) long, the mesh cells of the crossing column (in both images).
    cell_index : (n, n, h) long, the mesh cell of every cell of the enclosing grid, −1 outside.
    passive : (n_cells,) bool, passive solid cells (the top layer with ``top_solid``).
    design_cells : (n_design,) long, the mesh cell of every design variable.
    """

    def __init__(self, problem: PlanesProblem, *, device=None, backend="auto"):
        self.problem = problem
        n, h = problem.n, problem.height
        m = n // 2
        grid = Grid((n, n, h), device=device)
        self.device = grid.device
        ix = torch.arange(n, device=self.device)[:, None, None]
        iy = torch.arange(n, device=self.device)[None, :, None]
        inside = ((iy == m) | (ix == m)).expand(n, n, h).reshape(-1)
        cells = torch.nonzero(inside).reshape(-1)
        whole = Mesh(grid.nodes, grid.cells[cells], grid.cell_type, validate=False)
        self.mesh = whole.without_unused_nodes()
        self.cell_index = torch.full((grid.n_cells,), -1, dtype=torch.long, device=self.device)
        self.cell_index[cells] = torch.arange(len(cells), device=self.device)
        self.cell_index = self.cell_index.reshape(n, n, h)
        self.image_cells = [
            self.cell_index[:, m, :].reshape(-1),
            self.cell_index[m, :, :].reshape(-1),
        ]
        self.image_shape = (n, h)
        self.shared = self.cell_index[m, m, :].clone()
        self.n_cells = len(cells)
        centroids = self.mesh.centroids()
        self.passive = (centroids[:, 2] > h - 1) if problem.top_solid else centroids[:, 2] < 0
        self.design_cells = torch.nonzero(~self.passive).reshape(-1)
        self.n_design = len(self.design_cells)
        # slot of every cell in cat(x_design, [1]): passive cells read the trailing 1
        self.slot = torch.full((self.n_cells,), self.n_design, dtype=torch.long, device=self.device)
        self.slot[self.design_cells] = torch.arange(self.n_design, device=self.device)
        self.copies = 1  # read by solver.compliance_optimum (no symmetry here)

        self.fe = Elasticity(self.mesh, Isotropic(E=1.0, nu=problem.nu), backend=backend)
        x, y, z = self.mesh.nodes.unbind(1)
        bottom_end = (z < 1e-9) & (
            (x < 1 + 1e-9) | (x > n - 1 - 1e-9) | (y < 1 + 1e-9) | (y > n - 1 - 1e-9)
        )
        self.supports = torch.nonzero(bottom_end).reshape(-1)
        self.fe.fix(self.supports, dofs="xyz")
        top = torch.nonzero(z > h - 1e-9).reshape(-1)
        self.loaded = top
        self.external = torch.zeros(self.mesh.n_dofs, dtype=self.mesh.dtype, device=self.device)
        self.external.view(-1, 3)[top, 2] = -problem.load / len(top)
        self.fe.check_constraints()
        self._k0 = self.fe.element_stiffness()[0]  # every cell is the same unit cube (24, 24)
        self._H = _cone_matrix(centroids, problem.rmin)
        self._Hs = torch.sparse.sum(self._H, dim=1).to_dense()

    # ------------------------------------------------------------------ fields
    def full(self, xd: torch.Tensor) -> torch.Tensor:
        """Densities of every cell (n_cells,) from the design vector (n_design,)."""
        return torch.cat([xd, xd.new_ones(1)])[self.slot]

    def design(self, x_full: torch.Tensor) -> torch.Tensor:
        """The design vector (n_design,) of a full field (n_cells,)."""
        return x_full.reshape(-1)[self.design_cells].clone()

    def images(self, x: torch.Tensor) -> list[torch.Tensor]:
        """Plank A's and plank B's density images, each (n, h) indexed ``[i, iz]``, from a
        full field ``x`` (n_cells,)."""
        return [x[c].reshape(self.image_shape) for c in self.image_cells]

    def volume_field(self, x: torch.Tensor) -> torch.Tensor:
        """Densities on the enclosing (n, n, h) grid, 0 outside the planks."""
        full = torch.cat([x, x.new_zeros(1)])
        return full[self.cell_index]

    # ------------------------------------------------------------------ physics
    def compliance(self, x: torch.Tensor, filtered: bool = True) -> torch.Tensor:
        """3D compliance ``fᵀu`` (scalar), as :meth:`LevelModel.compliance`: a cached solve
        without autograd and the self-adjoint surrogate ``2 fᵀu − uᵀK(x)u`` for the gradient;
        ``filtered`` applies Sigmund's sensitivity filter to that gradient."""
        p = self.problem
        xs = _SparseSensitivity.apply(x, self._H, self._Hs, 1e-3) if filtered else x
        E = simp(xs, p.penal, E0=p.E0, E_min=p.E_min)
        u = self._displacements(E.detach())
        f = self.external
        if not (torch.is_grad_enabled() and E.requires_grad):
            return (f * u).sum()
        ue = u[self.mesh.cell_dofs]  # (n_cells, 24)
        energy = ((ue @ self._k0) * ue).sum(1)
        return 2 * (f * u).sum() - (E * energy).sum()

    def _displacements(self, E: torch.Tensor) -> torch.Tensor:
        cache = getattr(self, "_cache", None)
        if cache is not None and torch.equal(cache[0], E):
            return cache[1]
        with torch.no_grad():
            # assemble from the one cube matrix: Elasticity.solve on a general Mesh would
            # recompute every cell's matrix by quadrature on each call
            asm = self.fe.assembler
            values = asm.values(E[:, None, None] * self._k0)
            b = asm.reduce(self.external[None]).T.contiguous()
            x = linalg.solve(asm.pattern, values, b, self.fe.backend, dim=3)
            u = asm.expand(x.T.contiguous()).reshape(-1)
        self._cache = (E.clone(), u)
        return u

    def volume(self, x: torch.Tensor) -> torch.Tensor:
        """Volume fraction of the planks' cells (passive cells included), from a full field."""
        return x.mean()

    def volume_constraints(self, x: torch.Tensor) -> list[torch.Tensor]:
        p = self.problem
        V = self.volume(x)
        out = []
        if p.vmax < 1:
            out.append(V / p.vmax - 1)
        if p.vmin > 0:
            out.append(1 - V / p.vmin)
        return out

    def anchors(self) -> list[torch.Tensor]:
        """Per plank, (n, h) bool: pixels whose cell touches a support or a loaded node, or
        is passive solid."""
        keep = torch.zeros(self.mesh.n_nodes, dtype=torch.bool, device=self.device)
        keep[self.supports] = True
        keep[self.loaded] = True
        cell_keep = keep[self.mesh.cells].any(1) | self.passive
        return [cell_keep[c].reshape(self.image_shape) for c in self.image_cells]


def planes_energy(model: PlanesModel, x: torch.Tensor, counts, r: float, eps: float):
    """Σ over planks of the (regularized) energy of each plank's image of the full field ``x``
    (n_cells,), from per-plank match counts ``[(n1, n_terms), ...]`` (:func:`match_counts`);
    differentiable in ``x``."""
    return sum(
        binary_appearance_energy(img, n1, nt, r=r, eps=eps)
        for img, (n1, nt) in zip(model.images(x), counts, strict=True)
    )


@dataclass(frozen=True)
class PlanesResult:
    """What :func:`run_planes` returns (CPU tensors).

    ``density``/``density_c_opt`` are (n_cells,) per mesh cell (:class:`PlanesModel` order);
    ``images``/``images_c_opt`` the two planks' (n, h) images; ``anchors`` their (n, h) cells at
    supports, loads or passive solid; ``field3d`` the result on the enclosing (n, n, h) grid (0
    outside the planks). ``appearance_energy`` is the sum over both planks of eq. (2) against
    exact (or PatchMatch) nearest neighbourhoods, ``appearance_energy_c_opt`` the same for the
    C_opt shape. ``history`` holds per-iteration ``appearance``, ``compliance``,
    ``compliance_ratio`` (C / C_max), ``volume``, ``grad_ratio``; ``timings`` seconds.
    """

    problem: PlanesProblem
    settings: AppearanceSettings
    density: torch.Tensor
    density_c_opt: torch.Tensor
    images: list
    images_c_opt: list
    anchors: list
    field3d: torch.Tensor
    compliance: float
    c_opt: float
    c_max: float
    appearance_energy: float
    appearance_energy_c_opt: float
    volume_fraction: float
    iterations: int
    history: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)

    @property
    def compliance_ratio(self) -> float:
        return self.compliance / self.c_opt


def run_planes(
    problem: PlanesProblem,
    exemplar="cells",
    settings: AppearanceSettings | None = None,
    *,
    device=None,
    progress=None,
) -> PlanesResult:
    """Optimize both crossing planks jointly: min Σ_planks A(image) s.t. the 3D compliance
    ``C <= α C_opt`` and the volume bounds, on one resolution level.

    Parameters
    ----------
    problem : the table scenario.
    exemplar : one exemplar for both planks (a name, image path or array, see
        :func:`make_exemplar`) or a pair, one per plank.
    settings : method parameters; ``levels`` must be 1 and ``iterations[0]`` /
        ``copt_iterations[0]`` are the caps of the appearance and C_opt runs.
    device : torch device.
    progress : optional callable ``progress(dict)`` after every iteration.
    """
    settings = settings or AppearanceSettings(levels=1, iterations=(40,), copt_iterations=(100,))
    if settings.levels != 1:
        raise TorchFEMError(
            f"interleaved planes run on one resolution level, got levels={settings.levels}"
        )
    if settings.weighted_sum is not None:
        raise TorchFEMError(
            "interleaved planes support the constrained form only (weighted_sum=None)"
        )
    t_start = time.perf_counter()
    s = settings
    model = PlanesModel(problem, device=device, backend=s.backend)
    dev = model.device
    specs = list(exemplar) if isinstance(exemplar, list | tuple) else [exemplar, exemplar]
    if len(specs) != 2:
        raise TorchFEMError(f"give one exemplar or one per plank (2), got {len(specs)}")
    indices = [
        ExemplarIndex(make_exemplar(e, seed=s.seed).to(device=dev, dtype=torch.float64), s.delta)
        for e in specs
    ]
    gen = torch.Generator(device=dev).manual_seed(int(s.seed))

    # ---- C_opt: plain SIMP + MMA on the same 3D mesh (sensitivity filter on)
    t0 = time.perf_counter()
    x0 = model.full(
        torch.full((model.n_design,), min(problem.vmax, 1.0), dtype=torch.float64, device=dev)
    )
    x_opt, c_opt, copt_its = compliance_optimum(
        model, x0, s.copt_iterations[0], s.copt_tol, s.move_copt
    )
    c_opt_s = time.perf_counter() - t0
    c_max = s.alpha * c_opt

    # ---- block-coordinate descent: PatchMatch per plank, one GCMMA step
    clock = {"fem_s": 0.0, "matching_s": 0.0, "appearance_s": 0.0}
    hist = {k: [] for k in ("appearance", "compliance", "compliance_ratio", "volume", "grad_ratio")}
    n_cells_img = model.image_shape[0] * model.image_shape[1]
    matches = [random_matches(n_cells_img, ix, gen) for ix in indices]
    occurrence = [None, None]
    xd = model.design(x0).requires_grad_(True)
    opt = GCMMA([xd], lower=0.0, upper=1.0, move=s.move, max_inner=s.max_inner)
    state = {}

    def energy(x):
        """The GCMMA objective: both planks' energy per term."""
        return planes_energy(model, model.full(x), state["counts"], s.r, s.eps) / state["total"]

    def closure():
        t = time.perf_counter()
        A, gA = _value_and_grad(energy, xd)
        clock["appearance_s"] += time.perf_counter() - t
        t = time.perf_counter()
        filtered = s.filter == "sensitivity"
        C, gC = _value_and_grad(lambda x: model.compliance(model.full(x), filtered=filtered), xd)
        clock["fem_s"] += time.perf_counter() - t
        if gA is not None:
            state.update(A=A, gA=gA, C=C)
        scale = c_max * (1 - s.margin)
        g_c = _surrogate(C / scale - 1, None if gC is None else gC / scale, xd)
        return _surrogate(A, gA, xd), [g_c, *model.volume_constraints(model.full(xd))]

    def objective():
        """The energy alone, no gradient: GCMMA checks candidates against it before paying
        the FE solve of the constraint (as in the 2D solver)."""
        t = time.perf_counter()
        with torch.no_grad():
            A = energy(xd)
        clock["appearance_s"] += time.perf_counter() - t
        return A

    it = 0
    cap, extra = s.iterations[0], s.feasibility_iterations
    while True:
        t = time.perf_counter()
        counts = []
        for k, img in enumerate(model.images(model.full(xd.detach()))):
            first = it == 0
            matches[k], _ = patchmatch(
                img, indices[k], matches[k], occurrence[k], r=s.r, lambda_occ=s.lambda_occ,
                passes=s.first_match_passes if first else s.match_passes,
                jumps=(8, 4, 2, 1) if first else (1,), generator=gen,
            )  # fmt: skip
            occurrence[k] = occurrence_map(indices[k], matches[k])
            n1, nt = match_counts(
                indices[k].gather_patches, indices[k].rows(matches[k]), model.image_shape, s.delta
            )
            counts.append((n1.to(torch.float64), nt.to(torch.float64)))
        state["counts"] = counts
        state["total"] = float(sum(nt.sum() for _, nt in counts))
        clock["matching_s"] += time.perf_counter() - t
        opt.step(closure, objective=objective)
        it += 1
        A_val = float(state["A"]) * state["total"]
        ratio = float(torch.linalg.vector_norm(state["gA"])) * state["total"] / max(A_val, 1e-300)
        C = float(state["C"])
        hist["appearance"].append(A_val)
        hist["compliance"].append(C)
        hist["compliance_ratio"].append(C / c_max)
        hist["volume"].append(float(model.volume(model.full(xd.detach()))))
        hist["grad_ratio"].append(ratio)
        if progress is not None:
            progress({"iteration": it, "appearance": A_val, "compliance_ratio": C / c_max,
                      "volume": hist["volume"][-1]})  # fmt: skip
        if ratio < s.tol:
            break
        if it >= cap:
            with torch.no_grad():
                xf = model.full(xd)
                C_now = float(model.compliance(xf, filtered=False))
                V = max([float(g) for g in model.volume_constraints(xf)], default=0.0)
            if (C_now <= c_max * (1 + 1e-3) and V <= 1e-3) or it >= cap + extra:
                break

    # ---- final measurements
    t = time.perf_counter()
    x_final = model.full(xd.detach())
    with torch.no_grad():
        C_final = float(model.compliance(x_final, filtered=False))

        def measure(x, ms):
            return sum(
                _measure_appearance(img, indices[k], ms[k], s, gen, passes=4)[0]
                for k, img in enumerate(model.images(x))
            )

        A_final = measure(x_final, matches)
        A_copt = measure(x_opt, [random_matches(n_cells_img, ix, gen) for ix in indices])
    timings = dict(clock, c_opt_s=c_opt_s, measure_s=time.perf_counter() - t)
    timings["total_s"] = time.perf_counter() - t_start
    hist["c_opt_iterations"] = copt_its
    return PlanesResult(
        problem=problem,
        settings=s,
        density=x_final.cpu(),
        density_c_opt=x_opt.cpu(),
        images=[i.cpu() for i in model.images(x_final)],
        images_c_opt=[i.cpu() for i in model.images(x_opt)],
        anchors=[a.cpu() for a in model.anchors()],
        field3d=model.volume_field(x_final).cpu(),
        compliance=C_final,
        c_opt=c_opt,
        c_max=c_max,
        appearance_energy=A_final,
        appearance_energy_c_opt=A_copt,
        volume_fraction=float(x_final.mean()),
        iterations=it,
        history=hist,
        timings=timings,
    )


def planes_png(res: PlanesResult, path=None, *, dpi: int = 120) -> bytes:
    """A PNG: both planks' C_opt images, both planks' results (plank A | plank B, the shared
    column marked), and a 3D voxel view of the result (cells with density > 0.5)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from ..result import write_atomic

    n, h = res.images[0].shape
    m = n // 2
    fig = Figure(figsize=(12, 2.6), layout="constrained")
    gs = fig.add_gridspec(1, 5, width_ratios=[n / h] * 4 + [1.2 * n / h])
    panels = [
        (res.images_c_opt[0], f"C_opt, plank A\nΣA = {res.appearance_energy_c_opt:.4g}"),
        (res.images_c_opt[1], "C_opt, plank B"),
        (
            res.images[0],
            f"α = {res.settings.alpha:g}, plank A\nC/C_opt = {res.compliance_ratio:.3f}",
        ),
        (res.images[1], f"plank B\nΣA = {res.appearance_energy:.4g}"),
    ]
    for k, (img, title) in enumerate(panels):
        ax = fig.add_subplot(gs[0, k])
        ax.imshow(
            img.numpy().T, origin="lower", cmap="Greys", vmin=0, vmax=1, interpolation="nearest"
        )
        ax.axvline(m - 0.5, color="tab:red", lw=0.6)
        ax.axvline(m + 0.5, color="tab:red", lw=0.6)
        ax.set_title(title, fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    ax = fig.add_subplot(gs[0, 4], projection="3d")
    solid = res.field3d.numpy() > 0.5
    ax.voxels(solid, facecolors="0.55", edgecolor="0.25", linewidth=0.2)
    ax.set_box_aspect((n, n, h), zoom=1.6)
    ax.view_init(elev=22, azim=-55)
    ax.set_axis_off()
    ax.set_title("3D (ρ > 0.5)", fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    data = buf.getvalue()
    if path is not None:
        write_atomic(Path(path), data)
    return data


def planes_svg(res: PlanesResult, out, *, cell_size_mm: float = 1.0) -> list[dict]:
    """Laser-cut outlines of both planks (paper §6.1 via :func:`fabrication.cut_paths`):
    ``plank_a.svg`` and ``plank_b.svg`` in directory ``out``. Returns the writers' reports."""
    from fabrication import cut_paths, export

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    reports = []
    for name, img, anchors in zip(("plank_a", "plank_b"), res.images, res.anchors, strict=True):
        cut = cut_paths(img.numpy(), anchors.numpy(), cell_size_mm=cell_size_mm)
        reports.append(export(cut, out / f"{name}.svg"))
    return reports
