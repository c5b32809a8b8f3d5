"""The 3D printing flow: density field -> closed, oriented triangle mesh.

Marching cubes (scikit-image) on the thresholded, component-filtered field, padded with void so
the surface closes on the domain boundary; Taubin smoothing held to under 1 % volume change;
decimation and boolean union through manifold3d, which keeps meshes manifold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from skimage import measure, transform

from torchfem.errors import TorchFEMError

from ._checks import mesh_report, require_printable
from ._components import ComponentReport, keep_components, threshold


@dataclass(frozen=True)
class PrintMesh:
    """A printable surface and how it was made.

    Attributes
    ----------
    mesh : closed, consistently oriented :class:`trimesh.Trimesh` in mm.
    components : what component filtering removed (volumes in mm^3).
    voxel_volume_mm3 : volume of the kept voxels.
    smoothing_volume_change : relative volume change of the smoothing pass.
    volume_offset_mm : normal offset that made the surface enclose the voxel volume.
    """

    mesh: object
    components: ComponentReport
    voxel_volume_mm3: float
    smoothing_volume_change: float
    volume_offset_mm: float = 0.0

    def measurements(self) -> dict:
        return {**mesh_report(self.mesh), "voxel_volume_mm3": self.voxel_volume_mm3}


def marching_surface(volume, level: float, spacing, origin=None, *, pad_value: float = 0.0):
    """Marching cubes of a sampled field, closed on the sampling box.

    Parameters
    ----------
    volume : (nx, ny, nz) samples at cell centres, indexed ``[ix, iy, iz]``.
    level : iso-value; the inside is ``volume > level``.
    spacing : (3,) sample spacing (mm).
    origin : (3,) coordinates of the grid's first node (cell corner), default 0.
    pad_value : the value outside the box (below ``level`` so the surface closes there).

    Returns
    -------
    trimesh.Trimesh with outward normals, not yet checked.
    """
    import trimesh

    spacing = np.asarray(spacing, dtype=np.float64).reshape(3)
    origin = np.zeros(3) if origin is None else np.asarray(origin, np.float64).reshape(3)
    padded = np.pad(np.asarray(volume, dtype=np.float32), 1, constant_values=pad_value)
    verts, faces, _, _ = measure.marching_cubes(
        padded, level=level, spacing=tuple(spacing), allow_degenerate=False
    )
    # padded sample k sits at the centre of cell k - 1
    verts = verts.astype(np.float64) + origin - 0.5 * spacing
    mesh = trimesh.Trimesh(verts, faces[:, ::-1], process=True)
    _orient_outward(mesh)
    return mesh


def _orient_outward(mesh) -> None:
    import trimesh

    trimesh.repair.fix_winding(mesh)
    if mesh.volume < 0:
        mesh.invert()


def taubin_smooth(mesh, iterations: int = 10, max_volume_change: float = 0.01):
    """Taubin (lambda|mu) smoothing, halving the iterations until the volume changes < 1 %.

    Returns
    -------
    (mesh, relative volume change)
    """
    import trimesh

    v0 = mesh.volume
    it = int(iterations)
    while it > 0:
        m = mesh.copy()
        trimesh.smoothing.filter_taubin(m, lamb=0.5, nu=0.53, iterations=it)
        change = abs(m.volume - v0) / abs(v0)
        if change < max_volume_change:
            return m, float(change)
        it //= 2
    return mesh, 0.0


def match_volume(mesh, target: float, max_offset: float, iterations: int = 3):
    """Offset the surface along its vertex normals until it encloses ``target`` volume.

    Marching cubes of a binary field cuts every convex voxel edge (a triangle of legs h/2), which
    for bars one or two cells thick loses several percent of the material; a uniform normal
    offset of ``(target - V) / area`` restores it without changing the shape's topology.

    Returns
    -------
    (mesh, total offset) ; the offset is clipped to ``max_offset`` in magnitude.
    """
    m = mesh.copy()
    total = 0.0
    for _ in range(int(iterations)):
        step = (float(target) - m.volume) / m.area
        step = float(np.clip(step, -max_offset - total, max_offset - total))
        if abs(step) < 1e-12 * max(1.0, abs(total)):
            break
        m.vertices = m.vertices + step * m.vertex_normals
        total += step
    return m, total


def to_manifold(mesh):
    """A :class:`manifold3d.Manifold` of a closed trimesh."""
    import manifold3d

    m = manifold3d.Manifold(
        manifold3d.Mesh(
            vert_properties=np.asarray(mesh.vertices, dtype=np.float32),
            tri_verts=np.asarray(mesh.faces, dtype=np.uint32),
        )
    )
    if m.status() != manifold3d.Error.NoError:
        raise TorchFEMError(f"the mesh is not a closed manifold ({m.status()})")
    return m


def from_manifold(m):
    """A trimesh of a :class:`manifold3d.Manifold`."""
    import trimesh

    out = m.to_mesh()
    mesh = trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], out.tri_verts, process=True)
    return mesh


def union(meshes):
    """Boolean union of closed meshes through manifold3d (robust to touching and overlap)."""
    import manifold3d

    parts = [to_manifold(m) for m in meshes]
    if not parts:
        raise TorchFEMError("union of no meshes")
    return from_manifold(manifold3d.Manifold.batch_boolean(parts, manifold3d.OpType.Add))


def decimate(mesh, tolerance_mm: float):
    """Merge triangles while the surface moves less than ``tolerance_mm`` (manifold3d)."""
    if not tolerance_mm > 0:
        return mesh
    return from_manifold(to_manifold(mesh).simplify(float(tolerance_mm)))


def print_mesh(
    density,
    anchors=None,
    *,
    cell_size_mm=1.0,
    origin_mm=None,
    threshold_level: float = 0.5,
    keep: str = "anchored",
    smooth_iterations: int = 10,
    decimate_mm: float = 0.0,
    upsample_factor: int = 1,
    preserve_volume: bool = True,
) -> PrintMesh:
    """A printable surface of a 3D density field.

    Parameters
    ----------
    density : (nx, ny, nz) array in [0, 1].
    anchors : same shape, bool: cells at supports and loads.
    cell_size_mm : scalar or (3,) cell edge lengths in mm.
    origin_mm : (3,) position of the grid's first node in mm.
    threshold_level : solid where ``density > threshold_level``.
    keep : component rule (``"anchored"``, ``"largest"``, ``"all"``).
    smooth_iterations : Taubin iterations (0: none); fewer are used if the volume would change
        by 1 % or more.
    decimate_mm : surface tolerance of the decimation (0: none).
    upsample_factor : trilinear upsampling of the solid mask before marching cubes (smoother,
        4x the triangles per factor 2).
    preserve_volume : offset the surface along its normals (at most a quarter cell) so that it
        encloses the kept voxels' volume, see :func:`match_volume`.

    Returns
    -------
    PrintMesh whose mesh is watertight, consistently oriented, of positive volume.
    """
    density = np.asarray(density)
    if density.ndim != 3:
        raise TorchFEMError(f"printing needs a 3D field, got shape {density.shape}")
    h = np.broadcast_to(np.asarray(cell_size_mm, dtype=np.float64), (3,)).copy()
    if not np.all(np.isfinite(h) & (h > 0)):
        raise TorchFEMError(f"cell_size_mm must be positive finite numbers, got {cell_size_mm}")
    mask = threshold(density, threshold_level)
    solid, report = keep_components(mask, anchors, rule=keep, cell_measure=float(np.prod(h)))
    s = int(upsample_factor)
    if s < 1:
        raise TorchFEMError(f"upsample_factor must be an integer >= 1, got {upsample_factor}")
    field = solid.astype(np.float32)
    if s > 1:
        field = transform.resize(
            field, tuple(n * s for n in field.shape), order=1, mode="edge", anti_aliasing=False
        ).astype(np.float32)
    mesh = marching_surface(field, 0.5, h / s, origin_mm)
    change = 0.0
    if smooth_iterations > 0:
        mesh, change = taubin_smooth(mesh, smooth_iterations)
    voxel_volume = float(solid.sum() * np.prod(h))
    offset = 0.0
    if preserve_volume:
        mesh, offset = match_volume(mesh, voxel_volume, 0.25 * float(h.min()))
    if decimate_mm > 0:
        mesh = decimate(mesh, decimate_mm)
    require_printable(mesh)
    return PrintMesh(
        mesh=mesh,
        components=report,
        voxel_volume_mm3=voxel_volume,
        smoothing_volume_change=change,
        volume_offset_mm=offset,
    )
