"""Closed-loop tracking: convergence from Table II's state, a lane change, an independent integrator."""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import pytest

from hybrid.errors import HybridConfigError
from hybrid.lqr import LateralTracker
from hybrid.reference import LateralReference, reference_from_waypoints
from hybrid.simulate import discretise, simulate_tracking, speed_profile
from hybrid.vehicle import TABLE_II_INITIAL_STATE, SingleTrackParams, VehicleState, single_track_matrices

from .oracle import integrate_loop

TRACKER = LateralTracker()
V0 = 16.75
LANE_CHANGE_BOUND_M = 1.0
"""Stated bound on |Y - Y_p| while the paper's LQR (which penalises Psi, not Psi - Psi_p)
tracks a 6 m lane change built with accel_fraction = 0.5 at 16.75 m/s (measured: 0.93 m)."""


def lane_change_waypoints() -> np.ndarray:
    # straight one cell, three left turns (2 m each, one 3.5 m cell forward each), then straight
    ys = [0.0, 0.0, 2.0, 4.0, 6.0] + [6.0] * 60
    return np.column_stack([3.5 * np.arange(len(ys)), ys])


def test_tracking_error_converges_from_table_ii_initial_state() -> None:
    run = simulate_tracking(TRACKER, LateralReference.constant(0.0), TABLE_II_INITIAL_STATE, 12.0)
    error = np.abs(run.tracking_error)
    assert error[0].max() == pytest.approx(1.0)  # Y - Y_p = 1 m, alpha_T = -0.2, Psi_dot = 0.7
    assert error[run.time_s >= 4.0].max() < 1e-2
    assert error[-1].max() < 1e-9
    # monotone decay of the envelope: each 2 s window's peak is below the previous one's
    peaks = [error[(run.time_s >= t) & (run.time_s < t + 2.0)].max() for t in range(0, 12, 2)]
    assert all(b < a for a, b in pairwise(peaks))


def test_lane_change_is_tracked_within_the_stated_bound() -> None:
    params = SingleTrackParams()
    reference = reference_from_waypoints(lane_change_waypoints(), V0, params, accel_fraction=0.5)
    assert reference.peak_lateral_accel_mps2(V0) <= 0.5 * params.max_lateral_accel_mps2 + 1e-9
    start = VehicleState(0.0, 0.0, 0.0, 0.0, 0.0, V0)
    run = simulate_tracking(TRACKER, reference, start, 12.0)
    lateral_error = np.abs(run.tracking_error[:, 0])
    assert lateral_error.max() <= LANE_CHANGE_BOUND_M
    assert lateral_error.max() > 0.5  # the bound is tight enough to mean something
    end_s = (reference.start_x_m[-1] + reference.length_m[-1]) / V0
    assert np.abs(run.tracking_error[run.time_s >= end_s + 3.0]).max() < 1e-3
    assert run.lateral[-1, 0] == pytest.approx(6.0, abs=1e-6)
    # the vehicle itself stays within the friction limit: a_y = v (alpha_T' + Psi_dot)
    A, B = single_track_matrices(params, V0)
    slip_rate = run.lateral @ A[2] + B[2, 0] * run.steering_rad
    lateral_accel = V0 * (slip_rate + run.lateral[:, 3])
    assert np.abs(lateral_accel).max() <= params.max_lateral_accel_mps2


def test_exact_discretisation_matches_an_independent_integrator() -> None:
    rng = np.random.default_rng(7)
    dt, n = 0.05, 60
    reference = reference_from_waypoints(lane_change_waypoints(), V0, SingleTrackParams())
    w = rng.uniform(-0.05, 0.05, size=(n, 4))
    # Table II's initial state saturates the physical plant (rear slip 0.28 rad): the exact
    # discretisation is that of the linear loop (saturate=False); the saturated plant is
    # checked against its own oracle in test_saturation.py
    run = simulate_tracking(TRACKER, reference, TABLE_II_INITIAL_STATE, n * dt, dt, disturbance=w, saturate=False)
    expected = integrate_loop(TRACKER, V0, run.reference_y_m, TABLE_II_INITIAL_STATE.lateral, w, dt)
    np.testing.assert_allclose(run.lateral, expected, atol=1e-8)


def test_braking_profile_and_scheduled_gain() -> None:
    run = simulate_tracking(TRACKER, LateralReference.constant(0.0), TABLE_II_INITIAL_STATE, 5.0,
                            decel_mps2=4.0, floor_mps=3.0)
    t = run.time_s
    np.testing.assert_allclose(run.speed_mps, np.maximum(V0 - 4.0 * t, 3.0))
    t_floor = (V0 - 3.0) / 4.0
    expected_x = V0 * t_floor - 2.0 * t_floor**2 + 3.0 * (5.0 - t_floor)
    assert run.x_m[-1] == pytest.approx(expected_x)
    assert np.abs(run.tracking_error[-1]).max() < 1e-3


def test_speed_profile_without_braking_is_x0_plus_vt() -> None:
    x, v = speed_profile(2.0, 10.0, 0.5, 4)
    np.testing.assert_allclose(x, [2.0, 7.0, 12.0, 17.0, 22.0])
    np.testing.assert_allclose(v, 10.0)


def test_discretisation_is_cached_and_read_only() -> None:
    d = discretise(TRACKER, V0, 0.01)
    assert discretise(TRACKER, V0, 0.01) is d
    with pytest.raises(ValueError):
        d.phi[0, 0] = 1.0


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"dt_s": 0.0}, "dt_s"),
        ({"dt_s": -0.01}, "dt_s"),
        ({"horizon_s": 0.0}, "horizon_s"),
        ({"horizon_s": 0.015}, "horizon_s"),
        ({"disturbance": np.zeros((3, 4))}, "disturbance"),
        ({"decel_mps2": -1.0}, "decel_mps2"),
        ({"floor_mps": 0.0}, "floor_mps"),
    ],
)
def test_bad_simulation_input(kwargs: dict, field: str) -> None:
    call = {"horizon_s": 1.0, "dt_s": 0.01} | kwargs
    with pytest.raises(HybridConfigError, match=field):
        simulate_tracking(TRACKER, LateralReference.constant(0.0), TABLE_II_INITIAL_STATE, **call)


def test_initial_speed_outside_the_model_range() -> None:
    slow = VehicleState(0.0, 0.0, 0.0, 0.0, 0.0, 0.5)
    with pytest.raises(HybridConfigError, match=r"initial.speed_mps"):
        simulate_tracking(TRACKER, LateralReference.constant(0.0), slow, 1.0)
