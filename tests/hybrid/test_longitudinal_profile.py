"""A plan's speed profile: the flow follows it exactly while the LQR tracks the lateral reference."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid.automaton import AutomatonTiming, HybridAutomaton, Label
from hybrid.errors import HybridConfigError
from hybrid.lqr import LateralTracker
from hybrid.manoeuvre import lane_change_reference
from hybrid.reference import LateralReference
from hybrid.simulate import ACCEL_QUANTUM_MPS2, LongitudinalProfile, simulate_tracking, speed_profile
from hybrid.vehicle import SingleTrackParams, VehicleState

TRACKER = LateralTracker()
MOVE = LateralReference(0.0, np.array([10.0]), np.array([40.0]), np.array([3.5]), np.array([0.0]))


def _start(speed_mps: float) -> VehicleState:
    return VehicleState(0.0, 0.0, 0.0, 0.0, 0.0, speed_mps)


def test_constant_profile_on_the_gain_grid_is_the_constant_speed_run() -> None:
    """At a speed of the gain table and zero acceleration the profile's step model is the constant-speed one."""
    x, v = speed_profile(0.0, 16.0, 0.05, 80)
    given_run = simulate_tracking(TRACKER, MOVE, _start(16.0), 4.0, 0.05, profile=(x, v))
    constant = simulate_tracking(TRACKER, MOVE, _start(16.0), 4.0, 0.05)
    np.testing.assert_array_equal(given_run.lateral, constant.lateral)
    np.testing.assert_array_equal(given_run.x_m, constant.x_m)


def test_braking_profile_tracks_like_the_built_in_braking() -> None:
    """The same braking as a given profile: positions equal, lateral motion within a centimetre
    (the profile freezes the plant at the gain table's speed, braking at the exact speed)."""
    x, v = speed_profile(0.0, 15.0, 0.05, 60, 3.0, 2.0)
    given_run = simulate_tracking(TRACKER, MOVE, _start(15.0), 3.0, 0.05, profile=(x, v))
    braking = simulate_tracking(TRACKER, MOVE, _start(15.0), 3.0, 0.05, decel_mps2=3.0, floor_mps=2.0)
    np.testing.assert_array_equal(given_run.x_m, braking.x_m)
    assert np.abs(given_run.lateral[:, 0] - braking.lateral[:, 0]).max() < 0.01


@settings(max_examples=25, deadline=None)
@given(v0=st.floats(4.0, 18.0), accel=st.floats(-3.0, 3.0))
def test_accelerating_lane_change_is_tracked(v0: float, accel: float) -> None:
    """Along any gentle speed ramp the tracked vehicle ends the lane change near the new lane."""
    n, dt = 120, 0.05
    t = dt * np.arange(n + 1)
    v = np.clip(v0 + accel * t, 3.0, 20.0)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])
    length = float(x[80] - x[10])
    ref = lane_change_reference(float(x[10]), 0.0, 3.5, length) if length > 0 else MOVE
    run = simulate_tracking(TRACKER, ref, _start(float(v[0])), n * dt, dt, profile=(x, v))
    np.testing.assert_array_equal(run.x_m, x)
    np.testing.assert_array_equal(run.speed_mps, v)
    assert abs(run.lateral[-1, 0] - 3.5) < 0.1


def test_acceleration_shrinks_the_friction_budget() -> None:
    """A hard acceleration leaves less lateral force: an aggressive move saturates sooner."""
    sharp = LateralReference(0.0, np.array([5.0]), np.array([12.0]), np.array([3.5]), np.array([0.0]))
    n, dt = 60, 0.05
    t = dt * np.arange(n + 1)
    calm = speed_profile(0.0, 10.0, dt, n)
    v = 10.0 + 7.0 * t / t[-1] * 0.0 + np.minimum(t * 7.5, 20.0)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])
    steady = simulate_tracking(TRACKER, sharp, _start(10.0), n * dt, dt, profile=calm)
    pushed = simulate_tracking(TRACKER, sharp, _start(10.0), n * dt, dt, profile=(x, v))
    assert pushed.saturated.sum() > steady.saturated.sum()
    assert ACCEL_QUANTUM_MPS2 > 0


