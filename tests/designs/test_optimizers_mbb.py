"""MMA and GCMMA against OC on the MBB beam (top88 settings).

Measured (60 × 20, move 0.2): with the sensitivity filter OC gives 203.1925 (94 iterations) and
MMA 203.15 (78); with the density filter OC stops at 218.80 (127 iterations; 218.26 after 400
iterations at tol 1e-3), while MMA (210.66) and GCMMA (210.67) find a design 3.7 % stiffer. GCMMA
refuses the sensitivity filter, whose modified gradients its conservative inner loop cannot use.
"""

import pytest

from designs.compliance import Settings, mbb, run

QUIET = Settings(progress=False, plot=False)


def test_mma_small_mbb_respects_volume():
    # MMA converges in 62 iterations here (226.42 against OC's 225.52); 30 were not enough.
    r = run(mbb(30, 10, optimizer="mma").replace(max_iter=100), QUIET)
    assert max(r.history["volume_fraction"][5:]) <= 0.5 + 1e-4
    oc = run(mbb(30, 10), QUIET)
    assert r.history["compliance"][-1] == pytest.approx(oc.summary()["compliance"], rel=0.01)


def test_gcmma_needs_true_gradients():
    from torchfem import TorchFEMError

    with pytest.raises(TorchFEMError, match="GCMMA needs true gradients"):
        mbb(optimizer="gcmma", filter="sensitivity")


@pytest.mark.slow
def test_mma_matches_oc_sensitivity_filter():
    oc = run(mbb(60, 20), QUIET)
    mma = run(mbb(60, 20, optimizer="mma", max_iter=300), QUIET)
    assert oc.summary()["compliance"] == pytest.approx(203.1925, abs=1e-4)
    assert mma.summary()["compliance"] == pytest.approx(oc.summary()["compliance"], rel=0.01)
    assert abs(mma.history["volume_fraction"][-1] - 0.5) <= 1e-4


@pytest.mark.slow
def test_mma_and_gcmma_density_filter():
    oc = run(mbb(60, 20, filter="density"), QUIET)
    res = {
        name: run(mbb(60, 20, filter="density", optimizer=name, max_iter=300), QUIET)
        for name in ("mma", "gcmma")
    }
    c_mma, c_gcmma = (res[k].summary()["compliance"] for k in ("mma", "gcmma"))
    assert c_gcmma == pytest.approx(c_mma, rel=0.01)
    # both reach a stiffer local optimum than OC's (not within 1 % of it: 3.7 % lower)
    assert max(c_mma, c_gcmma) < oc.summary()["compliance"]
    for r in res.values():
        assert r.history["volume_fraction"][-1] <= 0.5 + 1e-4
