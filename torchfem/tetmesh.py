"""Tetrahedral meshes of a user's closed surface: read it, check it, mesh it with fTetWild.

The shape-editing method of paper 004 (Xie et al.) starts from a part's surface, meshes it with
quadratic tetrahedra and edits the mesh. This module does the first half:

- :func:`read_surface` reads an STL, OBJ, PLY or OFF file (trimesh);
- :func:`surface_report` says what is wrong with a surface, as counts (open, non-manifold and
  inconsistently oriented edges, crossing triangle pairs, degenerate triangles, volume);
- :func:`check_surface` raises a :class:`~torchfem.TorchFEMError` naming each problem and a
  remedy;
- :func:`tetrahedralize` meshes the solid with linear (``"tetra"``) or quadratic (``"tetra10"``)
  tetrahedra, every one positively oriented;
- :func:`surface_of` is the way back: the boundary triangles of a tet mesh, for an STL.

The mesher is fTetWild (Hu et al. 2020) through ``pytetwild``, under the MPL-2.0, which can be
combined with this package's MIT licence (MPL-2.0 is file-level copyleft: it binds changes to its
own files, not the code that calls them). TetGen is AGPL-3.0 and gmsh GPL-2.0+; either would put
its copyleft on every program that links it, so neither is used. fTetWild also meshes what TetGen
refuses (near-degenerate and slightly self-intersecting input), but the checks here refuse such
surfaces anyway unless ``check=False``: a solid with a hole or two overlapping shells has no
single meaning, and fTetWild's guess should not pass silently.

Optional dependencies, imported where used: ``pytetwild`` (extra ``shapeedit``), ``trimesh``
(extra ``fab``) for reading files, and VTK (``pyvista``, extra ``render``) for the
self-intersection test.

Examples
--------
>>> import trimesh
>>> from torchfem.tetmesh import tetrahedralize
>>> box = trimesh.creation.box((1.0, 1.0, 1.0))
>>> mesh = tetrahedralize(box.vertices, box.faces, edge_length=0.25, order=2, threads=1)
>>> mesh.cell_type, round(float(mesh.volumes().sum()), 6)
('tetra10', 1.0)
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from .errors import TorchFEMError
from .mesh import Mesh
from .mesh_tools import to_quadratic

__all__ = [
    "SurfaceReport",
    "check_surface",
    "read_surface",
    "surface_of",
    "surface_report",
    "tetrahedralize",
    "tetrahedralize_file",
]

SURFACE_SUFFIXES = (".stl", ".obj", ".ply", ".off")
DEFAULT_EDGE_FRACTION = 1 / 40  # default edge length: this fraction of the bounding-box diagonal
# fTetWild's optimisation settings per quality level: (optimize, stop_energy, num_opt_iter).
# It stops improving once the worst tet's conformal AMIPS energy is below stop_energy (3 is a
# regular tetrahedron's), or after num_opt_iter passes. "standard" is fTetWild's own default;
# on the 38,000-tet opener it took 157 s where "fast" took 7 s (2 loaded cores), for a worst
# dihedral angle a few degrees better (both above 9 degrees), so "fast" is the default here.
QUALITY = {"fast": (True, 40.0, 20), "standard": (True, 10.0, 80), "high": (True, 6.0, 160)}
_INSTALL = "pip install 'torchfem-design[shapeedit]'"


def _require(module: str, extra: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise TorchFEMError(
            f"{module} is needed here but not installed; pip install 'torchfem-design[{extra}]'"
        ) from None


# --- reading ---------------------------------------------------------------------------------


def read_surface(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangulated surface from an STL, OBJ, PLY or OFF file (through trimesh).

    Vertices at the same position are merged into one (an STL file stores every triangle's
    corners separately, so without merging it has no edges in common), whatever normals or
    texture coordinates they carry; faces whose vertices are not finite are dropped (trimesh's
    ``process=True``). Nothing else is repaired: holes, flipped or crossing triangles stay, for
    :func:`surface_report` to find. Several bodies in one file (an OBJ's groups, a scene) are
    concatenated.

    Parameters
    ----------
    path : file name; its suffix picks the format.

    Returns
    -------
    vertices : (n_vertices, 3) float64, in the file's units.
    faces : (n_faces, 3) int64 vertex ids; quads and polygons are split into triangles.

    Raises
    ------
    TorchFEMError : missing file, unknown suffix, unreadable or empty file (one line naming
        the path).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SURFACE_SUFFIXES:
        raise TorchFEMError(
            f"cannot read surface {path}: unknown suffix {path.suffix!r}; use one of "
            f"{', '.join(SURFACE_SUFFIXES)}"
        )
    if not path.is_file():
        raise TorchFEMError(f"cannot read surface {path}: no such file")
    trimesh = _require("trimesh", "fab")
    try:
        loaded = trimesh.load(str(path), file_type=suffix[1:], force="mesh", process=False)
        vertices = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64)
        faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), dtype=np.int64)
    except Exception as exc:  # trimesh's loaders raise many types for bad files
        raise TorchFEMError(f"cannot read surface {path}: {type(exc).__name__}: {exc}") from None
    if len(faces) == 0:
        raise TorchFEMError(f"cannot read surface {path}: it holds no triangles")
    surface = trimesh.Trimesh(vertices, faces.reshape(-1, 3), process=False)
    surface.remove_infinite_values()
    surface.merge_vertices(merge_tex=True, merge_norm=True)
    if len(surface.faces) == 0:
        raise TorchFEMError(f"cannot read surface {path}: no triangle with finite coordinates")
    return np.asarray(surface.vertices, dtype=np.float64), np.asarray(surface.faces, np.int64)


# --- diagnostics -----------------------------------------------------------------------------


@dataclass(frozen=True)
class SurfaceReport:
    """What is wrong with a triangulated surface, as counts (0 everywhere: a closed,
    consistently oriented, non-crossing surface bounding a solid).

    Attributes
    ----------
    n_vertices, n_faces : sizes of the surface.
    open_edges : edges with only one triangle (the rims of holes).
    nonmanifold_edges : edges shared by more than two triangles.
    misoriented_edges : edges whose two triangles traverse them in the same direction (one of
        the two is flipped).
    self_intersections : pairs of triangles that share no vertex yet intersect.
    degenerate_faces : triangles of zero area (repeated or collinear corners).
    bodies : connected pieces (by shared edges).
    volume : enclosed volume (divergence theorem; negative for an inside-out surface, and
        meaningless for an open one).
    intersecting_pairs : (self_intersections, 2) face ids of the crossing pairs, to locate them.
    """

    n_vertices: int
    n_faces: int
    open_edges: int
    nonmanifold_edges: int
    misoriented_edges: int
    self_intersections: int
    degenerate_faces: int
    bodies: int
    volume: float
    intersecting_pairs: np.ndarray = field(repr=False, compare=False)

    @property
    def is_watertight(self) -> bool:
        """Every edge has exactly two triangles."""
        return self.n_faces > 0 and self.open_edges == 0 and self.nonmanifold_edges == 0

    @property
    def problems(self) -> list[str]:
        """One line per problem that stops the surface from bounding a solid, with a remedy."""
        if self.n_faces == 0:
            return ["surface is empty: it has no triangles; mesh a closed triangulated surface"]
        out = []
        if self.open_edges:
            out.append(
                f"surface is open: {_count(self.open_edges, 'boundary edge')} (a hole); close it "
                "(trimesh.repair.fill_holes) or mesh a watertight surface"
            )
        if self.nonmanifold_edges:
            out.append(
                f"surface is non-manifold: {_count(self.nonmanifold_edges, 'edge')} shared by "
                "more than two triangles; union the touching parts (manifold3d / "
                "trimesh.boolean.union) or remove duplicate triangles"
            )
        if self.misoriented_edges:
            out.append(
                f"surface is inconsistently oriented: {_count(self.misoriented_edges, 'edge')} "
                "between triangles that face opposite ways (flipped triangles); fix the winding "
                "(trimesh.repair.fix_winding)"
            )
        if self.self_intersections:
            out.append(
                "surface intersects itself: "
                f"{_count(self.self_intersections, 'triangle pair')} cross (overlapping parts or "
                "a fold); union the parts first (manifold3d / trimesh.boolean.union)"
            )
        if not out and self.volume <= 0:
            out.append(
                f"surface is inside out: its enclosed volume is {self.volume:.6g} (<= 0); flip "
                "its triangles (trimesh.repair.fix_inversion)"
            )
        return out

    @property
    def warnings(self) -> list[str]:
        """Oddities that do not stop meshing: degenerate triangles (fTetWild meshes around
        them) and several bodies (each needs its own supports in an analysis)."""
        out = []
        if self.degenerate_faces:
            out.append(f"{_count(self.degenerate_faces, 'degenerate (zero-area) triangle')}")
        if self.bodies > 1:
            out.append(f"{self.bodies} separate bodies")
        return out

    @property
    def ok(self) -> bool:
        """No problems (warnings allowed)."""
        return not self.problems

    def summary(self) -> str:
        """One line: 'ok' or the problems, then the warnings."""
        text = "; ".join(self.problems) or "ok"
        return text + "".join(f"; note: {w}" for w in self.warnings)


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "s")


def _as_surface(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(vertices, torch.Tensor):
        vertices = vertices.detach().cpu().numpy()
    if isinstance(faces, torch.Tensor):
        faces = faces.detach().cpu().numpy()
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if f.size == 0:
        f = f.reshape(0, 3)
    if v.ndim != 2 or v.shape[1] != 3:
        raise TorchFEMError(f"vertices must be (n_vertices, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or (f.size and not np.issubdtype(f.dtype, np.integer)):
        raise TorchFEMError(f"faces must be (n_faces, 3) integer vertex ids, got {f.shape}")
    f = f.astype(np.int64)
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise TorchFEMError(f"face vertex ids out of range [0, {len(v) - 1}]: {f.min()}..{f.max()}")
    if not np.isfinite(v).all():
        raise TorchFEMError("surface vertices contain NaN or inf")
    return v, f


def _edge_counts(f: np.ndarray) -> tuple[int, int, int, np.ndarray, np.ndarray]:
    """(open, non-manifold, misoriented edge counts, undirected edge id per directed edge
    (3 m,), edge count per id)."""
    directed = f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    forward = directed[:, 0] < directed[:, 1]
    key = np.sort(directed, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    n_forward = np.bincount(inverse, weights=forward, minlength=len(counts))
    # a shared edge is consistent when its two triangles run it in opposite directions
    misoriented = (counts == 2) & (n_forward != 1)
    return (
        int((counts == 1).sum()),
        int((counts > 2).sum()),
        int(misoriented.sum()),
        inverse,
        counts,
    )


def _bodies(n_faces: int, inverse: np.ndarray) -> int:
    """Connected pieces of the surface, triangles joined by shared edges."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    face = np.repeat(np.arange(n_faces), 3)
    # triangle-edge incidence; pieces of its bipartite graph that hold triangles
    n_edges = int(inverse.max()) + 1
    graph = coo_matrix(
        (np.ones(len(face)), (face, n_faces + inverse)), shape=(n_faces + n_edges,) * 2
    )
    _, labels = connected_components(graph, directed=False)
    return len(np.unique(labels[:n_faces]))


