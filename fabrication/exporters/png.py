"""PNG previews: cut paths over the density (2D) or a rendered mesh (3D)."""

from __future__ import annotations

from torchfem.errors import TorchFEMError

from . import register_exporter


@register_exporter(".png")
def write_png(obj, path, **_) -> dict:
    import trimesh

    from .._laser import CutPaths
    from .._preview import cut_preview_png, mesh_preview_png

    if isinstance(obj, CutPaths):
        return cut_preview_png(obj, path)
    if isinstance(obj, trimesh.Trimesh):
        return mesh_preview_png(obj, path)
    raise TorchFEMError(f"cannot preview a {type(obj).__name__}")