@pytest.mark.parametrize(("profile", "field"), [
    ((np.arange(5.0) + 1.0, np.full(5, 10.0)), "profile.x_m[0]"),
    ((np.array([0.0, 1.0, 0.5, 2.0, 3.0]), np.full(5, 10.0)), "profile.x_m"),
    ((np.arange(5.0), np.full(5, 1.0)), "profile.speed_mps"),
    ((np.arange(5.0), np.full(4, 10.0)), "profile.speed_mps"),
    ("fast", "profile"),
])
def test_bad_profiles_are_refused(profile: Any, field: str) -> None:
    with pytest.raises(HybridConfigError, match=field.replace("[", r"\[").replace("]", r"\]")):
        simulate_tracking(TRACKER, MOVE, _start(10.0), 0.2, 0.05, profile=profile)


@pytest.mark.parametrize(("kwargs", "field"), [
    (dict(time_s=[0.0], x_m=[0.0], speed_mps=[5.0]), "time_s"),
    (dict(time_s=[0.0, 0.0], x_m=[0.0, 1.0], speed_mps=[5.0, 5.0]), "time_s"),
    (dict(time_s=[0.0, 1.0], x_m=[1.0, 0.0], speed_mps=[5.0, 5.0]), "x_m"),
    (dict(time_s=[0.0, 1.0], x_m=[0.0, 1.0], speed_mps=[5.0, 0.0]), "speed_mps"),
    (dict(time_s=[0.0, 1.0], x_m=[0.0, float("nan")], speed_mps=[5.0, 5.0]), "x_m"),
])
def test_bad_longitudinal_profiles_are_refused(kwargs: dict, field: str) -> None:
    with pytest.raises(HybridConfigError, match=field):
        LongitudinalProfile(**kwargs)


def test_profile_samples_interpolate_and_hold_the_last_speed() -> None:
    profile = LongitudinalProfile(np.array([1.0, 2.0, 3.0]), np.array([0.0, 5.0, 12.0]), np.array([4.0, 6.0, 8.0]))
    x, v = profile.sample(1.5, 0.5, 4)
    np.testing.assert_allclose(x, [2.5, 5.0, 8.5, 12.0, 16.0])
    np.testing.assert_allclose(v, [5.0, 6.0, 7.0, 8.0, 8.0])
    with pytest.raises(HybridConfigError, match="t0_s"):
        profile.sample(0.5, 0.5, 2)


def test_automaton_flies_the_plans_speed_profile() -> None:
    """A planner that returns (waypoints, reference, profile): the execution's positions and speeds are the profile's."""
    t = 0.05 * np.arange(201)
    v = 8.0 + 0.5 * t
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * 0.05)])
    profile = LongitudinalProfile(t, x, v)

    def planner(_env: object, vehicle: VehicleState) -> tuple:
        return np.array([[vehicle.x_m, 0.0], [vehicle.x_m + 50.0, 0.0]]), MOVE, profile

    automaton = HybridAutomaton(planner=planner, feasibility=lambda *_: True,
                                timing=AutomatonTiming(0.5, 1.0, 0.5, 0.05), tracker=TRACKER)
    fragment = automaton.simulate(None, _start(8.0), 6.0)
    run = fragment.samples()
    np.testing.assert_allclose(run.x_m, np.interp(run.time_s, t, x), rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.speed_mps, np.interp(run.time_s, t, v), rtol=0, atol=1e-12)
    assert len(fragment.times_s(Label.PL)) == 6
    assert all(p.istate.plan.longitudinal is profile for p in fragment.pieces)
    assert SingleTrackParams().min_speed_mps <= run.speed_mps.min()


