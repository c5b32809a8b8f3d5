"""The multigrid smoother: a Chebyshev polynomial in ``diag⁻¹ A`` on one level, with spectral
bounds from a few Lanczos steps."""

from __future__ import annotations

import numpy as np
import torch

from .hierarchy import GridLevel

__all__ = ["chebyshev_bounds", "chebyshev_smooth"]


def chebyshev_bounds(lvl: GridLevel, dtype, steps: int = 12) -> tuple[float, float]:
    """Bounds on the spectrum of diag⁻¹A for the smoother, from Lanczos on
    diag^-½ A diag^-½ (Ritz values approach the largest eigenvalue from below, hence the 10 %
    margin; the lower bound is a tenth of the upper, the part of the spectrum smoothed)."""
    g = torch.Generator(device="cpu").manual_seed(0)
    # in the layout of the level's vectors (inv_diag's shape, one column)
    v = torch.rand(lvl.inv_diag.shape, generator=g, dtype=dtype).to(lvl.active.device)
    v = v[..., None] * lvl.active[..., None]
    sq = lvl.inv_diag.sqrt()[..., None]
    v = v / torch.linalg.vector_norm(v)
    alphas, betas = [], []
    v_prev, beta = torch.zeros_like(v), 0.0
    for _ in range(min(steps, int(lvl.active.sum()))):
        w = sq * lvl.apply(sq * v)
        alpha = float((w * v).sum())
        w = w - alpha * v - beta * v_prev
        alphas.append(alpha)
        beta = float(torch.linalg.vector_norm(w))
        if beta < 1e-12 * abs(alpha):
            break
        betas.append(beta)
        v_prev, v = v, w / beta
    k = len(alphas)
    T = np.diag(alphas) + np.diag(betas[: k - 1], 1) + np.diag(betas[: k - 1], -1)
    lmax = float(np.linalg.eigvalsh(T).max()) * 1.1
    return 0.1 * lmax, lmax


def chebyshev_smooth(
    lvl: GridLevel, b: torch.Tensor, x: torch.Tensor | None, degree: int
) -> torch.Tensor:
    """Chebyshev iteration of ``degree`` steps on A x = b from ``x`` (zero when None),
    preconditioned by the diagonal, over the level's ``bounds``."""
    lo, hi = lvl.bounds
    theta, delta = 0.5 * (hi + lo), 0.5 * (hi - lo)
    sigma = theta / delta
    rho = 1.0 / sigma
    r = b.clone() if x is None else b - lvl.apply(x)
    d = (lvl.inv_diag[..., None] * r) / theta
    x = d if x is None else x + d
    for _ in range(degree - 1):
        r = r - lvl.apply(d)
        rho_new = 1.0 / (2.0 * sigma - rho)
        d = (rho_new * rho) * d + (2.0 * rho_new / delta) * (lvl.inv_diag[..., None] * r)
        rho = rho_new
        x = x + d
    return x
