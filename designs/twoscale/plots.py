"""The gamut plot of a microstructure database (Zhu et al. 2017, Figs. 3 and 6), through
matplotlib's object API (no backend, no global state)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

__all__ = ["extreme_cells", "gamut_figure", "gamut_png", "hashin_shtrikman_upper"]


def hashin_shtrikman_upper(f, E: float = 1.0, nu: float = 0.3, soft: float = 0.0):
    """2D Hashin–Shtrikman upper bounds (bulk κ, shear μ) of two well-ordered isotropic phases
    of one Poisson ratio (plane stress: κ = E/(2(1−ν)), μ = E/(2(1+ν))), stiff fraction ``f``.

    Examples
    --------
    >>> k, m = hashin_shtrikman_upper(1.0)
    >>> round(float(k), 12), round(float(m), 12)   # all stiff phase
    (0.714285714286, 0.384615384615)
    """
    f = np.asarray(f, dtype=np.float64)
    k1, m1 = E / (2 * (1 - nu)), E / (2 * (1 + nu))
    k2, m2 = soft / (2 * (1 - nu)), soft / (2 * (1 + nu))
    kappa = k1 + (1 - f) / (1 / (k2 - k1) + f / (k1 + m1))
    mu = m1 + (1 - f) / (1 / (m2 - m1) + f * (k1 + 2 * m1) / (2 * m1 * (k1 + m1)))
    return kappa, mu


def extreme_cells(database, n: int = 6) -> list[tuple[str, int]]:
    """(label, index) of cells on the edge of the gamut: the lowest and the highest Poisson
    ratio, the stiffest for its density (E against the isotropic Hashin–Shtrikman E), the
    lightest, and the most anisotropic both ways (Zener ratio 2G(1+ν)/E least and greatest)."""
    p = np.asarray(database.properties)
    rho, E, nu, G = p.T
    kappa, mu = hashin_shtrikman_upper(rho, database.materials[1], database.nu,
                                       database.materials[0])  # fmt: skip
    zener = 2 * G * (1 + nu) / E
    picks = [
        ("lowest ν", int(np.argmin(nu))),
        ("highest ν", int(np.argmax(nu))),
        ("stiffest for ρ", int(np.argmax(E * (kappa + mu) / (4 * kappa * mu)))),
        ("lightest", int(np.argmin(rho))),
        ("Zener ratio least", int(np.argmin(zener))),
        ("Zener ratio greatest", int(np.argmax(zener))),
    ]
    return picks[:n]


def gamut_figure(database, gamut=None, *, width: float = 10.0, density: float = 0.6):
    """A matplotlib Figure like the paper's Figs. 3, 6 and 7: E against ν coloured by density
    (the projection of the gamut), E against density with the SIMP law ρ³ and the isotropic
    Hashin–Shtrikman upper bound on E, the gamut SDF's slice ``Φ ≤ 0`` at one density (some G)
    with the cells near that density, and a row of cells on the gamut's edge."""
    from matplotlib.figure import Figure

    p = np.asarray(database.properties)
    rho, E, nu = p[:, 0], p[:, 1], p[:, 2]
    order = np.argsort(rho)
    fig = Figure(figsize=(width, width * 0.7), layout="constrained")
    top, bottom = fig.subfigures(2, 1, height_ratios=[2.4, 1])
    a, b, c = top.subplots(1, 3)
    picks = extreme_cells(database)
    sc = a.scatter(nu[order], E[order], c=rho[order], s=3, cmap="viridis", vmin=0, vmax=1,
                   linewidths=0)  # fmt: skip
    for k, (_, i) in enumerate(picks):
        a.annotate(str(k + 1), (nu[i], E[i]), fontsize=11, color="C3", weight="bold")
    a.set_xlabel("Poisson's ratio ν")
    a.set_ylabel("Young's modulus E / E₀")
    a.set_title(f"{len(p):,} cells of {database.resolution}² voxels", fontsize=11)
    top.colorbar(sc, ax=a, label="density ρ")
    b.scatter(rho, E, s=3, c="0.35", linewidths=0, label="database cells")
    f = np.linspace(0, 1, 101)
    soft, stiff = database.materials
    kappa, mu = hashin_shtrikman_upper(f, stiff, database.nu, soft)
    b.plot(f, 4 * kappa * mu / (kappa + mu), "C3", lw=1.2, label="HS upper bound (isotropic E)")
    b.plot(f, f**3, "C0--", lw=1.2, label="SIMP E = ρ³")
    b.set_xlabel("density ρ")
    b.set_ylabel("Young's modulus E / E₀")
    b.legend(fontsize=9, loc="upper left")
    b.set_xlim(0, 1)
    b.set_ylim(0, 1.02 * stiff)
    if gamut is not None:
        _sdf_slice(c, database, gamut, density)
    else:
        c.set_axis_off()
    cells = bottom.subplots(1, len(picks))
    for k, (ax, (label, i)) in enumerate(zip(np.atleast_1d(cells), picks, strict=True)):
        tile = np.tile(database.voxels[i], (2, 2))  # 2 × 2 periods
        ax.imshow(tile.T, origin="lower", cmap="gray_r", vmin=0, vmax=1, interpolation="nearest")
        ax.set_title(f"{k + 1}: {label}\nρ={rho[i]:.2f} E={E[i]:.3f} ν={nu[i]:.2f}", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    return fig


def _sdf_slice(ax, database, gamut, density):
    """Φ ≤ 0 in the (ν, E) plane at ``density``: the least Φ over the G axis."""
    import torch

    lo, hi = gamut.lower.numpy(), gamut.upper.numpy()
    nus = np.linspace(lo[2], hi[2], 160)
    Es = np.linspace(lo[1], hi[1], 160)
    Gs = np.linspace(lo[3], hi[3], 24)
    N, EE, GG = np.meshgrid(nus, Es, Gs, indexing="ij")
    q = np.stack([np.full(N.size, density), EE.ravel(), N.ravel(), GG.ravel()], axis=1)
    with torch.no_grad():
        phi = gamut.phi(torch.as_tensor(q)).numpy().reshape(N.shape).min(axis=2)
    ax.contourf(nus, Es, phi.T, levels=[phi.min() - 1, 0], colors=["#c6dbef"])
    ax.contour(nus, Es, phi.T, levels=[0], colors="C0", linewidths=1)
    p = np.asarray(database.properties)
    near = np.abs(p[:, 0] - density) < 0.03
    ax.scatter(p[near, 2], p[near, 1], s=5, c="k", linewidths=0)
    ax.set_xlabel("Poisson's ratio ν")
    ax.set_ylabel("Young's modulus E / E₀")
    ax.set_title(f"SDF: Φ ≤ 0 at ρ = {density:g} (some G)\n"
                 f"dots: cells with |ρ − {density:g}| < 0.03", fontsize=10)  # fmt: skip


def gamut_png(database, path, gamut=None, *, dpi: int = 100) -> Path:
    """Write :func:`gamut_figure` as a PNG at ``path`` (atomically); the path."""
    from matplotlib import rc_context

    from torchfem.io import write_atomic

    buf = io.BytesIO()
    with rc_context({"font.size": 11}):  # legible at the width a docs page shows it
        gamut_figure(database, gamut).savefig(buf, format="png", dpi=dpi)
    return write_atomic(path, buf.getvalue())
