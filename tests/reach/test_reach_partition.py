"""reach.partition: cell indexing, box distributions, strips; inconsistent sizes and negative speeds."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings as hsettings, strategies as st

from reach import InputPartition, LateralStrips, ReachConfigError, StatePartition
from reach.partition import interval_fractions

PROPS = hsettings(derandomize=True, deadline=None, max_examples=50)


def test_default_partition_is_the_notes_abstraction() -> None:
    part = StatePartition()
    assert (part.n_s, part.n_v, part.n_cells, part.outside) == (40, 10, 400, 400)
    assert InputPartition().n_u == 6
    np.testing.assert_allclose(InputPartition().edges, np.linspace(-1, 1, 7))


def test_cell_of_indexing_and_outside() -> None:
    part = StatePartition()
    assert part.cell_of(0.0, 0.0) == 0
    assert part.cell_of(7.0, 3.0) == part.index(1, 1) == 11
    assert part.cell_of(199.9, 20.0) == part.index(39, 9)  # top speed belongs to the top cell
    assert part.cell_of(200.0, 5.0) == part.outside
    s_lo, s_hi, v_lo, v_hi = part.bounds()
    np.testing.assert_array_equal(part.cell_of(0.5 * (s_lo + s_hi), 0.5 * (v_lo + v_hi)), np.arange(400))


@PROPS
@given(
    st.floats(0.0, 230.0), st.floats(0.0, 30.0), st.floats(0.0, 20.0), st.floats(0.0, 20.0),
)
def test_box_distribution_is_a_distribution_matching_the_box(s_lo: float, s_len: float, v_a: float, v_b: float) -> None:
    part = StatePartition()
    v_lo, v_hi = sorted((v_a, v_b))
    p = part.box_distribution((s_lo, s_lo + s_len), (v_lo, v_hi))
    assert np.all(p >= 0.0) and np.all(p <= 1.0)
    assert p.sum() == pytest.approx(1.0, abs=1e-12)
    s_hi = s_lo + s_len
    inside = max(0.0, min(s_hi, 200.0) - s_lo) / (s_hi - s_lo) if s_hi > s_lo else float(s_lo < 200.0)
    assert 1.0 - p[part.outside] == pytest.approx(inside, abs=1e-9)


def test_box_distribution_splits_by_overlap() -> None:
    part = StatePartition()
    p = part.box_distribution((40.0, 50.0), (5.0, 7.0))
    expected = {part.index(8, 2): 0.25, part.index(8, 3): 0.25, part.index(9, 2): 0.25, part.index(9, 3): 0.25}
    assert {int(i): pytest.approx(float(p[i])) for i in np.flatnonzero(p)} == expected


def test_interval_fractions_points_and_clipping() -> None:
    edges = np.array([0.0, 1.0, 2.0])
    np.testing.assert_allclose(interval_fractions(edges, [0.5, 2.0, 1.0, -1.0], [1.5, 2.0, 1.0, 1.0]),
                               [[0.5, 0.5], [0.0, 1.0], [0.0, 1.0], [0.5, 0.0]])


def test_strips_of_the_notes() -> None:
    car, bike = LateralStrips.car(), LateralStrips.bicycle()
    np.testing.assert_allclose(car.p_strip, np.array([1, 2, 2, 1]) / 6)
    d_lo, d_hi = bike.bounds_m()
    np.testing.assert_allclose(d_hi[0], 1.75)
    np.testing.assert_allclose(d_lo[-1], -1.75)  # the rightmost strip carries weight 3/6
    assert bike.p_strip[-1] == pytest.approx(0.5)


def test_inconsistent_cell_sizes_are_rejected() -> None:
    with pytest.raises(ReachConfigError, match=r"ds_m = 7.0: expected a cell size that divides the range 200"):
        StatePartition(ds_m=7.0)
    with pytest.raises(ReachConfigError, match=r"dv_mps = 3.0: expected a cell size that divides the range 20"):
        StatePartition(dv_mps=3.0)
    with pytest.raises(ReachConfigError, match=r"ds_m = 300.0"):
        StatePartition(ds_m=300.0)


def test_negative_speeds_are_rejected() -> None:
    with pytest.raises(ReachConfigError, match=r"v_range_mps\[0\] = -2.0: expected >= 0"):
        StatePartition(v_range_mps=(-2.0, 20.0), dv_mps=2.0)
    with pytest.raises(ReachConfigError, match=r"v_mps = \(-1.0, 3.0\): expected speeds >= 0"):
        StatePartition().box_distribution((0.0, 5.0), (-1.0, 3.0))


def test_other_bad_partitions_are_rejected() -> None:
    with pytest.raises(ReachConfigError, match=r"s_range_m = \(10.0, 10.0\)"):
        StatePartition(s_range_m=(10.0, 10.0))
    with pytest.raises(ReachConfigError, match=r"n_u = 0"):
        InputPartition(n_u=0)
    with pytest.raises(ReachConfigError, match=r"p_strip = .*sum = 0.8"):
        LateralStrips(0.5, (0.4, 0.4))
    with pytest.raises(ReachConfigError, match=r"width_m = 0"):
        LateralStrips(0.0, (1.0,))
