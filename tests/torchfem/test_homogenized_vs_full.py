"""Homogenized against full resolution (paper 003, Table 1) at reduced size: a bar of identical
cells with C_H per macro element against its voxel model, by benchmarks/bench_homogenized_vs_full.py
(which runs the paper's 8 × 2 × 2 bar of 16³ cells). Closed forms: an all-solid cell gives the
same model twice; a laminate in series stretched at ν = 0 has an exact end displacement."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from bench_homogenized_vs_full import compare, make_cell  # noqa: E402


def test_all_solid_cell_gives_identical_models():
    # 4 × 1 × 1 bar of 4³ solid cells, one macro H8 per voxel: the same mesh and material
    res = compare(np.ones((4, 4, 4)), (4, 1, 1), refine=4, void_E=1e-6)
    for c in res["cases"]:
        assert c.displacement_ratio < 1e-10, c
        assert abs(c.energy_difference) < 1e-10, c


def test_laminate_in_series_stretches_by_the_closed_form():
    # layers normal to the bar axis, soft (E = 0.1) then three solid (E = 1) per cell, ν = 0:
    # the uniaxial stress F/A is uniform and exact in H8, so both models stretch by
    # δ = F L <1/E> = 1 · 4 · (0.25 / 0.1 + 0.75 / 1) = 13, with energy ½ F δ = 6.5
    cell = np.zeros((4, 4, 4))
    cell[1:] = 1.0
    res = compare(cell, (4, 1, 1), refine=2, nu=0.0, void_E=0.1, force=1.0)
    stretch = res["cases"][0]
    assert stretch.energy_full == pytest.approx(6.5, rel=1e-10)
    assert stretch.energy_hom == pytest.approx(6.5, rel=1e-10)
    for sol in (res["full"], res["hom"]):
        end = sol.grid.nodes[:, 0] > 4 - 1e-9
        ux = sol.u[0, end, 0]
        assert float(ux.min()) == pytest.approx(13.0, rel=1e-10)
        assert float(ux.max()) == pytest.approx(13.0, rel=1e-10)
    # C_H along the layers' normal is the Reuss mean 1 / <1/E>
    assert float(res["C"][0, 0]) == pytest.approx(1 / 3.25, rel=1e-10)


# measured (4 × 1 × 1 bar of 8³ cells, 32 × 8 × 8 voxels, 2³ macro H8 per cell): case ->
# (mean displacement difference / mean displacement, (E_hom − E_full) / E_hom)
MEASURED = {
    "stretch": (0.109, -0.149),
    "bend": (0.280, 0.225),
    "shear": (0.032, -0.133),
}


def test_spherical_void_bar_stays_as_close_as_measured():
    res = compare(make_cell("sphere", 8, 0.45), (4, 1, 1), refine=2)
    for c in res["cases"]:
        d, e = MEASURED[c.case]
        assert c.displacement_ratio <= 1.05 * d, c
        assert abs(c.energy_difference) <= 1.05 * abs(e), c
        # and not better by chance either: the models and loads are deterministic
        assert c.displacement_ratio >= 0.9 * d, c
