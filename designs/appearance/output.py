"""Pictures of appearance results, as PNG bytes through matplotlib's object API (no backend is
switched): the 2D panel (exemplar | C_opt shape | result) and the planes' panel (both planks
of the C_opt shape and of the result, and a 3D voxel view)."""

from __future__ import annotations

import io

__all__ = ["panel_png", "planes_png"]


def _png(fig, dpi: int) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def _show(ax, img, title: str) -> None:
    ax.imshow(img.T, origin="lower", cmap="Greys", vmin=0, vmax=1, interpolation="nearest")
    ax.set_title(title, fontsize=8)
    ax.set_xticks([])
    ax.set_yticks([])


def panel_png(res, *, dpi: int = 120) -> bytes:
    """Exemplar | C_opt shape | final shape (solid black), with C / C_opt and the appearance
    energies in the titles, of an :class:`~designs.appearance.AppearanceResult`."""
    from matplotlib.figure import Figure

    nx, ny = res.density.shape
    ex = res.exemplar
    fig = Figure(figsize=(3 + 6 * nx / max(ny, 1) * 0.5, 3.0), layout="constrained")
    axes = fig.subplots(1, 3, width_ratios=[ex.shape[0] / ex.shape[1], nx / ny, nx / ny])
    panels = [
        (ex, "exemplar"),
        (res.density_c_opt, f"C_opt shape\nA = {res.appearance_energy_c_opt:.4g}"),
        (
            res.density,
            f"α = {res.settings.alpha:g}: C/C_opt = {res.compliance_ratio:.3f}\n"
            f"A = {res.appearance_energy:.4g}",
        ),
    ]
    for ax, (img, title) in zip(axes, panels, strict=True):
        _show(ax, img, title)
    return _png(fig, dpi)


def planes_png(res, *, dpi: int = 120) -> bytes:
    """Both planks' C_opt images, both planks' results (plank A | plank B, the shared column
    marked), and a 3D voxel view of the result (cells with density > 0.5), of a
    :class:`~designs.appearance.PlanesResult`."""
    from matplotlib.figure import Figure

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
        _show(ax, img, title)
        ax.axvline(m - 0.5, color="tab:red", lw=0.6)
        ax.axvline(m + 0.5, color="tab:red", lw=0.6)
    ax = fig.add_subplot(gs[0, 4], projection="3d")
    ax.voxels(res.field3d > 0.5, facecolors="0.55", edgecolor="0.25", linewidth=0.2)
    ax.set_box_aspect((n, n, h), zoom=1.6)
    ax.view_init(elev=22, azim=-55)
    ax.set_axis_off()
    ax.set_title("3D (ρ > 0.5)", fontsize=8)
    return _png(fig, dpi)