def _crossing_pairs(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(k, 2) face-id pairs (i < j) that intersect and share no vertex (by position).

    VTK's ``vtkCollisionDetectionFilter`` of the surface against itself: an OBB-tree search for
    all triangle pairs in contact. Neighbours that share a vertex or an edge touch there by
    construction, so pairs sharing a vertex are dropped; genuine crossings between triangles
    that share a vertex (a sharp fold) are therefore not counted.
    """
    pv = _require("pyvista", "render")
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonTransforms import vtkTransform
    from vtkmodules.vtkFiltersModeling import vtkCollisionDetectionFilter

    # vertices at one position count as one (an unmerged STL shares positions, not ids)
    _, same = np.unique(v, axis=0, return_inverse=True)
    fid = same.reshape(-1)[f]
    poly = pv.PolyData.from_regular_faces(v, f)
    collide = vtkCollisionDetectionFilter()
    collide.SetInputData(0, poly)
    collide.SetInputData(1, poly)
    collide.SetTransform(0, vtkTransform())
    collide.SetTransform(1, vtkTransform())
    collide.SetCollisionModeToAllContacts()
    collide.SetBoxTolerance(0.0)
    collide.SetCellTolerance(0.0)
    collide.GenerateScalarsOff()
    collide.Update()
    if collide.GetNumberOfContacts() == 0:
        return np.zeros((0, 2), dtype=np.int64)
    a = vtk_to_numpy(collide.GetContactCells(0)).astype(np.int64)
    b = vtk_to_numpy(collide.GetContactCells(1)).astype(np.int64)
    keep = a < b
    a, b = a[keep], b[keep]
    share = (fid[a][:, :, None] == fid[b][:, None, :]).any(axis=(1, 2))
    pairs = np.unique(np.stack([a[~share], b[~share]], axis=1), axis=0)
    return pairs.reshape(-1, 2)


def surface_report(vertices, faces) -> SurfaceReport:
    """Diagnose a triangulated surface (see :class:`SurfaceReport`).

    Parameters
    ----------
    vertices : (n_vertices, 3) coordinates (numpy or torch).
    faces : (n_faces, 3) vertex ids, counter-clockwise seen from outside.

    Returns
    -------
    SurfaceReport; ``report.ok`` and ``report.problems`` say whether and why
    :func:`tetrahedralize` would refuse it. The crossing test takes about 0.5 s for 20,000
    triangles.

    Raises
    ------
    TorchFEMError : arrays of the wrong shape, ids out of range, NaN or inf coordinates.
    """
    v, f = _as_surface(vertices, faces)
    if len(f) == 0:
        return SurfaceReport(len(v), 0, 0, 0, 0, 0, 0, 0, 0.0, np.zeros((0, 2), np.int64))
    n_open, n_nonmanifold, n_misoriented, inverse, _ = _edge_counts(f)
    x = v[f]
    cross = np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])
    area2 = np.linalg.norm(cross, axis=1)
    diag = float(np.linalg.norm(np.ptp(v[np.unique(f)], axis=0))) if len(f) else 0.0
    degenerate = (area2 <= 1e-14 * diag**2) | (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2])
    degenerate |= f[:, 2] == f[:, 0]
    volume = float(np.einsum("ij,ij->", x[:, 0], cross) / 6.0)
    pairs = _crossing_pairs(v, f)
    return SurfaceReport(
        n_vertices=len(v),
        n_faces=len(f),
        open_edges=n_open,
        nonmanifold_edges=n_nonmanifold,
        misoriented_edges=n_misoriented,
        self_intersections=len(pairs),
        degenerate_faces=int(degenerate.sum()),
        bodies=_bodies(len(f), inverse),
        volume=volume,
        intersecting_pairs=pairs,
    )


def check_surface(vertices, faces) -> SurfaceReport:
    """Raise :class:`~torchfem.TorchFEMError` unless the surface bounds a solid.

    The message names every problem and its remedy, e.g. ``surface is open: 4 boundary edges
    (a hole); close it (trimesh.repair.fill_holes) or mesh a watertight surface``.

    Returns
    -------
    The :class:`SurfaceReport` of an acceptable surface (its ``warnings`` may be non-empty).
    """
    report = surface_report(vertices, faces)
    if report.problems:
        raise TorchFEMError("; ".join(report.problems))
    return report


# --- meshing ---------------------------------------------------------------------------------


def _tet_volumes(nodes: np.ndarray, tets: np.ndarray) -> np.ndarray:
    x = nodes[tets]
    d = x[:, 1:] - x[:, :1]
    return np.einsum("ij,ij->i", np.cross(d[:, 0], d[:, 1]), d[:, 2]) / 6.0


def tetrahedralize(
    vertices,
    faces,
    *,
    edge_length: float | None = None,
    order: int = 2,
    check: bool = True,
    quality: str = "fast",
    epsilon: float = 1e-3,
    threads: int | None = None,
    dtype: torch.dtype = torch.float64,
    device=None,
) -> Mesh:
    """Fill a closed surface with tetrahedra (fTetWild through ``pytetwild``).

    Parameters
    ----------
    vertices : (n_vertices, 3) surface coordinates (numpy or torch), any length unit.
    faces : (n_faces, 3) vertex ids, counter-clockwise seen from outside.
    edge_length : target tet edge length, in the units of ``vertices``; default
        ``DEFAULT_EDGE_FRACTION`` (1/40) of the bounding-box diagonal. fTetWild's edges come
        out somewhat shorter than asked near curved or thin features.
    order : 1 for linear tets (``"tetra"``), 2 for quadratic T10 (``"tetra10"``) whose mid-edge
        nodes sit at the middle of straight edges (numbered after the corners).
    check : first run :func:`check_surface` (refuses open, non-manifold, flipped, crossing or
        inside-out surfaces with a one-line reason). ``False`` hands any triangle soup to
        fTetWild, which meshes the inside it infers from the winding number.
    quality : ``"fast"``, ``"standard"`` (fTetWild's own defaults, often 5-20 times slower) or
        ``"high"``: how long fTetWild improves the worst tets (see ``QUALITY``).
    epsilon : envelope, as a fraction of the bounding-box diagonal: the mesh's boundary lies
        within this distance of the input surface (fTetWild's own default, 1e-3). Smaller keeps
        flat faces flatter, and costs time and tets.
    threads : threads fTetWild uses; ``None`` for all cores. The result may differ between
        runs with more than one thread.
    dtype, device : of the returned mesh's nodes.

    Returns
    -------
    Mesh of positively oriented ``"tetra"`` or ``"tetra10"`` cells, corner nodes first.

    Raises
    ------
    TorchFEMError : a bad surface (with ``check``), pytetwild not installed, bad arguments, or
        fTetWild returning no tets.

    Notes
    -----
    The boundary follows the input within the envelope, not exactly: most nodes of a flat face
    stay on its plane, a few move off it (by micrometres for a 0.12 m part at the default
    ``epsilon``), and sharp corners are cut by up to the envelope. Select clamped or loaded
    faces with a tolerance of at least ``epsilon`` times the diagonal.

    fTetWild is not deterministic, even with ``threads=1``: for a surface with large flat
    triangles (a box) the tet count varies by some 10 % from run to run; the volume and the
    surface do not. Keep the mesh (:func:`torchfem.io.write_mesh`) where a run must be repeated
    exactly.

    Without ``vtk_ordering`` pytetwild returns every tet negatively oriented (fTetWild's
    convention); with it, positively, as VTK and this package number them. Any tet still
    negative is renumbered, so the result holds whatever pytetwild's convention becomes.
    """
    v, f = _as_surface(vertices, faces)
    if order not in (1, 2):
        raise TorchFEMError(f"order must be 1 (tetra) or 2 (tetra10), got {order!r}")
    if quality not in QUALITY:
        raise TorchFEMError(f"quality must be one of {sorted(QUALITY)}, got {quality!r}")
    if check:
        check_surface(v, f)
    elif len(f) == 0:
        raise TorchFEMError("surface is empty: it has no triangles")
    diag = float(np.linalg.norm(np.ptp(v[np.unique(f)], axis=0)))
    if edge_length is None:
        edge_length = DEFAULT_EDGE_FRACTION * diag
    if not (np.isfinite(edge_length) and 0 < edge_length):
        raise TorchFEMError(f"edge_length must be a positive length, got {edge_length!r}")
    if not (0 < epsilon < 1):
        raise TorchFEMError(f"epsilon must lie in (0, 1), got {epsilon!r}")
    if threads is not None and int(threads) < 1:
        raise TorchFEMError(f"threads must be a positive int or None, got {threads!r}")
    try:
        import pytetwild
    except ImportError:
        raise TorchFEMError(f"tetrahedralize needs pytetwild (fTetWild); {_INSTALL}") from None
    optimize, stop_energy, iterations = QUALITY[quality]
    # fTetWild writes "__tracked_surface.stl" into the working directory: mesh in a
    # temporary one, so a user's folder gets no stray file (chdir is process-wide)
    here = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="torchfem-tetwild-") as scratch:
        os.chdir(scratch)
        try:
            nodes, tets = pytetwild.tetrahedralize(
                v,
                f.astype(np.int32),
                edge_length_abs=float(edge_length),
                epsilon=float(epsilon),
                optimize=optimize,
                stop_energy=stop_energy,
                num_opt_iter=iterations,
                num_threads=0 if threads is None else int(threads),
                vtk_ordering=True,  # fTetWild's own order is negatively oriented (checked below)
                quiet=True,
            )
        finally:
            os.chdir(here)
    nodes = np.asarray(nodes, dtype=np.float64)
    tets = np.asarray(tets, dtype=np.int64).reshape(-1, 4)
    if len(tets) == 0:
        raise TorchFEMError(
            f"fTetWild returned no tetrahedra (edge_length {edge_length:.4g} against a "
            f"bounding-box diagonal of {diag:.4g}); is the surface closed and not tiny?"
        )
    vol = _tet_volumes(nodes, tets)
    flip = vol < 0  # defensive: fTetWild's contract is one orientation for all
    tets[flip] = tets[flip][:, [0, 2, 1, 3]]
    used = np.unique(tets)
    if len(used) < len(nodes):  # fresh mesh, nobody's numbering yet: compacting is safe
        remap = np.full(len(nodes), -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        nodes, tets = nodes[used], remap[tets]
    mesh = Mesh(
        torch.as_tensor(nodes, dtype=dtype, device=device), torch.as_tensor(tets).to(device)
    )
    return to_quadratic(mesh) if order == 2 else mesh


def tetrahedralize_file(path, **kwargs) -> Mesh:
    """:func:`read_surface` then :func:`tetrahedralize` (keywords go to the latter)."""
    vertices, faces = read_surface(path)
    try:
        return tetrahedralize(vertices, faces, **kwargs)
    except TorchFEMError as exc:
        raise TorchFEMError(f"{path}: {exc}") from None


def surface_of(mesh: Mesh) -> tuple[np.ndarray, np.ndarray]:
    """The boundary triangles of a tetrahedral mesh, outward oriented, on its corner nodes.

    Parameters
    ----------
    mesh : ``"tetra"`` or ``"tetra10"`` mesh (T10 faces keep their three corners: the mid-edge
        nodes of a straight-sided T10 lie on those triangles).

    Returns
    -------
    vertices : (n_surface_vertices, 3) float64, the boundary's corner nodes in increasing mesh
        node order (renumbered: vertex k is mesh node ``np.unique(boundary corners)[k]``).
    faces : (n_faces, 3) int64 ids into ``vertices``, counter-clockwise seen from outside
        (ready for ``trimesh.Trimesh(vertices, faces).export("part.stl")``).
    """
    if mesh.cell_type not in ("tetra", "tetra10"):
        raise TorchFEMError(f"surface_of needs a tetra or tetra10 mesh, got {mesh.cell_type!r}")
    corners = mesh.boundary_faces[:, :3].detach().cpu().numpy().astype(np.int64)
    used, faces = np.unique(corners, return_inverse=True)
    vertices = mesh.nodes.detach().cpu().numpy().astype(np.float64)[used]
    return vertices, faces.reshape(-1, 3).astype(np.int64)
