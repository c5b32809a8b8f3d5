"""The gamut plot of a microstructure database (Zhu et al. 2017, Figs. 3 and 6), through
matplotlib's object API (no backend, no global state)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

__all__ = ["gamut_figure", "gamut_png", "hashin_shtrikman_upper"]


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


def gamut_figure(database, *, width: float = 9.0):
    """A matplotlib Figure: E against ν coloured by density (the paper's projection), and E
    against density with the SIMP law ρ³ and the Hashin–Shtrikman upper bound on E."""
    from matplotlib.figure import Figure

    p = np.asarray(database.properties)
    rho, E, nu = p[:, 0], p[:, 1], p[:, 2]
    order = np.argsort(rho)
    fig = Figure(figsize=(width, width * 0.42), layout="constrained")
    a, b = fig.subplots(1, 2)
    sc = a.scatter(nu[order], E[order], c=rho[order], s=3, cmap="viridis", vmin=0, vmax=1,
                   linewidths=0)  # fmt: skip
    a.set_xlabel("Poisson's ratio ν")
    a.set_ylabel("Young's modulus E / E₀")
    a.set_title(f"{len(p):,} cells, {database.resolution}² voxels", fontsize=10)
    fig.colorbar(sc, ax=a, label="density ρ")
    b.scatter(rho, E, s=3, c="0.35", linewidths=0, label="database cells")
    f = np.linspace(0, 1, 101)
    soft, stiff = database.materials
    kappa, mu = hashin_shtrikman_upper(f, stiff, database.nu, soft)
    b.plot(f, 4 * kappa * mu / (kappa + mu), "C3", lw=1.2, label="Hashin–Shtrikman upper E")
    b.plot(f, f**3, "C0--", lw=1.2, label="SIMP E = ρ³")
    b.set_xlabel("density ρ")
    b.set_ylabel("Young's modulus E / E₀")
    b.legend(fontsize=8, loc="upper left")
    b.set_xlim(0, 1)
    b.set_ylim(0, 1.02 * stiff)
    return fig


def gamut_png(database, path, *, dpi: int = 110) -> Path:
    """Write :func:`gamut_figure` as a PNG at ``path`` (atomically); the path."""
    from torchfem.io import write_atomic

    buf = io.BytesIO()
    gamut_figure(database).savefig(buf, format="png", dpi=dpi)
    return write_atomic(path, buf.getvalue())
