"""Verification problems against published and closed-form references."""

import pytest

from torchfem import verification as v


@pytest.mark.parametrize("n", sorted(v.COOK_Q4_PUBLISHED))
def test_cook_matches_pian_sumihara_q4(n):
    got = v.cook(n)["cook_uy_48_52"]["value"]
    assert got == pytest.approx(v.COOK_Q4_PUBLISHED[n], abs=6e-4)


def test_cook_32_converges_towards_reference():
    r = v.cook(32)["cook_uy_48_52"]
    assert r["rel_error"] < 0.01
    assert r["value"] < v.COOK_REFERENCE  # Q4 converges from below (stiff)


def test_cantilever_within_two_percent_of_timoshenko_and_converges():
    errors = [
        v.cantilever(s)["cantilever_tip_uy"]["rel_error"]
        for s in [(20, 2, 2), (40, 4, 4), (80, 8, 8)]
    ]
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 0.02
