"""Mapping optimized cell properties back to microstructures (Zhu et al. 2017, §7).

For every cell the database's ``candidates`` microstructures nearest its properties are the
choices, each also translated by half its period (the same properties, another boundary). The
tiling is :func:`fabrication.map_cells`'s: a random candidate per cell, then greedy moves
that lower the number of mismatched boundary voxels across cell interfaces. The chosen tiles
make the full-resolution voxel model (:func:`fabrication.assemble_voxels`), which is extruded
through ``depth`` voxels and surfaced (:func:`fabrication.voxel_surface`), one STL per
material: ``stiff.stl``, and ``soft.stl`` when the database's soft phase is a material, not
void.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from torchfem.errors import TorchFEMError

__all__ = ["Microstructures", "map_back"]


@dataclass(frozen=True)
class Microstructures:
    """The cells' microstructures and the full-resolution model.

    Attributes
    ----------
    database_index : (nx, ny) int, the database microstructure of each cell.
    shifted : (nx, ny) bool, whether it is the half-period translated exemplar.
    voxels : (nx r, ny r) bool full-resolution model, indexed ``[ix, iy]``: True where the
        stiff material is, False void (or the soft material).
    void : whether the soft phase is void (one material and void: one STL).
    mismatch_before, mismatch_after : mismatched boundary voxels across the cell interfaces
        of the random initial choice and after the greedy tiling.
    sweeps : greedy sweeps done.
    property_error : largest normalized distance between a cell's properties and its tile's.
    library_size : tiles the tiling chose from (candidates of all cells, both translations).
    voxel_count : voxels of the full-resolution 2D model (``voxels.size``); ``depth`` times
        that in the extruded STL model.
    depth, voxel_size : voxels through the extrusion, voxel edge (mm).
    decimate : the STL's surface tolerance (mm) for merging triangles (0: every voxel face).
    time_s : seconds for candidates, tiling and assembly.
    """

    database_index: np.ndarray
    shifted: np.ndarray
    voxels: np.ndarray = field(repr=False)
    void: bool
    mismatch_before: int
    mismatch_after: int
    sweeps: int
    property_error: float
    library_size: int
    voxel_count: int
    depth: int
    voxel_size: float
    time_s: float
    decimate: float = 0.0

    def stl_names(self) -> list[str]:
        """One file per printing material: ``stiff.stl``, and ``soft.stl`` unless the soft
        phase is void."""
        return ["stiff.stl"] if self.void else ["stiff.stl", "soft.stl"]

    def surface(self, material: str):
        """The closed surface (trimesh) of one material (``"stiff"`` or ``"soft"``), the 2D
        model extruded through ``depth`` voxels, in mm, decimated within ``decimate``."""
        from fabrication import decimate, voxel_surface

        mesh = voxel_surface(
            np.repeat(self.printed(material)[:, :, None], self.depth, axis=2),
            voxel_size_mm=self.voxel_size,
        )
        return decimate(mesh, self.decimate)

    def printed(self, material: str) -> np.ndarray:
        """The 2D voxels (bool) of one material as printed: with void as the soft phase, the
        stiff material's largest face-connected component (:func:`fabrication.keep_components`:
        a piece that touches the rest at a corner only, or not at all, would fall out)."""
        from fabrication import keep_components

        if material not in ("stiff", "soft"):
            raise TorchFEMError(f"material must be 'stiff' or 'soft', got {material!r}")
        solid = self.voxels if material == "stiff" else ~self.voxels
        if not solid.any():
            raise TorchFEMError(f"the {material} material fills no voxel")
        return keep_components(solid, rule="largest")[0] if self.void else solid

    def write_stl(self, path, name: str) -> dict:
        """Write the STL ``name`` (one of :meth:`stl_names`) to ``path``; its measurements
        (:func:`fabrication.export`'s, and ``loose_voxels``: the 2D voxels left out as loose
        pieces)."""
        from fabrication import export

        material = name.removesuffix(".stl")
        kept = self.printed(material)
        solid = self.voxels if material == "stiff" else ~self.voxels
        return {
            **export(self.surface(material), path),
            "loose_voxels": int(solid.sum() - kept.sum()),
        }


def map_back(p: torch.Tensor, shape, gamut, database, settings) -> Microstructures:
    """Microstructures for the cells' properties ``p`` (n_cells, k) on a grid of ``shape``.

    Parameters
    ----------
    p : the cells' properties, rows in C order of the grid (``[ix, iy]`` flattened).
    shape : (nx, ny) macro cells.
    gamut : the :class:`~designs.twoscale.gamut.Gamut` (its ``normalize`` sets the distances).
    database : a :class:`~designs.twoscale.database.Database` (``voxels`` (n, r, r) bool,
        ``properties`` (n, k) in the gamut's names' order, ``nearest(p, k)``, ``is_void``).
    settings : :class:`~designs.twoscale.Settings` (``candidates``, ``tolerance``, ``seed``,
        ``depth``, ``voxel_size``, ``decimate``).
    """
    from fabrication import TileLibrary, assemble_voxels, map_cells

    t0 = time.perf_counter()
    p = torch.as_tensor(p, dtype=torch.float64)
    k = min(int(settings.candidates), len(database.properties))
    chosen = np.unique(np.asarray(database.nearest(p, k)))
    voxels = np.asarray(database.voxels)[chosen]
    props = gamut.normalize(torch.as_tensor(np.asarray(database.properties)[chosen])).numpy()
    ids = tuple(str(i) for i in chosen)
    library = TileLibrary(voxels, props, ids, tuple(gamut.names)).with_half_translations()
    target = gamut.normalize(p).numpy().reshape(*shape, -1)
    cells = map_cells(target, library, tolerance=settings.tolerance, seed=settings.seed)
    full = assemble_voxels(cells.tile_index, library)
    n = len(chosen)
    index = chosen[cells.tile_index % n]
    return Microstructures(
        database_index=index,
        shifted=cells.tile_index >= n,
        voxels=full,
        void=bool(database.is_void),
        mismatch_before=cells.mismatch_initial,
        mismatch_after=cells.mismatch_final,
        sweeps=cells.sweeps,
        property_error=cells.property_error,
        library_size=len(library),
        voxel_count=int(full.size),
        depth=int(settings.depth),
        voxel_size=float(settings.voxel_size),
        time_s=time.perf_counter() - t0,
        decimate=float(settings.decimate),
    )
