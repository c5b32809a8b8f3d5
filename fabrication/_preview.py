"""PNG previews: what will be made, before it is made."""

from __future__ import annotations

import io

import numpy as np

from torchfem.io import write_atomic

from ._optional import headless_vtk, require


def cut_preview_png(cut, path, dpi: int = 150) -> dict:
    """The cut paths (exteriors red, holes blue) over the density field (grey, in mm); removed
    loose pieces in orange."""
    require("matplotlib")
    from matplotlib.figure import Figure  # no pyplot: the user's backend stays as it is

    w, h = cut.size_mm
    fig = Figure(figsize=(7.0, max(7.0 * h / w, 1.5) + 1.0), layout="constrained")
    ax = fig.add_subplot()
    ax.imshow(
        cut.density.T,
        origin="lower",
        extent=(0, w, 0, h),
        cmap="Greys",
        vmin=0,
        vmax=1,
        interpolation="nearest",
    )
    removed = (cut.density > cut.threshold_level) & ~cut.solid
    if removed.any():  # loose pieces that will not be cut, in orange
        rgba = np.zeros((*removed.T.shape, 4))
        rgba[removed.T] = (1.0, 0.55, 0.0, 0.8)
        ax.imshow(rgba, origin="lower", extent=(0, w, 0, h), interpolation="nearest")
    for poly in cut.polygons.geoms:
        x, y = np.asarray(poly.exterior.coords).T
        ax.plot(x, y, color="tab:red", lw=0.9)
        for r in poly.interiors:
            x, y = np.asarray(r.coords).T
            ax.plot(x, y, color="tab:blue", lw=0.9)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    m = cut.measurements()
    ax.set_title(
        f"{m['contours']} contours, cut {m['cut_length_mm']:.0f} mm, area {m['area_mm2']:.0f} mm²",
        fontsize=9,
    )
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    write_atomic(path, buf.getvalue())
    return m


def mesh_preview_png(mesh, path, window_size=(800, 600)) -> dict:
    """An offscreen pyvista render of a triangle mesh (EGL, no display needed)."""
    pv = require("pyvista")
    require("matplotlib")
    import matplotlib.image  # imsave draws on a Figure of its own, without pyplot

    faces = np.hstack([np.full((len(mesh.faces), 1), 3), np.asarray(mesh.faces)]).ravel()
    poly = pv.PolyData(np.asarray(mesh.vertices, dtype=np.float64), faces)
    with headless_vtk():
        plotter = pv.Plotter(off_screen=True, window_size=list(window_size))
        try:
            plotter.add_mesh(poly, color="#c8d4e3", smooth_shading=True, specular=0.3)
            plotter.add_axes()
            plotter.view_isometric()
            plotter.set_background("white")
            img = plotter.screenshot(return_img=True)
        finally:
            plotter.close()
    buf = io.BytesIO()
    matplotlib.image.imsave(buf, img, format="png")
    write_atomic(path, buf.getvalue())
    return {"triangles": int(len(mesh.faces))}
