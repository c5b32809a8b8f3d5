"""Verification problems against published and closed-form references: the numbers of
docs/verification.md, to the digits printed there."""

import math

import pytest

from torchfem import verification as v
from torchfem.modal import verification_frequencies


@pytest.mark.parametrize("n", sorted(v.COOK_Q4_PUBLISHED))
def test_cook_matches_pian_sumihara_q4(n):
    got = v.cook(n)["cook_uy_48_52"]["value"]
    assert got == pytest.approx(v.COOK_Q4_PUBLISHED[n], abs=6e-4)


def test_cook_32_is_the_page_value():
    r = v.cook(32)
    mid, top = r["cook_uy_48_52"], r["cook_uy_48_60"]
    assert mid["value"] == pytest.approx(23.818, abs=5e-4)
    assert mid["reference"] == 23.96
    assert mid["rel_error"] == pytest.approx(0.0059, abs=5e-5)  # the page's 0.59 %
    assert mid["value"] < v.COOK_REFERENCE  # Q4 converges from below (stiff)
    assert top["value"] == pytest.approx(24.837, abs=5e-4)


def test_cantilever_is_the_page_value_and_converges():
    # Timoshenko with Cowper's κ for the L = 10, 1 × 1, E = 1000, ν = 0.3 beam under P = 1
    nu = 0.3
    kappa = 10 * (1 + nu) / (12 + 11 * nu)
    ref = 10.0**3 / (3 * 1000.0 / 12) + 10.0 / (kappa * 1000.0 / (2 * (1 + nu)))
    assert ref == pytest.approx(4.0306, abs=5e-5)
    results = [v.cantilever(s)["cantilever_tip_uy"] for s in [(20, 2, 2), (40, 4, 4), (80, 8, 8)]]
    assert all(r["reference"] == pytest.approx(ref, rel=1e-14) for r in results)
    finest = results[-1]
    assert finest["value"] == pytest.approx(3.9646, abs=5e-5)
    assert finest["rel_error"] == pytest.approx(0.0164, abs=5e-5)  # the page's 1.64 %
    # fully integrated H8 is too stiff and converges from below
    errors = [r["rel_error"] for r in results]
    assert errors[0] > errors[1] > errors[2]
    assert all(r["value"] < ref for r in results)


def euler_bernoulli(order, L=10.0, E=1000.0, rho=1.0, a=1.0):
    """Clamped-free bending frequency (Hz): βL the order-th root of cos βL cosh βL = −1."""
    from scipy.optimize import brentq

    beta_l = brentq(
        lambda t: math.cos(t) * math.cosh(t) + 1, (order - 0.5) * math.pi - 1, order * math.pi
    )
    return beta_l**2 / (2 * math.pi * L**2) * math.sqrt(E * a**4 / 12 / (rho * a * a))


def square_torsion_constant(terms=50):
    """Saint-Venant's J of a unit square: (1/3)(1 − (192/π⁵) Σ_odd n tanh(nπ/2)/n⁵) ≈ 0.1406."""
    s = sum(math.tanh(n * math.pi / 2) / n**5 for n in range(1, 2 * terms, 2))
    return (1 - 192 / math.pi**5 * s) / 3


# docs/verification.md, natural frequencies of the 40×4×4 cantilever (Hz)
PAGE_FREQUENCIES = [
    ("bending 1", 0.051882, 0.051083),
    ("bending 1", 0.051882, 0.051083),
    ("bending 2", 0.311696, 0.320135),
    ("bending 2", 0.311696, 0.320135),
    ("torsion 1", 0.462823, 0.450284),
    ("axial 1", 0.793688, 0.790569),
]


def test_frequency_table_is_the_page_table():
    G = 1000.0 / (2 * 1.3)
    references = [
        euler_bernoulli(1),  # βL = 1.8751
        euler_bernoulli(1),
        euler_bernoulli(2),  # βL = 4.6941
        euler_bernoulli(2),
        math.sqrt(G * square_torsion_constant() / (1 / 6)) / 40,  # Saint-Venant, I_p = a⁴/6
        math.sqrt(1000.0) / 40,  # axial rod
    ]
    r = verification_frequencies((40, 4, 4))
    assert list(r) == [f"frequency_{i}" for i in range(1, 7)]
    for entry, (kind, value, reference), closed in zip(
        r.values(), PAGE_FREQUENCIES, references, strict=True
    ):
        assert entry["mode"] == kind
        assert entry["value"] == pytest.approx(value, abs=5.1e-7)
        assert entry["reference"] == pytest.approx(reference, abs=5.1e-7)
        assert closed == pytest.approx(reference, abs=5.1e-7)


# docs/verification.md, relative errors under refinement: bending 1, bending 2, torsion, axial
PAGE_REFINEMENT = {
    (20, 2, 2): (6.65, 2.67, 8.91, 0.58),
    (40, 4, 4): (1.56, -2.64, 2.78, 0.39),
    (60, 6, 6): (0.55, -3.70, 1.39, 0.34),
    (80, 8, 8): (0.18, -4.09, 0.87, 0.32),
}


@pytest.mark.slow
@pytest.mark.parametrize("shape", sorted(PAGE_REFINEMENT))
def test_frequency_refinement_table_is_the_page_table(shape):
    r = list(verification_frequencies(shape).values())
    signed = [100 * (e["value"] - e["reference"]) / e["reference"] for e in r]
    got = (signed[0], signed[2], signed[4], signed[5])  # one of each y/z pair
    assert [e["mode"] for e in r] == [kind for kind, _, _ in PAGE_FREQUENCIES]
    assert got == pytest.approx(PAGE_REFINEMENT[shape], abs=5.1e-3)
