"""Waypoints -> reference: holds, merged monotone moves, the lateral-acceleration limit."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid.errors import HybridConfigError
from hybrid.reference import LateralReference, reference_from_waypoints
from hybrid.vehicle import SingleTrackParams

PARAMS = SingleTrackParams()
PROPERTY = settings(derandomize=True, deadline=None, max_examples=40)


def test_monotone_runs_merge_into_one_move_and_holds_stay_flat() -> None:
    waypoints = [[0.0, 0.0], [3.5, 0.0], [7.0, 2.0], [10.5, 4.0], [14.0, 4.0], [200.0, 4.0], [400.0, 0.0]]
    ref = reference_from_waypoints(waypoints, 16.75, PARAMS)
    np.testing.assert_allclose(ref.delta_y_m, [4.0, -4.0])
    assert ref.start_x_m[0] == 3.5
    assert ref.arrival_delay_m[0] > 0.0  # 4 m in 7 m of travel is over the limit: stretched
    assert ref.arrival_delay_m[1] == 0.0  # 4 m over 186 m is gentle: on time, ends at the waypoint
    np.testing.assert_allclose(ref.y_m([-10.0, 0.0, 3.5, 150.0, 400.0, 500.0]), [0, 0, 0, 4, 0, 0], atol=1e-12)


@PROPERTY
@given(
    st.lists(st.integers(-3, 3), min_size=2, max_size=20),
    st.floats(2.0, 40.0),
    st.floats(0.05, 1.0),
)
def test_reference_respects_the_lateral_acceleration_limit(rows: list[int], speed: float, fraction: float) -> None:
    waypoints = np.column_stack([3.5 * np.arange(len(rows)), 2.0 * np.array(rows, dtype=float)])
    ref = reference_from_waypoints(waypoints, speed, PARAMS, fraction)
    limit = fraction * PARAMS.max_lateral_accel_mps2
    assert ref.peak_lateral_accel_mps2(speed) <= limit * (1 + 1e-9)
    end = ref.start_x_m[-1] + ref.length_m[-1] if ref.length_m.size else waypoints[-1, 0]
    x = np.linspace(-5.0, end + 5.0, 4001)
    assert np.abs(speed**2 * ref.curvature(x)).max() <= limit * (1 + 1e-9)
    # reaches the last waypoint's lateral position and is continuous with its slope
    assert ref.y_m(end + 1.0) == pytest.approx(waypoints[-1, 1], abs=1e-9)
    dx = x[1] - x[0]
    assert np.abs(np.diff(ref.y_m(x))).max() <= np.abs(ref.slope(x)).max() * dx * 1.01 + 1e-12


def test_slope_and_curvature_are_the_derivatives() -> None:
    ref = reference_from_waypoints([[0.0, 0.0], [10.0, 0.0], [60.0, 6.0]], 16.75, PARAMS)
    x = np.linspace(5.0, 70.0, 20001)
    np.testing.assert_allclose(np.gradient(ref.y_m(x), x), ref.slope(x), atol=1e-6)
    np.testing.assert_allclose(np.gradient(ref.slope(x), x), ref.curvature(x), atol=1e-5)


def test_constant_reference() -> None:
    ref = LateralReference.constant(-6.0)
    np.testing.assert_array_equal(ref.y_m([0.0, 1e3]), [-6.0, -6.0])
    assert ref.peak_lateral_accel_mps2(30.0) == 0.0


@pytest.mark.parametrize(
    ("waypoints", "kwargs", "field"),
    [
        ([[0.0, 0.0], [0.0, 2.0]], {}, "waypoints_m"),
        ([[0.0, 0.0, 1.0]], {}, "waypoints_m"),
        (np.empty((0, 2)), {}, "waypoints_m"),
        ([[0.0, 0.0]], {"speed_mps": 0.0}, "speed_mps"),
        ([[0.0, 0.0]], {"accel_fraction": 1.5}, "accel_fraction"),
        ([[0.0, 0.0]], {"accel_fraction": 0.0}, "accel_fraction"),
    ],
)
def test_bad_waypoints(waypoints: Any, kwargs: dict, field: str) -> None:
    call = {"speed_mps": 16.75, "params": PARAMS} | kwargs
    with pytest.raises(HybridConfigError, match=field):
        reference_from_waypoints(waypoints, **call)


def test_overlapping_moves_are_rejected() -> None:
    with pytest.raises(HybridConfigError, match="start_x_m"):
        LateralReference(0.0, np.array([0.0, 5.0]), np.array([10.0, 10.0]), np.array([1.0, 1.0]), np.zeros(2))
