"""The 3D cantilever with top3d's settings (Liu & Tovar 2014) reproduces top3d's history.

Reference: benchmarks/top3d_numpy.py, a line-by-line NumPy port of top3d (its node numbering:
column-wise in each z layer, y rows from the top). PARDISO replaces SuperLU in the port to keep
the 3D tests fast (the solver does not change the algorithm).
"""

import sys
from pathlib import Path

import numpy as np
import pytest

from designs.compliance import cantilever, run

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
    ours = run(cantilever(*shape), progress=False, max_iter=15, plot=False)
    x3d, ref = top3d(*shape, 0.3, 3.0, 1.5, maxloop=15, solve=pypardiso.spsolve)
    np.testing.assert_allclose(ours.history["compliance"], ref["compliance"], rtol=1e-7)
    np.testing.assert_allclose(as_top3d_layout(ours.density), x3d, atol=1e-6)


@pytest.mark.slow
def test_top3d_cantilever_60x20x4():
    """Measured (200 iterations each): the port stops at its 200-iteration cap with SuperLU
    (c = 2416.754) and with PARDISO (c = 2416.690); ours runs to the cap with SuperLU
    (c = 2416.719) and stops at 199 with PARDISO (c = 2416.748, change 0.00989 against the port's
    0.01023). The histories agree to 2e-11 over the first 40 iterations; from iteration ~45 the
    oscillating phase amplifies round-off, and the port against itself (SuperLU vs PARDISO)
    deviates by 1.8e-4, ours against it by 7.5e-4 (an earlier PARDISO run of ours stopped at
    198). So the iteration count is fixed only to within that round-off spread (±2), and the
    compliance to 4 significant digits."""
    ours = run(cantilever(60, 20, 4), progress=False, plot=False)
    x3d, ref = top3d(60, 20, 4, 0.3, 3.0, 1.5, solve=pypardiso.spsolve)
    assert abs(ours.summary["iterations"] - len(ref["compliance"])) <= 2
    c, c_ref = ours.summary["compliance"], ref["compliance"][-1]
    assert f"{c:.4g}" == f"{c_ref:.4g}"
    k = min(len(ref["compliance"]), ours.summary["iterations"])
    np.testing.assert_allclose(ours.history["compliance"][:40], ref["compliance"][:40], rtol=1e-9)
    np.testing.assert_allclose(ours.history["compliance"][:k], ref["compliance"][:k], rtol=1e-3)
