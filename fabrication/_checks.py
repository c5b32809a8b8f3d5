"""Validity diagnostics for printable meshes (cheap properties that say what is wrong)."""

from __future__ import annotations

from torchfem.errors import TorchFEMError


def mesh_report(mesh) -> dict:
    """Diagnostics of a triangle mesh.

    Returns
    -------
    dict with ``watertight`` (every edge shared by exactly two faces), ``winding_consistent``
    (neighbouring faces agree on orientation), ``volume`` (signed, positive when the normals point
    outward), ``triangles``, ``vertices``, ``bodies`` (connected pieces), ``broken_faces`` (faces
    touching an open or non-manifold edge).
    """
    import trimesh

    broken = trimesh.repair.broken_faces(mesh)
    return {
        "watertight": bool(mesh.is_watertight),
        "winding_consistent": bool(mesh.is_winding_consistent),
        "volume": float(mesh.volume),
        "triangles": int(len(mesh.faces)),
        "vertices": int(len(mesh.vertices)),
        "bodies": int(mesh.body_count),
        "broken_faces": int(len(broken)),
    }


def require_printable(mesh) -> dict:
    """:func:`mesh_report`, raising :class:`TorchFEMError` unless the mesh is closed, consistently
    oriented and of positive volume."""
    report = mesh_report(mesh)
    if not (report["watertight"] and report["winding_consistent"] and report["volume"] > 0):
        raise TorchFEMError(
            "the mesh is not printable: "
            f"watertight={report['watertight']}, oriented={report['winding_consistent']}, "
            f"volume={report['volume']:.6g}, broken faces={report['broken_faces']}"
        )
    return report
