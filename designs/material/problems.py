"""The paper's experiments as ready-made problems: the bar of §4 Fig. 1–2 and a sculpture-like
figure with a discrete three-material ground truth (the paper's Fig. 3 uses a scanned sculpture;
ours is procedural, of the same size)."""

from __future__ import annotations

import numpy as np
import torch
from scipy import ndimage

from torchfem import Grid, Mesh
from torchfem.errors import TorchFEMError

from .problem import LoadCase, Problem

BAR_LENGTH = 0.5  # m (50 cm)
BAR_WIDTH = 0.05  # m (5 cm)
BAR_FORCE = 10.0  # N in total on the free end, downwards (−z); the paper gives no magnitude


def bar_ground_truth(grid: Grid) -> torch.Tensor:
    """Piecewise-linear E (Pa) along the bar: 6e7 at the fixed end, 2e7 in the middle, 0.5e7 at
    the free end, sampled at the cell centroids."""
    x = grid.centroids()[:, 0].cpu().numpy()
    L = grid.size[0]
    E = np.interp(x, [0.0, L / 2, L], [6e7, 2e7, 0.5e7])
    return torch.as_tensor(E, dtype=grid.dtype, device=grid.device)


def bar_problem(
    extra_sets: int = 0,
    *,
    regularization: str = "l0",
    mu: float = Problem.mu,
    r_p: float = Problem.r_p,
    weights: str = Problem.weights,
    shape: tuple[int, int, int] = (32, 4, 4),
    targets: str = "model",
    noise: float = 0.0,
    seed: int = 0,
) -> Problem:
    """The bar of the paper's §4: 5 cm × 5 cm × 50 cm, 4 × 4 × 32 hexes (825 vertices, 512 cells),
    clamped at x = 0, a 10 N downward force spread over the 25 vertices of the free end.

    ``shape`` gives other cell counts (x, y, z) for the same bar (tests use (16, 2, 2)).
    ``targets``: ``"model"`` solves this mesh with the ground truth, ``"fine"`` a mesh with every
    hexahedron split 2 × 2 × 2 (:meth:`Problem.with_fine_targets`: data the fitting model did not
    make); ``noise`` adds Gaussian noise of that relative level (0.01: σ = 1 % of the largest
    displacement) drawn with ``seed``, and sets the problem's noise level.

    Observed vertices: the loaded ones (Fig. 1); ``extra_sets`` adds zero-force vertex sets with
    known displacement (Fig. 2): 1 → the cross-section at mid-length, 2 → also the one at a
    quarter of the length. Targets come from our forward solve with the ground truth.
    Bounds 1e5 ≤ E ≤ 1e8 Pa (the paper's 0 ≤ E/1e7 ≤ 10, with a positive floor so K stays
    definite). The start is E = 1e7 Pa (1 in the paper's scaled variable): the elements near the
    free end hardly influence the data and stay near their start, so a start at the best uniform
    fit (3.4e7 Pa, above the true 0.5e7 Pa there) would dominate ε_E (250-430 % instead of 69 %).
    """
    if extra_sets not in (0, 1, 2):
        raise TorchFEMError(f"extra_sets must be 0, 1 or 2, got {extra_sets}")
    if targets not in ("model", "fine"):
        raise TorchFEMError(f"targets = {targets!r}: choose 'model' or 'fine'")
    nx, ny, nz = (int(v) for v in shape)
    if nx % 4 or min(nx, ny, nz) < 1:
        raise TorchFEMError(f"shape = {shape}: x cells a positive multiple of 4, y and z >= 1")
    cell = (BAR_LENGTH / nx, BAR_WIDTH / ny, BAR_WIDTH / nz)
    grid = Grid((nx, ny, nz), cell_size=cell)
    L = grid.size[0]

    def section(x):
        return grid.select_nodes(lambda p: (p[:, 0] - x).abs() < 1e-9)

    end = section(L)
    observed = [end] + [section(x) for x in (L / 2, L / 4)[:extra_sets]]
    force = torch.zeros(len(end), 3, dtype=grid.dtype)
    force[:, 2] = -BAR_FORCE / len(end)
    case = LoadCase(end, force, torch.cat(observed))
    problem = Problem(
        mesh=grid,
        fixed=section(0.0),
        load_cases=(case,),
        nu=0.3,
        E_min=1e5,
        E_max=1e8,
        E_ref=1e7,
        E_init=1e7,
        regularization=regularization,
        mu=mu,
        r_p=r_p,
        weights=weights,
        grid=grid,
        grid_cells=torch.arange(grid.n_cells),
        name=f"bar (+{extra_sets} extra sets)",
        length_unit="m",
    )
    if targets == "fine":
        problem = problem.with_fine_targets(2, E_true=bar_ground_truth(grid))
    else:
        problem = problem.with_synthetic_targets(bar_ground_truth(grid))
    return problem.with_noise(noise, seed) if noise > 0 else problem


FIGURE_MODULI = (3e7, 1e7, 5e7)  # Pa, top to bottom (the paper's Fig. 3)
# below 18 cells some heights voxelize into separate pieces (8, 10, 12–14, 16, 17); from 18 to
# 120 every height gives one face-connected figure
MIN_FIGURE_HEIGHT = 18
# 160 cells: about 95k hexahedra and 300k unknowns, already hours of ADMM on one machine
MAX_FIGURE_HEIGHT = 160


