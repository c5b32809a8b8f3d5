"""The 3D cantilever with top3d's settings (Liu & Tovar 2014) reproduces top3d's history.

Reference: benchmarks/top3d_numpy.py, a line-by-line NumPy port of top3d (its node numbering:
column-wise in each z layer, y rows from the top). PARDISO replaces SuperLU in the port to keep
the 3D tests fast (the solver does not change the algorithm).
"""

import sys
from pathlib import Path

import numpy as np
import pytest

from designs.compliance import Settings, cantilever, run

QUIET = Settings(progress=False, plot=False)

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from top3d_numpy import top3d  # noqa: E402

pypardiso = pytest.importorskip("pypardiso")


def as_top3d_layout(density):
    """Our [ix, iy, iz] field in top3d's (nely, nelx, nelz) layout (row 0 at the top)."""
    return np.flip(density.transpose(1, 0, 2), axis=0)


def test_top3d_element_matches_ours():
    import torch
    from top3d_numpy import lk_H8

    from torchfem import Elasticity, Grid, Isotropic

    model = Elasticity(Grid((1, 1, 1)), Isotropic(E=1.0, nu=0.3))
    np.testing.assert_allclose(model.element_stiffness(torch.ones(1))[0], lk_H8(0.3), atol=1e-14)


def test_small_cantilever_matches_top3d():
    shape = (16, 6, 3)
    ours = run(cantilever(*shape).replace(max_iter=15), QUIET)
    x3d, ref = top3d(*shape, 0.3, 3.0, 1.5, maxloop=15, solve=pypardiso.spsolve)
    np.testing.assert_allclose(ours.history["compliance"], ref["compliance"], rtol=1e-7)
    np.testing.assert_allclose(as_top3d_layout(ours.density), x3d, atol=1e-6)


@pytest.mark.slow
def test_top3d_cantilever_60x20x4():
    """The first 40 iterations agree to round-off (1.1e-11 relative measured). From iteration ~45
    the oscillating late phase amplifies round-off, so where it stops, and at which compliance,
    follows the BLAS/MKL release and the assembly's summation order. Measured (ours / the port,
    both PARDISO): 199 / 200 iterations with MKL 2025; 156 / 134 and 200 / 134 with MKL 2026.2,
    final compliances 2412.3-2418.1 (0.25 % apart). So the test holds what does not depend on
    round-off: the early history, the whole history to 1 % (0.38 % measured), the final
    compliance to 0.5 % and the same thresholded design (0.7-1 % of cells differ, measured)."""
    ours = run(cantilever(60, 20, 4), QUIET)
    x3d, ref = top3d(60, 20, 4, 0.3, 3.0, 1.5, solve=pypardiso.spsolve)
    history, ref_history = ours.history["compliance"], ref["compliance"]
    np.testing.assert_allclose(history[:40], ref_history[:40], rtol=1e-9)
    k = min(len(history), len(ref_history))
    np.testing.assert_allclose(history[:k], ref_history[:k], rtol=1e-2)
    assert ours.summary()["compliance"] == pytest.approx(ref_history[-1], rel=5e-3)
    ours_x = as_top3d_layout(ours.density)
    assert np.mean((ours_x > 0.5) != (x3d > 0.5)) <= 0.03
    assert np.mean(np.abs(ours_x - x3d)) <= 0.03
