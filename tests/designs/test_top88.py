"""The MBB beam with top88's settings reproduces the 88-line code's iteration history.

The reference is benchmarks/top88_numpy.py, a line-by-line NumPy port of top88 (MATLAB layout:
column-wise node numbers, y rows from the top), run here side by side. Its full runs give
94 iterations / c = 203.1925 (sensitivity filter) and 127 iterations / c = 218.8032 (density
filter); the slow tests check ours against both the live port and these numbers.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

from designs.compliance import Settings, mbb, run

QUIET = Settings(progress=False, plot=False)

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from top88_numpy import top88  # noqa: E402

FT = {"sensitivity": 1, "density": 2}


def as_top88_layout(density):
    """Our [ix, iy] field (y up) in top88's (nely, nelx) layout (row 0 at the top)."""
    return np.flipud(density.T)


@pytest.mark.parametrize("filt", ["sensitivity", "density"])
def test_first_iterations_match_top88(filt):
    n = 25
    ours = run(mbb(60, 20, filter=filt).replace(max_iter=n), QUIET)
    x88, ref = top88(60, 20, 0.5, 3.0, 1.5, FT[filt], max_iter=n)
    np.testing.assert_allclose(ours.history["compliance"], ref["compliance"], rtol=1e-7)
    np.testing.assert_allclose(ours.history["change"], ref["change"], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(as_top88_layout(ours.density), x88, atol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize(
    "filt, iterations, compliance",
    [("sensitivity", 94, 203.1925), ("density", 127, 218.8032)],
)
def test_full_run_matches_top88(filt, iterations, compliance):
    ours = run(mbb(60, 20, filter=filt), QUIET)
    x88, ref = top88(60, 20, 0.5, 3.0, 1.5, FT[filt])
    assert ours.summary()["iterations"] == len(ref["compliance"]) == iterations
    assert ours.summary()["converged"]
    c = ours.summary()["compliance"]
    assert c == pytest.approx(ref["compliance"][-1], rel=1e-6)
    assert f"{c:.4f}" == f"{compliance:.4f}"
    np.testing.assert_allclose(as_top88_layout(ours.density), x88, atol=1e-5)
