"""Procedural parts for the two experiments of paper 004 (Xie et al.): a bottle opener and a bird.

The paper edits two printed objects whose meshes it does not publish: an opener that broke at
its neck when a bottle was opened (its mesh: 38,729 quadratic tets), and a bird figure whose thin
legs broke under a 5 N push (58,911 tets). The functions here build stand-ins with the features
the experiments need: a clamped end and a loaded ring joined by a thin neck, and a body on two
thin legs on a clamped base. Each returns a :class:`Part`: a closed, consistently oriented,
non-crossing ``trimesh.Trimesh`` (CSG union in manifold3d, so it is a valid solid by
construction) and the coordinates of its features, in metres. Both are deterministic (the same
arguments give the same triangles).

Mesh them with :func:`torchfem.tetmesh.tetrahedralize`; the mesh size is chosen there.

Examples
--------
>>> from designs.shapeedit.shapes import opener
>>> part = opener()
>>> part.surface.is_watertight, round(part.features["x_neck_head"], 4)
(True, 0.0806)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from torchfem.errors import TorchFEMError

__all__ = ["Part", "bird", "opener"]

SEGMENTS = 96  # polygon segments per full circle of every round feature


@dataclass(frozen=True, eq=False)
class Part:
    """A solid part: its surface and the coordinates of its features.

    Attributes
    ----------
    name : what it is (``"opener"``, ``"bird"``).
    surface : closed, consistently oriented, outward-facing triangle mesh (metres).
    features : named coordinates (metres) and sizes that the loads, supports and domain
        set-up need; each function's docstring lists its keys.
    """

    name: str
    surface: object  # trimesh.Trimesh (imported lazily)
    features: dict

    @property
    def volume(self) -> float:
        """Enclosed volume (m³)."""
        return float(self.surface.volume)


def _manifold():
    try:
        import manifold3d
        import trimesh
    except ImportError:
        raise TorchFEMError(
            "shapeedit parts need manifold3d and trimesh; pip install 'torchfem-design[fab]'"
        ) from None
    return manifold3d, trimesh


def _to_trimesh(solid, trimesh):
    mesh = solid.to_mesh64()
    vertices = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(mesh.tri_verts, dtype=np.int64)
    surface = trimesh.Trimesh(vertices, faces, process=False)
    surface.merge_vertices()  # property seams would split vertices; positions decide
    return surface


def _positive(**values) -> None:
    for name, value in values.items():
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise TorchFEMError(f"{name} must be a positive length in metres, got {value!r}")


def opener(
    length: float = 0.12,
    thickness: float = 0.004,
    handle_width: float = 0.03,
    neck_width: float = 0.010,
    neck_length: float = 0.025,
    ring_outer_radius: float = 0.02,
    ring_inner_radius: float = 0.0125,
    fillet: float = 0.002,
) -> Part:
    """A flat bottle opener: a handle, a thin neck and a ring head, in the xy-plane.

    The handle is a rectangle from x = 0 (its end face, to be clamped) to the neck; the neck, a
    narrower rectangle ``neck_length`` long, runs to where it meets the ring; the ring (an
    annulus whose hole takes the bottle cap) ends at x = ``length``. Thickness is along z,
    centred on z = 0. The reentrant corners where the neck meets the handle and the ring are
    rounded with radius ``fillet`` (0 for sharp corners; the hole and the outer edges stay as
    they are). A load on the ring bends the neck, the weak part.

    Parameters
    ----------
    length : overall length along x (m).
    thickness : plate thickness along z (m).
    handle_width, neck_width : widths along y (m); the neck must be the narrower.
    neck_length : length of the neck's straight part, from the handle to the ring's outer
        circle (m).
    ring_outer_radius, ring_inner_radius : radii of the annulus (m).
    fillet : radius of the reentrant corners (m), less than half the neck's length.

    Returns
    -------
    Part with features ``x_clamp`` (0: the handle's end face), ``x_handle_neck``,
    ``x_neck_head`` (where the neck's edges meet the ring's outer circle), ``ring_centre``
    (x, y, z), ``ring_outer_radius``, ``ring_inner_radius``, ``thickness``, ``handle_width``,
    ``neck_width``, ``length``, ``fillet``.
    """
    _positive(
        length=length,
        thickness=thickness,
        handle_width=handle_width,
        neck_width=neck_width,
        neck_length=neck_length,
        ring_outer_radius=ring_outer_radius,
        ring_inner_radius=ring_inner_radius,
    )
    ro, ri, w = float(ring_outer_radius), float(ring_inner_radius), float(neck_width)
    if not ri < ro:
        raise TorchFEMError(f"ring_inner_radius {ri} must be less than ring_outer_radius {ro}")
    if not w < handle_width or not w < 2 * ro:
        raise TorchFEMError(
            f"neck_width {w} must be less than handle_width {handle_width} and the ring's outer "
            f"diameter {2 * ro}"
        )
    if not (isinstance(fillet, int | float) and 0 <= fillet < neck_length / 2):
        raise TorchFEMError(f"fillet must lie in [0, neck_length / 2), got {fillet!r}")
    cx = length - ro
    x_neck_head = cx - math.sqrt(ro**2 - (w / 2) ** 2)
    x_handle_neck = x_neck_head - neck_length
    if x_handle_neck <= 0:
        raise TorchFEMError(
            f"length {length} leaves no handle: the ring and neck take "
            f"{length - x_handle_neck:.4g} m"
        )
    m3d, trimesh = _manifold()
    cs = m3d.CrossSection
    handle = cs.square((x_handle_neck, handle_width)).translate((0.0, -handle_width / 2))
    # the neck runs into the annulus's material (to its mid-radius), clear of the hole
    neck_end = cx - (ri + ro) / 2
    neck = cs.square((neck_end - x_handle_neck, w)).translate((x_handle_neck, -w / 2))
    ring = (cs.circle(ro, SEGMENTS) - cs.circle(ri, SEGMENTS)).translate((cx, 0.0))
    outline = handle + neck + ring
    if fillet > 0:
        # a closing (grow, then shrink) rounds reentrant corners; taken only around the neck,
        # so the handle's clamped end and the ring's hole keep their polygon exactly
        closed = outline.offset(fillet, m3d.JoinType.Round, quality=SEGMENTS).offset(
            -fillet, m3d.JoinType.Round, quality=SEGMENTS
        )
        half = w / 2 + 3 * fillet
        near_neck = cs.square((x_neck_head - x_handle_neck + 2 * fillet, 2 * half)).translate(
            (x_handle_neck - fillet, -half)
        )
        outline = outline + (closed ^ near_neck)
    solid = m3d.Manifold.extrude(outline, thickness).translate((0.0, 0.0, -thickness / 2))
    features = {
        "x_clamp": 0.0,
        "x_handle_neck": x_handle_neck,
        "x_neck_head": x_neck_head,
        "ring_centre": (cx, 0.0, 0.0),
        "ring_outer_radius": ro,
        "ring_inner_radius": ri,
        "thickness": float(thickness),
        "handle_width": float(handle_width),
        "neck_width": w,
        "length": float(length),
        "fillet": float(fillet),
    }
    return Part("opener", _to_trimesh(solid, trimesh), features)


def bird(
    body_size: tuple[float, float, float] = (0.04, 0.025, 0.025),
    head_radius: float = 0.008,
    leg_radius: float = 0.002,
    leg_length: float = 0.03,
    leg_spacing: float = 0.012,
    base_size: tuple[float, float, float] = (0.05, 0.04, 0.004),
) -> Part:
    """A bird figure: an ellipsoid body and a head on two thin vertical legs on a base plate.

    The base plate's bottom face lies at z = 0 (to be clamped), centred on the z axis. Two
    cylindrical legs stand on it at x = 0, y = ±``leg_spacing`` / 2, each ``leg_length`` from the
    base's top face to the underside of the body (the cylinders reach into the plate and the
    body, so the union is one solid). The body is centred above the legs; the head, a sphere,
    sits at the body's front (+x) and top.

    Parameters
    ----------
    body_size : the body ellipsoid's extents along x, y, z (m).
    head_radius : radius of the head (m); 0 for no head.
    leg_radius, leg_length : of each leg (m); ``leg_length`` is its visible length.
    leg_spacing : distance between the legs' axes along y (m), less than the body's width.
    base_size : the base plate's extents along x, y, z (m).

    Returns
    -------
    Part with features ``base_top`` (z of the plate's top face), ``base_size``,
    ``leg_axes`` (two ``((x, y, z_start), (x, y, z_end))`` segments, from the base's top to the
    body's underside: the bones of a skeleton-based domain decomposition), ``leg_radius``,
    ``leg_length``, ``body_centre`` (x, y, z), ``body_radii`` (semi-axes), ``head_centre`` and
    ``head_radius`` (absent without a head).
    """
    a, b, c = (float(s) / 2 for s in body_size)
    bx, by, bz = (float(s) for s in base_size)
    _positive(
        body_x=a, body_y=b, body_z=c, leg_radius=leg_radius, leg_length=leg_length,
        leg_spacing=leg_spacing, base_x=bx, base_y=by, base_z=bz,
    )  # fmt: skip
    if not (isinstance(head_radius, int | float) and 0 <= head_radius < c):
        raise TorchFEMError(f"head_radius must lie in [0, body height / 2), got {head_radius!r}")
    yl = leg_spacing / 2
    if not yl + leg_radius < 0.8 * b:
        raise TorchFEMError(
            f"leg_spacing {leg_spacing} and leg_radius {leg_radius} put the legs outside the "
            f"body (width {2 * b})"
        )
    if not (yl + leg_radius < by / 2 and leg_radius < bx / 2):
        raise TorchFEMError(f"the legs do not fit on the base plate {base_size}")
    m3d, trimesh = _manifold()
    base_top = bz
    z_end = base_top + leg_length
    # the body's underside at the legs' axes lies on the leg tops
    zc = z_end + c * math.sqrt(1 - (yl / b) ** 2)
    body = m3d.Manifold.sphere(1.0, SEGMENTS).scale((a, b, c)).translate((0.0, 0.0, zc))
    base = m3d.Manifold.cube((bx, by, bz)).translate((-bx / 2, -by / 2, 0.0))
    # each cylinder reaches half the plate down and 3 leg radii into the body
    z0 = base_top - bz / 2
    z1 = z_end + 3 * leg_radius
    legs = [
        m3d.Manifold.cylinder(z1 - z0, leg_radius, quality=SEGMENTS // 2).translate((0.0, y, z0))
        for y in (-yl, yl)
    ]
    parts = [base, body, *legs]
    features = {
        "base_top": base_top,
        "base_size": (bx, by, bz),
        "leg_axes": tuple(((0.0, y, base_top), (0.0, y, z_end)) for y in (-yl, yl)),
        "leg_radius": float(leg_radius),
        "leg_length": float(leg_length),
        "body_centre": (0.0, 0.0, zc),
        "body_radii": (a, b, c),
    }
    if head_radius > 0:
        # on the body's surface at 40 degrees above its front, sunk by half its radius
        t = math.radians(40.0)
        hx, hz = (a - head_radius / 2) * math.cos(t), zc + (c - head_radius / 2) * math.sin(t)
        parts.append(m3d.Manifold.sphere(head_radius, SEGMENTS).translate((hx, 0.0, hz)))
        features["head_centre"] = (hx, 0.0, hz)
        features["head_radius"] = float(head_radius)
    solid = m3d.Manifold.batch_boolean(parts, m3d.OpType.Add)
    return Part("bird", _to_trimesh(solid, trimesh), features)