def figure_mask(height: int) -> np.ndarray:
    """A standing figure voxelized on a grid (nx, ny, nz) = (height/2, height/4, height), z up:
    two legs, a torso, two arms, a neck and a head. Returns a bool cell mask."""
    nz = int(height)
    nx, ny = nz // 2, max(nz // 4, 4)
    c = [(np.arange(k) + 0.5) / nz for k in (nx, ny, nz)]  # unit: figure height
    x, y, z = np.meshgrid(*c, indexing="ij")
    cx, cy = nx / (2 * nz), ny / (2 * nz)
    dx, dy = x - cx, y - cy
    legs = (z < 0.45) & (np.abs(np.abs(dx) - 0.06) < 0.045) & (np.abs(dy) < 0.05)
    torso = (z >= 0.42) & (z < 0.78) & ((dx / 0.13) ** 2 + (dy / 0.07) ** 2 < 1)
    arms = (z >= 0.45) & (z < 0.76) & (np.abs(np.abs(dx) - 0.15) < 0.035) & (np.abs(dy) < 0.035)
    neck = (z >= 0.76) & (z < 0.84) & (dx**2 + dy**2 < 0.035**2)
    head = dx**2 + (dy / 0.9) ** 2 + ((z - 0.905) / 1.1) ** 2 < 0.085**2
    return legs | torso | arms | neck | head


def figure_problem(
    height: int = 80,
    *,
    regularization: str = "l0",
    mu: float = Problem.mu,
    r_p: float = Problem.r_p,
    extra_sets: int = 0,
    weights: str = Problem.weights,
) -> Problem:
    """A sculpture-like figure of ``height`` cells (1 cm each; 80 → about 12k hexes) with three
    materials by height: 3e7 Pa (head and shoulders), 1e7 Pa (trunk), 5e7 Pa (legs). Clamped at
    the feet; a 5 N push backwards (+y) on the forehead's front vertices, which are observed;
    ``extra_sets`` adds 1 → the front vertices at chest height, 2 → and at knee height."""
    if extra_sets not in (0, 1, 2):
        raise TorchFEMError(f"extra_sets must be 0, 1 or 2, got {extra_sets}")
    if not 0 < height <= MAX_FIGURE_HEIGHT:
        raise TorchFEMError(
            f"figure height must be {MIN_FIGURE_HEIGHT}..{MAX_FIGURE_HEIGHT} cells, got {height}"
        )
    mask = figure_mask(height)
    _, pieces = ndimage.label(mask)  # face-connected parts of the voxelized figure
    if pieces != 1:
        raise TorchFEMError(
            f"figure_problem(height={height}): at this resolution the figure is "
            f"{'empty' if pieces == 0 else f'{pieces} separate pieces'} (arms and neck thinner "
            f"than a cell); use a height of at least {MIN_FIGURE_HEIGHT} cells"
        )
    grid = Grid(mask.shape, cell_size=0.01)
    keep = torch.as_tensor(np.flatnonzero(mask.reshape(-1)))
    cells = grid.cells[keep]
    used, inverse = torch.unique(cells, return_inverse=True)
    mesh = Mesh(grid.nodes[used], inverse, "hexahedron")
    z = mesh.centroids()[:, 2] / grid.size[2]
    E_true = torch.where(
        z > 2 / 3,
        torch.tensor(FIGURE_MODULI[0]),
        torch.where(z > 0.4, torch.tensor(FIGURE_MODULI[1]), torch.tensor(FIGURE_MODULI[2])),
    ).to(mesh.dtype)
    p = mesh.nodes
    H = grid.size[2]
    fixed = mesh.select_nodes(lambda q: q[:, 2] < 1e-9)

    def front(z_lo, z_hi):
        """Vertices on the front (smallest y) surface within a height band."""
        band = torch.nonzero((p[:, 2] >= z_lo * H) & (p[:, 2] <= z_hi * H)).reshape(-1)
        if len(band) == 0:
            raise TorchFEMError("figure too small for its vertex sets")
        y_min = p[band, 1].min()
        return band[p[band, 1] <= y_min + 1e-9]

    forehead = front(0.88, 0.95)
    force = torch.zeros(len(forehead), 3, dtype=mesh.dtype)
    force[:, 1] = 5.0 / len(forehead)
    observed = [forehead] + [front(a, b) for a, b in ((0.6, 0.66), (0.22, 0.28))[:extra_sets]]
    case = LoadCase(forehead, force, torch.cat(observed))
    problem = Problem(
        mesh=mesh,
        fixed=fixed,
        load_cases=(case,),
        nu=0.3,
        E_min=1e5,
        E_max=1e8,
        E_ref=1e7,
        regularization=regularization,
        mu=mu,
        r_p=r_p,
        weights=weights,
        grid=grid,
        grid_cells=keep,
        name=f"figure {height} ({mesh.n_cells} hexes, +{extra_sets} extra sets)",
        length_unit="m",
    )
    return problem.with_synthetic_targets(E_true)


BUILTINS = ("bar", "figure")


def builtin(name: str, *, extra_sets: int | None = None, height: int | None = None) -> Problem:
    """A built-in problem by name: ``"bar"`` (:func:`bar_problem`) or ``"figure"``
    (:func:`figure_problem`, ``height`` cells high, default 80); ``extra_sets`` observed vertex
    sets without force (0, 1 or 2)."""
    extra = 0 if extra_sets is None else extra_sets
    if name == "bar":
        if height is not None:
            raise TorchFEMError("height applies to the figure problem, not to the bar")
        return bar_problem(extra)
    if name == "figure":
        return figure_problem(80 if height is None else height, extra_sets=extra)
    raise TorchFEMError(f"unknown problem {name!r}; built-in problems: {', '.join(BUILTINS)}")
