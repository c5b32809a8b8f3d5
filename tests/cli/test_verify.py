"""``torchfem verify``: the verification problems through the console script, their references
recomputed here from the closed forms and published values, and the numbers of
docs/verification.md."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from cli.main import main

TORCHFEM = Path(sys.executable).with_name("torchfem")

# The verification cantilever: L = 10, a 1 x 1 section, E = 1000, nu = 0.3, rho = 1.
L, E, NU, RHO = 10.0, 1000.0, 0.3, 1.0
I, A, IP = 1 / 12, 1.0, 1 / 6
G = E / (2 * (1 + NU))
KAPPA = 10 * (1 + NU) / (12 + 11 * NU)  # Cowper's shear coefficient of a rectangle
BETA_L = {1: 1.875104069, 2: 4.694091133}  # clamped-free Euler-Bernoulli roots
J = 0.140577  # Saint-Venant torsion constant of the unit square (Timoshenko & Goodier)


def _bending(n):
    return BETA_L[n] ** 2 / (2 * math.pi * L**2) * math.sqrt(E * I / (RHO * A))


REFERENCES = {
    "cook_uy_48_52": 23.96,  # Pian & Sumihara (1984), the converged value of their table
    "cantilever_tip_uy": L**3 / (3 * E * I) + L / (KAPPA * G * A),  # Timoshenko, P = 1
    "frequency_1": _bending(1),
    "frequency_2": _bending(1),
    "frequency_3": _bending(2),
    "frequency_4": _bending(2),
    "frequency_5": 1 / (4 * L) * math.sqrt(G * J / (RHO * IP)),
    "frequency_6": 1 / (4 * L) * math.sqrt(E / RHO),
    # NAFEMS LE1 (Davies, Fenner & Lewis), the published sigma_yy at D in MPa
    **{f"le1_syy_D_{m}": 92.7 for m in ("average", "extrapolate", "spr")},
}
# What docs/verification.md shows for each, as printed there.
DOCS = {
    "cook_uy_48_52": "23.818",
    "cook_uy_48_60": "24.8366",
    "cantilever_tip_uy": "3.9646",
    "frequency_1": "0.051882",
    "frequency_2": "0.051882",
    "frequency_3": "0.311696",
    "frequency_4": "0.311696",
    "frequency_5": "0.462823",
    "frequency_6": "0.793688",
    "le1_syy_D_average": "85.295",
    "le1_syy_D_extrapolate": "93.888",
    "le1_syy_D_spr": "92.709",
}


@pytest.fixture(scope="module")
def verified():
    proc = subprocess.run(
        [str(TORCHFEM), "verify", "--json"], capture_output=True, text=True, timeout=600
    )
    return proc


def _entries(results):
    return {name: r for group in results.values() for name, r in group.items()}


def test_json_is_one_object_and_exit_0(verified):
    assert verified.returncode == 0, verified.stderr[-2000:]
    assert verified.stderr == ""
    assert len(verified.stdout.splitlines()) == 1
    results = json.loads(verified.stdout)
    assert sorted(results) == ["cantilever", "cook", "frequencies", "le1"]
    assert sorted(_entries(results)) == sorted(DOCS)


def test_references_are_the_closed_forms(verified):
    entries = _entries(json.loads(verified.stdout))
    for name, reference in REFERENCES.items():
        r = entries[name]
        assert r["reference"] == pytest.approx(reference, rel=2e-5), name
        assert r["rel_error"] == pytest.approx(
            abs(r["value"] - r["reference"]) / r["reference"], rel=1e-12
        )
    assert entries["cook_uy_48_60"]["reference"] is None  # no published value at the corner
    modes = [entries[f"frequency_{i}"]["mode"] for i in range(1, 7)]
    assert modes == ["bending 1"] * 2 + ["bending 2"] * 2 + ["torsion 1", "axial 1"]


def test_values_are_the_documented_ones(verified):
    """The FE answers themselves, held to the digits docs/verification.md prints: a change of
    element, quadrature, load or boundary condition moves them."""
    entries = _entries(json.loads(verified.stdout))
    for name, printed in DOCS.items():
        half_digit = 0.5 * 10.0 ** -len(printed.split(".")[1])
        assert entries[name]["value"] == pytest.approx(float(printed), abs=half_digit), name
    # the y/z bending pairs of the square section are one frequency each
    assert entries["frequency_1"]["value"] == pytest.approx(entries["frequency_2"]["value"])
    assert entries["frequency_3"]["value"] == pytest.approx(entries["frequency_4"]["value"])


def test_human_table_prints_the_same_numbers(verified, capsys):
    assert main(["verify"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["problem", "value", "reference", "rel.", "error"]
    entries = _entries(json.loads(verified.stdout))
    assert len(lines) == 1 + len(entries)
    for line in lines[1:]:
        name, value, reference, error = line.split()
        r = entries[name]
        assert float(value) == pytest.approx(r["value"], rel=1e-5)
        if r["reference"] is None:
            assert reference == error == "—"
        else:
            assert float(reference) == pytest.approx(r["reference"], rel=1e-5)
            assert float(error.rstrip("%")) == pytest.approx(100 * r["rel_error"], abs=0.006)