def _ramp(v0: float, accel: float, n: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    t = dt * np.arange(n + 1)
    v = np.clip(v0 + accel * t, 3.0, 20.0)
    return np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)]), v


@settings(max_examples=15, deadline=None)
@given(v0=st.floats(4.0, 16.0), accel=st.floats(-2.0, 3.0), seed=st.integers(0, 2**16))
def test_tube_hull_along_a_profile_is_exact(v0: float, accel: float, seed: int) -> None:
    """Random members stay inside the hull, and the extreme disturbance sequence reaches its bound."""
    from hybrid.simulate import discretise, scheduled_speed
    from hybrid.tube import reach_tube_hull
    from hybrid.zonotope import Zonotope
    n, dt = 40, 0.05
    x, v = _ramp(v0, accel, n, dt)
    ref = lane_change_reference(float(x[5]), 0.0, 3.5, float(x[35] - x[5]))
    w_bar = np.array([0.0, 0.0, 0.0, 0.02])
    x0 = Zonotope.box(np.zeros(4), np.array([0.05, 0.0, 0.0, 0.0]))
    hull = reach_tube_hull(TRACKER, ref, x0, (x, v), dt, w_bar)
    rng = np.random.default_rng(seed)
    for _ in range(5):
        lateral0 = np.array([rng.uniform(-0.05, 0.05), 0.0, 0.0, 0.0])
        w = rng.uniform(-1.0, 1.0, (n, 4)) * w_bar
        run = simulate_tracking(TRACKER, ref, VehicleState.from_lateral(0.0, lateral0, float(v[0])), n * dt, dt,
                                disturbance=w, saturate=False, profile=(x, v))
        assert np.all(run.lateral >= hull.low - 1e-9) and np.all(run.lateral <= hull.high + 1e-9)
    # the largest Y at the last sample: initial offset and every step's disturbance at their extreme signs
    phis = [discretise(TRACKER, scheduled_speed(TRACKER.params, float(s)), dt) for s in v[:-1]]
    to_end = np.eye(4)
    w = np.zeros((n, 4))
    for k in range(n - 1, -1, -1):
        w[k, 3] = w_bar[3] * np.sign((to_end @ phis[k].gamma_w)[0, 3])
        to_end = to_end @ phis[k].phi
    lateral0 = np.array([0.05 * np.sign(to_end[0, 0]), 0.0, 0.0, 0.0])
    extreme = simulate_tracking(TRACKER, ref, VehicleState.from_lateral(0.0, lateral0, float(v[0])), n * dt, dt,
                                disturbance=w, saturate=False, profile=(x, v))
    assert extreme.lateral[-1, 0] == pytest.approx(hull.high[-1, 0], abs=1e-9)


def test_tube_hull_reuses_the_plants_run() -> None:
    """Given the plant's run, the hull is the same; a run of another motion is refused."""
    from hybrid.tube import reach_tube_hull
    from hybrid.zonotope import Zonotope
    x, v = _ramp(8.0, 1.0, 30, 0.1)
    x0 = Zonotope.box(np.zeros(4), np.array([0.05, 0.0, 0.0, 0.0]))
    w_bar = np.array([0.0, 0.0, 0.0, 0.02])
    plant = simulate_tracking(TRACKER, MOVE, _start(8.0), 3.0, 0.1, profile=(x, v))
    fresh = reach_tube_hull(TRACKER, MOVE, x0, (x, v), 0.1, w_bar)
    reused = reach_tube_hull(TRACKER, MOVE, x0, (x, v), 0.1, w_bar, plant)
    np.testing.assert_array_equal(fresh.low, reused.low)
    np.testing.assert_array_equal(fresh.high, reused.high)
    assert fresh.saturated == reused.saturated
    other = simulate_tracking(TRACKER, MOVE, _start(8.0), 3.0, 0.1)
    with pytest.raises(HybridConfigError, match="plant"):
        reach_tube_hull(TRACKER, MOVE, x0, (x, v), 0.1, w_bar, other)
