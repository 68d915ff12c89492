"""Lane-change length in columns and measured end-row probabilities of the grid actions."""

from __future__ import annotations

import dataclasses
from itertools import pairwise
from typing import Any

import numpy as np
import pytest

from hybrid.errors import HybridConfigError
from hybrid.lqr import LateralTracker
from hybrid.manoeuvre import ManoeuvreSpec, lane_change_columns, lane_change_reference, measure_outcomes
from hybrid.reference import SMOOTHSTEP_PEAK_CURVATURE
from hybrid.vehicle import SingleTrackParams

TRACKER = LateralTracker()
V0, CELL_L, CELL_W = 16.75, 3.5, 2.0
PAPER_COLUMNS = 9
"""Measured k at 16.75 m/s, mu 0.8, accel_fraction 0.5, 3.5 m x 2 m cells."""


def spec(**changes: Any) -> ManoeuvreSpec:
    return dataclasses.replace(ManoeuvreSpec(TRACKER, V0, CELL_L, CELL_W, PAPER_COLUMNS, n_runs=200), **changes)


def test_lane_change_reference_is_one_smoothstep() -> None:
    ref = lane_change_reference(10.0, 1.0, 2.0, 30.0)
    np.testing.assert_allclose(ref.y_m([0.0, 10.0, 25.0, 40.0, 60.0]), [1.0, 1.0, 2.0, 3.0, 3.0])
    assert ref.arrival_delay_m.tolist() == [0.0]
    assert ref.peak_lateral_accel_mps2(V0) == pytest.approx(V0**2 * 2.0 * SMOOTHSTEP_PEAK_CURVATURE / 900.0)
    with pytest.raises(HybridConfigError, match="length_m"):
        lane_change_reference(0.0, 0.0, 2.0, 0.0)


def test_columns_at_the_papers_parameters() -> None:
    k = lane_change_columns(TRACKER, V0, CELL_L, CELL_W)
    assert k == PAPER_COLUMNS
    limit = 0.5 * TRACKER.params.max_lateral_accel_mps2
    assert lane_change_reference(0.0, 0.0, CELL_W, k * CELL_L).peak_lateral_accel_mps2(V0) <= limit
    assert lane_change_columns(TRACKER, V0, CELL_L, CELL_W) == k  # cached


def test_columns_follow_the_physics() -> None:
    by_speed = [lane_change_columns(TRACKER, v, CELL_L, CELL_W) for v in (8.0, 12.0, 16.75, 25.0, 35.0)]
    assert all(b > a for a, b in pairwise(by_speed))
    by_mu = [lane_change_columns(LateralTracker(SingleTrackParams(friction_mu=mu)), V0, CELL_L, CELL_W)
             for mu in (0.4, 0.6, 0.8, 1.0)]
    assert all(b <= a for a, b in pairwise(by_mu)) and by_mu[0] > by_mu[-1]
    by_width = [lane_change_columns(TRACKER, V0, CELL_L, w) for w in (1.0, 2.0, 3.0, 4.0)]
    assert all(b > a for a, b in pairwise(by_width))


def test_columns_raise_when_none_fits() -> None:
    with pytest.raises(HybridConfigError, match="max_columns"):
        lane_change_columns(TRACKER, V0, CELL_L, CELL_W, max_columns=3)
    with pytest.raises(HybridConfigError, match="accel_fraction"):
        lane_change_columns(TRACKER, V0, CELL_L, CELL_W, accel_fraction=1.5)


def test_probabilities_sum_to_one_and_are_deterministic() -> None:
    outcomes = measure_outcomes(spec(yaw_accel_noise=8.0))
    again = measure_outcomes(spec(yaw_accel_noise=8.0, n_runs=201))
    for action in ("straight", "left", "right"):
        assert sum(outcomes.probabilities(action).values()) == pytest.approx(1.0)
    assert outcomes.probabilities("right") == {o: outcomes.probabilities("left")[-o] for o in (-1, 0, 1)}
    fresh = measure_outcomes(dataclasses.replace(spec(yaw_accel_noise=8.0), seed=0))
    assert fresh.lane_change == outcomes.lane_change
    assert again.lane_change.n_runs == 201
    assert outcomes.success_probability("right") == outcomes.success_probability("lane_change")
    short, beyond = outcomes.failure_split("lane_change")
    assert short + beyond + outcomes.success_probability("left") == pytest.approx(1.0)
    with pytest.raises(HybridConfigError, match="action"):
        outcomes.probabilities("up")
    low, high = outcomes.success_interval("left")
    assert low <= outcomes.lane_change.success_probability <= high


def test_small_noise_always_succeeds_and_large_noise_fails_sometimes() -> None:
    quiet = measure_outcomes(spec())  # the pipeline's 0.05 rad/s^2
    assert quiet.straight.success_probability == 1.0 and quiet.lane_change.success_probability == 1.0
    assert quiet.lane_change.saturated_runs == 0
    assert quiet.lane_change.max_deviation_m < 0.6  # the tracker's lag behind the move (measured 0.50 m)
    noisy = measure_outcomes(spec(yaw_accel_noise=8.0))
    assert noisy.lane_change.success_probability < 1.0
    # yaw noise only: the turn (9 columns) is exposed longer than straight (1 column)
    assert noisy.lane_change.success_probability <= noisy.straight.success_probability


def test_initial_offsets_make_the_short_straight_action_worse_than_the_turn() -> None:
    # measured, not forced: one column (0.21 s) is too short to correct an initial offset,
    # the 9-column lane change has ~1.9 s to converge onto its target row
    outcomes = measure_outcomes(spec(initial_y_sd_m=0.8))
    assert outcomes.straight.success_probability < outcomes.lane_change.success_probability


def test_success_does_not_rise_with_speed_at_fixed_columns() -> None:
    success = [measure_outcomes(spec(speed_mps=v, yaw_accel_noise=4.0)).lane_change.counts[1]
               for v in (16.75, 24.0, 28.0, 32.0, 36.0)]
    assert all(b <= a for a, b in pairwise(success)) and success[-1] < success[0]


def test_cache_by_spec() -> None:
    base = spec()
    assert measure_outcomes(ManoeuvreSpec(TRACKER, V0, CELL_L, CELL_W, PAPER_COLUMNS, n_runs=200)) is \
        measure_outcomes(base)
    changes: dict[str, Any] = {"speed_mps": 17.0, "cell_length_m": 3.6, "cell_width_m": 2.1, "columns": 10, "dt_s": 0.01,
               "yaw_accel_noise": 0.06, "initial_y_sd_m": 0.1, "n_runs": 199, "seed": 1,
               "tracker": LateralTracker(SingleTrackParams(friction_mu=0.7))}
    for name, value in changes.items():
        assert measure_outcomes(dataclasses.replace(base, **{name: value})) is not measure_outcomes(base), name


@pytest.mark.parametrize(
    ("changes", "field"),
    [({"columns": 0}, "columns"), ({"n_runs": 0}, "n_runs"), ({"seed": -1}, "seed"), ({"dt_s": 0.0}, "dt_s"),
     ({"yaw_accel_noise": -1.0}, "yaw_accel_noise"), ({"speed_mps": 50.0}, "speed_mps"),
     ({"columns": 2.5}, "columns"), ({"tracker": None}, "tracker")],
)
def test_bad_spec(changes: dict, field: str) -> None:
    with pytest.raises(HybridConfigError, match=f"^{field}"):
        spec(**changes)
