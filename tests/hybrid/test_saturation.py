"""The saturated plant: steering lock and friction circles, exact where linear, checked by solve_ivp."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from hybrid.errors import HybridConfigError
from hybrid.lqr import LateralTracker
from hybrid.manoeuvre import lane_change_reference
from hybrid.reference import LateralReference
from hybrid.simulate import simulate_tracking, simulate_tracking_batch
from hybrid.tube import reach_tube
from hybrid.vehicle import (
    GRAVITY_MPS2,
    TABLE_II_INITIAL_STATE,
    SingleTrackParams,
    VehicleState,
    single_track_forces,
    single_track_matrices,
)
from hybrid.zonotope import Zonotope

TRACKER = LateralTracker()
PARAMS = TRACKER.params
V0 = 16.75
MU_G = PARAMS.max_lateral_accel_mps2
STEADY = VehicleState(0.0, 0.0, 0.0, 0.0, 0.0, V0)
TABLE_II_SETTLE_S = 4.0
"""Stated: from Table II's state, |e| < 0.05 after this time (measured: 2.54 s)."""
STEP_SETTLE_S = 8.0
"""Stated: after a 2 m step of the reference, |e| < 0.05 after this time (measured: 5.75 s)."""
ORACLE_TOL = 2e-3
"""Stated agreement [state units] of the sub-stepped RK4 with solve_ivp on saturated runs (measured
up to 1.0e-3 with sub-steps of |lambda| h <= 0.1: the clip kinks cost RK4 its order, so the error
falls only linearly with the sub-step, and the saturated transient amplifies it)."""


def saturated_oracle(params: SingleTrackParams, speed: float, reference: np.ndarray, x0: np.ndarray,
                     w: np.ndarray, dt: float, decel: float = 0.0) -> np.ndarray:
    """States (N+1, 4) of the saturated plant by solve_ivp (DOP853), step by step, first-order-hold reference."""
    K = TRACKER.gain(speed)[0]
    fz_f = params.mass_kg * GRAVITY_MPS2 * params.rear_axle_m / (params.front_axle_m + params.rear_axle_m)
    fz_r = params.mass_kg * GRAVITY_MPS2 * params.front_axle_m / (params.front_axle_m + params.rear_axle_m)
    fx_share = params.mass_kg * decel / (params.mass_kg * GRAVITY_MPS2)
    lim_f = np.sqrt((params.friction_mu * fz_f) ** 2 - (fx_share * fz_f) ** 2)
    lim_r = np.sqrt((params.friction_mu * fz_r) ** 2 - (fx_share * fz_r) ** 2)
    m, inertia, c, a, b = (params.mass_kg, params.inertia_kgm2, params.cornering_stiffness_npr,
                           params.front_axle_m, params.rear_axle_m)
    out = [np.asarray(x0, dtype=float)]
    for k in range(w.shape[0]):
        def rhs(t: float, x: np.ndarray, k: int = k) -> np.ndarray:
            ref = reference[k] + (reference[k + 1] - reference[k]) * (t - k * dt) / dt
            delta = np.clip(-K @ (x - np.array([ref, 0.0, 0.0, 0.0])), -params.max_steering_rad, params.max_steering_rad)
            front = np.clip(c * (delta - x[2] - a * x[3] / speed), -lim_f, lim_f)
            rear = np.clip(c * (-x[2] + b * x[3] / speed), -lim_r, lim_r)
            return np.array([speed * (x[1] + x[2]), x[3], (front + rear) / (m * speed) - x[3],
                             (a * front - b * rear) / inertia]) + w[k]

        step = solve_ivp(rhs, (k * dt, (k + 1) * dt), out[-1], method="DOP853", rtol=1e-11, atol=1e-12)
        out.append(step.y[:, -1])
    return np.array(out)


