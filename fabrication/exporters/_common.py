"""Shared helpers of the writers: turning flat parts into meshes when a 3D format is asked."""

from __future__ import annotations

from torchfem.errors import TorchFEMError


def as_mesh(obj, thickness_mm: float = 3.0):
    """A trimesh for ``obj``: the mesh itself, or the extruded plate of cut paths."""
    import trimesh

    from .._laser import CutPaths

    if isinstance(obj, trimesh.Trimesh):
        return obj
    if isinstance(obj, CutPaths):
        from .._plate import plate_mesh

        return plate_mesh(obj, thickness_mm)
    raise TorchFEMError(f"cannot write a {type(obj).__name__} as a mesh")


def as_cut_paths(obj, fmt: str):
    from .._laser import CutPaths

    if not isinstance(obj, CutPaths):
        raise TorchFEMError(f"{fmt} holds 2D cut paths; got a {type(obj).__name__}")
    return obj
