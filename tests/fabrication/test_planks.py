"""Cross-lap slots for interleaved planks: the assembled planks fit without interference."""

import numpy as np
import pytest

from fabrication import assemble_crossing, cross_lap_slots, cut_paths
from torchfem.errors import TorchFEMError


def _planks():
    a = np.zeros((60, 40))
    a[2:58, 2:38] = 1
    a[10:50, 10:30] = 0
    a[26:34, 10:30] = 1  # a post through the window, where the planks cross
    b = np.zeros((50, 40))
    b[2:48, 2:38] = 1
    return cut_paths(a), cut_paths(b)


@pytest.mark.parametrize("clearance", [0.0, 0.2])
def test_slotted_planks_interlock_without_interference(clearance):
    top, bottom = _planks()
    ta, tb = 3.0, 4.0
    a, b = assemble_crossing(top, bottom, 30.0, 25.0, ta, tb)
    # the extruded plates keep their holes (the window beside the post)
    assert a.volume() == pytest.approx(top.area_mm2 * ta, rel=1e-9)
    assert b.volume() == pytest.approx(bottom.area_mm2 * tb, rel=1e-9)
    # unslotted, they overlap in a ta x tb x height block
    assert (a ^ b).volume() == pytest.approx(ta * tb * 36.0, rel=1e-9)
    top2, bottom2, info = cross_lap_slots(top, bottom, 30.0, 25.0, ta, tb, clearance)
    assert info["overlap_mm"] == pytest.approx((2.0, 38.0))
    assert info["meet_mm"] == pytest.approx(20.0)
    # each slot is as wide as the other plank (+ clearance) and reaches the middle
    assert top.area_mm2 - top2.area_mm2 == pytest.approx((tb + clearance) * 18.0, rel=1e-9)
    assert bottom.area_mm2 - bottom2.area_mm2 == pytest.approx((ta + clearance) * 18.0, rel=1e-9)
    a, b = assemble_crossing(top2, bottom2, 30.0, 25.0, ta, tb)
    assert (a ^ b).volume() == pytest.approx(0.0, abs=1e-9)
    # together they still span the full height at the crossing: the slots meet, no gap
    assert a.bounding_box()[5] == pytest.approx(38.0) and b.bounding_box()[2] == pytest.approx(2.0)


def test_crossing_outside_a_plank_is_an_error():
    top, bottom = _planks()
    with pytest.raises(TorchFEMError, match="outside the part"):
        cross_lap_slots(top, bottom, 500.0, 25.0, 3.0, 3.0)
