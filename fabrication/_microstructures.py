"""Mapping design cells to voxel microstructure tiles (Zhu et al. 2017, §7) and assembling them.

A :class:`TileLibrary` holds voxel tiles, each with an id and a property vector. :func:`map_cells`
picks for every cell the candidates near its target in property space, then reduces the number of
mismatched boundary voxels between neighbouring cells greedily. :func:`assemble_voxels` builds the
full-resolution model and :func:`voxel_surface` extracts its surface slab by slab.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from torchfem.errors import TorchFEMError


@dataclass(frozen=True)
class TileLibrary:
    """Voxel tiles with property vectors.

    Attributes
    ----------
    tiles : (n_tiles, r, r[, r]) bool, indexed like the grid (``[ix, iy(, iz)]``).
    properties : (n_tiles, n_properties) float64, e.g. volume fraction or homogenized moduli.
    ids : n_tiles names.
    property_names : names of the property columns.
    """

    tiles: np.ndarray = field(repr=False)
    properties: np.ndarray
    ids: tuple[str, ...]
    property_names: tuple[str, ...] = ("volume_fraction",)

    def __post_init__(self):
        tiles = np.asarray(self.tiles, dtype=bool)
        props = np.asarray(self.properties, dtype=np.float64)
        if props.ndim == 1:
            props = props[:, None]
        if tiles.ndim not in (3, 4) or len(set(tiles.shape[1:])) != 1:
            raise TorchFEMError(
                f"tiles must be (n_tiles, r, r[, r]) with equal sides, got {tiles.shape}"
            )
        if props.shape[0] != tiles.shape[0] or len(self.ids) != tiles.shape[0]:
            raise TorchFEMError(
                f"{tiles.shape[0]} tiles need as many property rows and ids, got "
                f"{props.shape[0]} and {len(self.ids)}"
            )
        if props.shape[1] != len(self.property_names):
            raise TorchFEMError(
                f"properties have {props.shape[1]} columns, names {self.property_names}"
            )
        object.__setattr__(self, "tiles", tiles)
        object.__setattr__(self, "properties", props)
        object.__setattr__(self, "ids", tuple(self.ids))

    @property
    def dim(self) -> int:
        return self.tiles.ndim - 1

    @property
    def resolution(self) -> int:
        return self.tiles.shape[1]

    def __len__(self) -> int:
        return self.tiles.shape[0]

    def with_half_translations(self) -> TileLibrary:
        """The library plus every tile shifted by half its size along all axes (same properties:
        the periodic tiling is only translated; Zhu et al. 2017, §7)."""
        r = self.resolution
        shifted = np.roll(
            self.tiles, shift=(r // 2,) * self.dim, axis=tuple(range(1, self.dim + 1))
        )
        return TileLibrary(
            np.concatenate([self.tiles, shifted]),
            np.concatenate([self.properties, self.properties]),
            self.ids + tuple(f"{i}+half" for i in self.ids),
            self.property_names,
        )


def _bands(r: int, dim: int):
    c = np.arange(r) + 0.5 - r / 2.0  # voxel centre, relative to the tile centre
    grids = np.meshgrid(*([c] * dim), indexing="ij")
    return [np.abs(g) for g in grids]


def cross_tile(r: int, width: float, dim: int = 3) -> np.ndarray:
    """Bars of ``width`` voxels along every axis through the tile centre (a plus in 2D)."""
    d = _bands(r, dim)
    inside = [di < width / 2 for di in d]
    out = np.zeros((r,) * dim, dtype=bool)
    for a in range(dim):
        out |= np.logical_and.reduce([inside[b] for b in range(dim) if b != a])
    return out


def box_frame_tile(r: int, width: float, dim: int = 3) -> np.ndarray:
    """Bars of ``width`` voxels along the tile's edges (half a bar in each tile, so tiled
    neighbours complete it)."""
    d = _bands(r, dim)
    edge = [di > r / 2 - width / 2 for di in d]
    count = np.sum(edge, axis=0)
    return count >= dim - 1


def hollow_cube_tile(r: int, width: float, dim: int = 3) -> np.ndarray:
    """Walls of ``width`` voxels on the tile faces (half in each tile): closed cells."""
    d = _bands(r, dim)
    return np.logical_or.reduce([di > r / 2 - width / 2 for di in d])


FAMILIES = {"cross": cross_tile, "box_frame": box_frame_tile, "hollow_cube": hollow_cube_tile}


def builtin_library(
    dim: int = 3,
    resolution: int = 16,
    families=("cross", "box_frame", "hollow_cube"),
    widths=None,
    half_translations: bool = True,
) -> TileLibrary:
    """Parametric tiles (cross, box frame, hollow cube) over a range of bar widths.

    Parameters
    ----------
    dim : 2 or 3.
    resolution : voxels per tile side ``r``.
    families : names from :data:`FAMILIES`.
    widths : bar widths in voxels (default: 1, 2, ... up to ``r - 3``).
    half_translations : add the half-shifted variant of every tile.

    Returns
    -------
    TileLibrary with the property ``volume_fraction``.
    """
    if dim not in (2, 3):
        raise TorchFEMError(f"dim must be 2 or 3, got {dim}")
    r = int(resolution)
    if r < 4:
        raise TorchFEMError(f"resolution must be >= 4 voxels, got {resolution}")
    widths = list(range(1, r - 2)) if widths is None else list(widths)
    tiles, ids = [], []
    for fam in families:
        if fam not in FAMILIES:
            raise TorchFEMError(f"unknown tile family {fam!r}; known: {sorted(FAMILIES)}")
        for w in widths:
            tiles.append(FAMILIES[fam](r, float(w), dim))
            ids.append(f"{fam}:w{w:g}")
    tiles = np.stack(tiles)
    vf = tiles.reshape(len(tiles), -1).mean(axis=1)
    lib = TileLibrary(tiles, vf[:, None], tuple(ids))
    return lib.with_half_translations() if half_translations else lib


@dataclass(frozen=True)
class CellMap:
    """Tiles chosen per cell.

    Attributes
    ----------
    tile_index : grid_shape int64, index into the library per cell.
    mismatch_initial, mismatch_final : mismatched voxel pairs across all cell interfaces before
        and after the greedy pass.
    sweeps : red-black sweeps of the greedy pass.
    property_error : (max over cells) distance between target and chosen tile properties.
    """

    tile_index: np.ndarray
    mismatch_initial: int
    mismatch_final: int
    sweeps: int
    property_error: float


def _face_tables(tiles: np.ndarray) -> list[np.ndarray]:
    """M[a][s, t]: mismatched voxels when tile t follows tile s along axis a."""
    n, dim = tiles.shape[0], tiles.ndim - 1
    out = []
    for a in range(dim):
        hi = np.take(tiles, -1, axis=a + 1).reshape(n, -1).astype(np.float32)
        lo = np.take(tiles, 0, axis=a + 1).reshape(n, -1).astype(np.float32)
        m = hi.sum(1)[:, None] + lo.sum(1)[None, :] - 2.0 * (hi @ lo.T)
        out.append(np.rint(m).astype(np.int32))  # at most r^(dim-1) per face
    return out


def interface_mismatch(tile_index, tables) -> int:
    """Mismatched voxel pairs over all interfaces of a tile assignment."""
    total = 0
    for a, m in enumerate(tables):
        lo = np.take(tile_index, np.arange(tile_index.shape[a] - 1), axis=a)
        hi = np.take(tile_index, np.arange(1, tile_index.shape[a]), axis=a)
        total += int(m[lo, hi].sum(dtype=np.int64))
    return total


def map_cells(
    field,
    library: TileLibrary,
    *,
    tolerance: float = 0.02,
    init: str = "random",
    seed=0,
    max_sweeps: int = 200,
) -> CellMap:
    """Tiles for every cell: near the cell's target properties, matching across interfaces.

    Candidates of a cell are the tiles within ``tolerance`` of its nearest tile in property
    space. Following Zhu et al. (2017, §7) the cells start from a random candidate
    (``init="nearest"``: the nearest tile) and a greedy pass swaps candidates to lower the number
    of mismatched boundary voxels. Unlike the paper's one-cell-at-a-time priority list, each
    sweep moves all cells of one colour of a red-black colouring at once to their best
    candidate: cells of one colour share no interface, so every move lowers the total exactly and
    the pass is vectorized.

    Parameters
    ----------
    field : grid_shape (one property) or grid_shape + (n_properties,) target properties.
    library : the tiles; ``library.dim`` must match the grid.
    tolerance : candidate radius in property space, beyond the nearest distance.
    init : ``"random"`` or ``"nearest"``.
    seed : random seed of the initial choice.
    max_sweeps : bound on the greedy sweeps.

    Returns
    -------
    CellMap
    """
    field = np.asarray(field, dtype=np.float64)
    n_props = library.properties.shape[1]
    if n_props == 1 and field.ndim == library.dim:
        field = field[..., None]
    if field.ndim != library.dim + 1 or field.shape[-1] != n_props:
        raise TorchFEMError(
            f"field must be grid_shape ({library.dim}D) with {n_props} properties per cell, "
            f"got shape {field.shape}"
        )
    if init not in ("random", "nearest"):
        raise TorchFEMError(f"init must be 'random' or 'nearest', got {init!r}")
    grid_shape = field.shape[:-1]
    targets = field.reshape(-1, n_props)
    props = library.properties
    dist = np.sqrt(((targets[:, None, :] - props[None, :, :]) ** 2).sum(-1)).astype(np.float32)
    nearest = dist.argmin(axis=1)
    dmin = dist[np.arange(len(dist)), nearest]
    cand = dist <= dmin[:, None] + tolerance
    if init == "nearest":
        idx = nearest.copy()
    else:
        rng = np.random.default_rng(seed)
        score = rng.random(cand.shape) + cand  # random among candidates
        idx = score.argmax(axis=1)
    idx = idx.reshape(grid_shape)
    cand = cand.reshape(*grid_shape, len(library))
    tables = _face_tables(library.tiles)
    before = interface_mismatch(idx, tables)
    colour = np.indices(grid_shape).sum(axis=0) % 2
    sweeps = 0
    for sweeps in range(1, max_sweeps + 1):  # noqa: B007  (reported)
        changed = 0
        for c in (0, 1):
            cost = _candidate_costs(idx, tables)  # grid_shape + (n_tiles,)
            cost = np.where(cand, cost, np.iinfo(np.int32).max)
            best = cost.argmin(axis=-1)
            cur = np.take_along_axis(cost, idx[..., None], axis=-1)[..., 0]
            new = np.take_along_axis(cost, best[..., None], axis=-1)[..., 0]
            move = (colour == c) & (new < cur)
            idx = np.where(move, best, idx)
            changed += int(move.sum())
        if changed == 0:
            break
    after = interface_mismatch(idx, tables)
    chosen = props[idx.ravel()]
    err = float(np.sqrt(((chosen - targets) ** 2).sum(-1)).max())
    return CellMap(idx, before, after, sweeps, err)


def _candidate_costs(idx, tables) -> np.ndarray:
    """Mismatch of every tile k at every cell against its current neighbours."""
    n_tiles = tables[0].shape[0]
    cost = np.zeros((*idx.shape, n_tiles), dtype=np.int32)
    for a, m in enumerate(tables):
        n = idx.shape[a]
        if n < 2:
            continue
        lo = [slice(None)] * idx.ndim
        hi = [slice(None)] * idx.ndim
        lo[a], hi[a] = slice(0, n - 1), slice(1, n)
        lo, hi = tuple(lo), tuple(hi)
        # cell in the lower position, tile k, followed by its +a neighbour's tile
        cost[lo] += m[:, idx[hi]].transpose(*range(1, idx.ndim + 1), 0)
        # cell in the upper position, preceded by its -a neighbour's tile
        cost[hi] += m[idx[lo], :]
    return cost


def assemble_voxels(tile_index, library: TileLibrary) -> np.ndarray:
    """The full-resolution voxel model, bool, shape ``grid_shape * r``.

    Only bool arrays are formed (one byte per voxel), never float copies.
    """
    tile_index = np.asarray(tile_index)
    dim, r = library.dim, library.resolution
    if tile_index.ndim != dim:
        raise TorchFEMError(f"tile_index must be {dim}D, got shape {tile_index.shape}")
    blocks = library.tiles[tile_index]  # grid_shape + (r,)*dim
    order = [ax for a in range(dim) for ax in (a, dim + a)]
    return blocks.transpose(order).reshape(tuple(n * r for n in tile_index.shape))


def voxel_surface(voxels, voxel_size_mm=1.0, origin_mm=None, chunk: int = 64):
    """Closed surface of a (large) 3D bool voxel model, extracted in slabs along x.

    Each slab is converted to float32 on its own, so memory stays at one slab of floats; slabs
    share a plane of samples and their vertices there coincide exactly (they are computed in
    index space), so merging them gives one watertight mesh.

    Parameters
    ----------
    voxels : (X, Y, Z) bool, solid voxels.
    voxel_size_mm : scalar or (3,) voxel edge lengths.
    origin_mm : (3,) position of the voxel grid's first corner.
    chunk : voxels per slab along x.

    Returns
    -------
    trimesh.Trimesh
    """
    import trimesh
    from skimage import measure

    voxels = np.asarray(voxels, dtype=bool)
    if voxels.ndim != 3:
        raise TorchFEMError(f"voxels must be 3D, got shape {voxels.shape}")
    if not voxels.any():
        raise TorchFEMError("the voxel model is empty")
    h = np.broadcast_to(np.asarray(voxel_size_mm, dtype=np.float64), (3,))
    origin = np.zeros(3) if origin_mm is None else np.asarray(origin_mm, np.float64)
    X, Y, Z = voxels.shape
    verts, faces, offset = [], [], 0
    start = 0
    while start < X + 1:  # padded sample planes 0 .. X+1
        stop = min(start + int(chunk), X + 1)
        slab = np.zeros((stop - start + 1, Y + 2, Z + 2), dtype=np.float32)
        lo, hi = max(start, 1), min(stop, X)  # padded planes that hold voxels
        if hi >= lo:
            slab[lo - start : hi - start + 1, 1:-1, 1:-1] = voxels[lo - 1 : hi]
        if slab.any():
            v, f, _, _ = measure.marching_cubes(slab, 0.5, allow_degenerate=False)
            v[:, 0] += start
            verts.append(v.astype(np.float64))
            faces.append(f + offset)
            offset += len(v)
        start = stop
    v = np.concatenate(verts)
    v = (v - 0.5) * h + origin  # padded sample k is the centre of voxel k - 1
    mesh = trimesh.Trimesh(v, np.concatenate(faces)[:, ::-1], process=True)
    trimesh.repair.fix_winding(mesh)
    if mesh.volume < 0:
        mesh.invert()
    return mesh