def test_axle_forces_reproduce_eq46_when_unsaturated() -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(0.0, [0.5, 0.01, 0.005, 0.02], size=(50, 4))
    delta = rng.normal(0.0, 0.01, 50)
    applied, front, rear = single_track_forces(PARAMS, V0, x, delta)
    A, B = single_track_matrices(PARAMS, V0)
    linear = x @ A.T + np.outer(delta, B[:, 0])
    np.testing.assert_array_equal(applied, delta)
    slip_rate = (front + rear) / (PARAMS.mass_kg * V0) - x[:, 3]
    yaw_accel = (PARAMS.front_axle_m * front - PARAMS.rear_axle_m * rear) / PARAMS.inertia_kgm2
    np.testing.assert_allclose(slip_rate, linear[:, 2], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(yaw_accel, linear[:, 3], rtol=1e-12, atol=1e-12)


def test_friction_limits_use_static_loads_and_shrink_when_braking() -> None:
    front, rear = PARAMS.lateral_force_limits_n()
    assert (front + rear) / PARAMS.mass_kg == pytest.approx(MU_G)
    assert front / rear == pytest.approx(PARAMS.rear_axle_m / PARAMS.front_axle_m)
    braking = PARAMS.lateral_force_limits_n(4.0)
    assert braking[0] == pytest.approx(front * np.sqrt(1.0 - (4.0 / MU_G) ** 2))
    assert PARAMS.lateral_force_limits_n(9.0) == (0.0, 0.0)
    with pytest.raises(HybridConfigError, match="max_steering_rad"):
        SingleTrackParams(max_steering_rad=0.0)


def assert_within_limits(run) -> None:
    assert np.abs(run.steering_rad).max() <= PARAMS.max_steering_rad + 1e-12
    assert np.abs(run.lateral_accel_mps2).max() <= MU_G * (1.0 + 1e-9)


def test_table_ii_initial_state_saturates_and_converges() -> None:
    run = simulate_tracking(TRACKER, LateralReference.constant(0.0), TABLE_II_INITIAL_STATE, 12.0, 0.02)
    assert run.saturated[0] and run.saturated.any()
    assert_within_limits(run)
    assert np.abs(run.lateral_accel_mps2).max() == pytest.approx(MU_G)  # the friction circle is reached
    error = np.abs(run.tracking_error).max(axis=1)
    assert error[run.time_s >= TABLE_II_SETTLE_S].max() < 0.05
    assert error[-1] < 1e-6
    linear = simulate_tracking(TRACKER, LateralReference.constant(0.0), TABLE_II_INITIAL_STATE, 12.0, 0.02,
                               saturate=False)
    assert np.abs(linear.lateral_accel_mps2).max() > 2.0 * MU_G  # what the linear loop would ask for


def test_two_metre_step_is_tracked_with_saturated_steering() -> None:
    run = simulate_tracking(TRACKER, LateralReference.constant(2.0), STEADY, 12.0, 0.02)
    linear = simulate_tracking(TRACKER, LateralReference.constant(2.0), STEADY, 12.0, 0.02, saturate=False)
    assert np.abs(linear.steering_rad).max() > 3.0  # ~198 degrees
    assert np.abs(run.steering_rad).max() == pytest.approx(PARAMS.max_steering_rad)
    assert_within_limits(run)
    error = np.abs(run.tracking_error).max(axis=1)
    assert error[run.time_s >= STEP_SETTLE_S].max() < 0.05
    assert run.lateral[-1, 0] == pytest.approx(2.0, abs=1e-4)


@settings(derandomize=True, deadline=None, max_examples=25)
@given(st.floats(-0.3, 0.3), st.floats(-0.02, 0.02), st.floats(-0.005, 0.005), st.floats(-0.02, 0.02),
       st.floats(8.0, 30.0))
def test_unsaturated_runs_are_the_linear_recursion(y: float, yaw: float, slip: float, rate: float,
                                                   speed: float) -> None:
    start = VehicleState(0.0, y, yaw, slip, rate, speed)
    reference = LateralReference.constant(0.0)
    run = simulate_tracking(TRACKER, reference, start, 4.0, 0.02)
    linear = simulate_tracking(TRACKER, reference, start, 4.0, 0.02, saturate=False)
    if not linear.saturated.any():
        assert not run.saturated.any()
        np.testing.assert_array_equal(run.lateral, linear.lateral)
        np.testing.assert_array_equal(run.steering_rad, linear.steering_rad)


@settings(derandomize=True, deadline=None, max_examples=8)
@given(st.floats(0.5, 3.0), st.floats(10.0, 25.0), st.integers(0, 2**16))
def test_saturated_integrator_matches_solve_ivp(step_m: float, speed: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    dt, n = 0.02, 100
    reference = lane_change_reference(5.0, 0.0, step_m, 6.0)  # far too short: saturates
    w = np.zeros((n, 4))
    w[:, 3] = rng.normal(0.0, 0.5, n)
    start = VehicleState(0.0, 0.0, 0.0, 0.0, 0.0, speed)
    run = simulate_tracking(TRACKER, reference, start, n * dt, dt, disturbance=w)
    assert run.saturated.any()
    expected = saturated_oracle(PARAMS, speed, run.reference_y_m, start.lateral, w, dt)
    np.testing.assert_allclose(run.lateral, expected, atol=ORACLE_TOL)
    assert_within_limits(run)


def test_saturated_braking_matches_solve_ivp_per_step() -> None:
    # braking: frozen speed per step; check the first step of a saturated braking run
    dt = 0.02
    run = simulate_tracking(TRACKER, LateralReference.constant(0.0), TABLE_II_INITIAL_STATE, dt, dt,
                            decel_mps2=4.0, floor_mps=3.0)
    expected = saturated_oracle(PARAMS, V0, run.reference_y_m, TABLE_II_INITIAL_STATE.lateral, np.zeros((1, 4)),
                                dt, decel=4.0)
    assert run.saturated[0]
    np.testing.assert_allclose(run.lateral, expected, atol=1e-6)
    long = simulate_tracking(TRACKER, LateralReference.constant(0.0), TABLE_II_INITIAL_STATE, 5.0, dt,
                             decel_mps2=4.0, floor_mps=3.0)
    braking_limit = sum(PARAMS.lateral_force_limits_n(4.0)) / PARAMS.mass_kg
    assert np.abs(long.lateral_accel_mps2[long.speed_mps > 3.0]).max() <= braking_limit * (1.0 + 1e-9)


def test_batch_runs_equal_single_runs() -> None:
    rng = np.random.default_rng(11)
    n, dt = 100, 0.02
    x0 = np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 0.0, -0.2, 0.7], [0.2, 0.0, 0.0, 0.0]])
    w = np.zeros((3, n, 4))
    w[:, :, 3] = rng.normal(0.0, 1.0, (3, n))
    reference = lane_change_reference(0.0, 0.0, 2.0, 20.0)
    batch = simulate_tracking_batch(TRACKER, reference, x0, 0.0, V0, n * dt, dt, disturbance=w)
    for i in range(3):
        single = simulate_tracking(TRACKER, reference, VehicleState.from_lateral(0.0, x0[i], V0), n * dt, dt,
                                   disturbance=w[i])
        np.testing.assert_allclose(batch.lateral[i], single.lateral, atol=1e-9)
        np.testing.assert_array_equal(batch.saturated[i], single.saturated)


def test_reach_tube_flags_a_saturating_nominal_run() -> None:
    box = Zonotope.box(np.zeros(4), [0.1, 0.01, 0.01, 0.01])
    quiet = reach_tube(TRACKER, LateralReference.constant(0.0), box, 0.0, V0, 0.2, 10, np.zeros(4))
    step = reach_tube(TRACKER, LateralReference.constant(2.0), box, 0.0, V0, 0.2, 10, np.zeros(4))
    assert not quiet.saturated and step.saturated
    linear = simulate_tracking(TRACKER, LateralReference.constant(2.0), STEADY, 2.0, 0.2, saturate=False)
    np.testing.assert_array_equal(step.centers, linear.lateral)  # the tube's maths is unchanged
