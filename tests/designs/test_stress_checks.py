"""The two fresh-solve checks of a stress design against a closed form: a straight bar under
uniform tension carries σ = E ε. Drawn at an angle to the grid, its thresholded voxels read
24–30 % more (the staircase), its smooth outline (ersatz fractions) within 5 %."""

import math

import pytest
import torch

from designs.domain import DesignDomain
from designs.stress import contour_stress, thresholded_stress
from torchfem import Elasticity, Grid, Isotropic

WIDTH, LENGTH, STRAIN = 8.0, 120.0, 1e-3


def bar(angle_deg: float):
    """A bar of WIDTH cells along direction ``angle_deg`` through the grid's centre, its ends
    stretched by STRAIN along the axis, as a cell-centred density whose 0.5 level is the bar's
    edge (linear in the distance from it over 4 cells, as a filtered design's edge is, so
    bilinear interpolation keeps that edge)."""
    a = math.radians(angle_deg)
    t = torch.tensor([math.cos(a), math.sin(a)], dtype=torch.float64)
    n = torch.stack([-t[1], t[0]])
    shape = [int(LENGTH * abs(v) + 2 * WIDTH + 4) for v in t.tolist()]
    grid = Grid(shape, dtype=torch.float64)
    centre = torch.tensor(shape, dtype=torch.float64) / 2
    rel = grid.centroids() - centre
    along, across = rel @ t, rel @ n
    density = (0.5 + (WIDTH / 2 - across.abs()) / 4).clamp(0, 1)
    density = torch.where(along.abs() <= LENGTH / 2, density, 0.0)
    el = Elasticity(grid, Isotropic(E=1.0, nu=0.3))
    node_rel = grid.nodes - centre
    s, d = node_rel @ t, node_rel @ n
    ends = (d.abs() <= WIDTH / 2 + 1) & (s.abs() >= 0.4 * LENGTH) & (s.abs() <= LENGTH / 2 + 1)
    idx = torch.nonzero(ends).reshape(-1)
    el.fix(idx, value=STRAIN * s[idx, None] * t[None, :])
    middle = along.abs() <= 0.25 * LENGTH
    return DesignDomain(el, E_min=1e-9), density, middle


def peak_over_closed_form(check: dict, middle: torch.Tensor) -> float:
    vm = torch.nan_to_num(check["von_mises"], nan=0.0)
    return float(vm[middle].max()) / STRAIN  # σ = E ε with E = 1


@pytest.mark.parametrize("angle", [0.0, 10.0, 20.0, 30.0])
def test_inclined_bar_in_tension(angle):
    domain, density, middle = bar(angle)
    voxels = peak_over_closed_form(thresholded_stress(domain, density), middle)
    outline = peak_over_closed_form(contour_stress(domain, density), middle)
    if angle == 0.0:  # along the grid the voxels are the bar: both checks are exact
        assert voxels == pytest.approx(1.0, abs=0.01)
        assert outline == pytest.approx(1.0, abs=0.01)
    else:
        assert voxels >= 1.2  # the staircase, at every resolution
        assert 0.99 <= outline <= 1.05


def test_contour_volume_is_the_outline_area():
    """The outline's volume fraction is the bar's area (width × length) over the grid's."""
    domain, density, _ = bar(20.0)
    check = contour_stress(domain, density)
    area = check["volume_fraction"] * domain.mesh.n_cells
    assert area == pytest.approx(WIDTH * LENGTH, rel=0.02)
