"""The env / pl / rpl automaton: firing times, guards, safety-mode duration, fragment structure."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import event as record_case
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid.automaton import (
    AutomatonTiming,
    Clock,
    Delta,
    ExecutionFragment,
    FeasibilityVerdict,
    HybridAutomaton,
    Label,
    Mode,
    Plan,
    transition_table,
)
from hybrid.errors import HybridConfigError
from hybrid.manoeuvre import lane_change_reference
from hybrid.safety import SafetyManoeuvre
from hybrid.vehicle import TABLE_II_INITIAL_STATE, VehicleState

START = VehicleState(0.0, 0.0, 0.0, 0.0, 0.0, 16.75)


def straight_planner(env: object, vehicle: VehicleState) -> np.ndarray:
    return np.column_stack([vehicle.x_m + 3.5 * np.arange(40), np.zeros(40)])


class CountingPlanner:
    """Records every call; plans a straight line in the middle lane."""

    def __init__(self) -> None:
        self.calls: list[float] = []

    def __call__(self, env: object, vehicle: VehicleState) -> np.ndarray:
        self.calls.append(vehicle.x_m)
        return straight_planner(env, vehicle)


def env_counter(env: int, time_s: float) -> int:
    return env + 1  # S_k = number of env transitions so far


def infeasible_at(bad_envs: set[int]):
    def check(env: int, vehicle: VehicleState, plan: Plan) -> FeasibilityVerdict:
        return FeasibilityVerdict(env not in bad_envs, f"env #{env}")
    return check


def always_feasible(env: object, vehicle: VehicleState, plan: Plan) -> bool:
    return True


def check_fragment_structure(fragment: ExecutionFragment, horizon_s: float) -> None:
    assert len(fragment.pieces) == len(fragment.events) + 1
    for before, event, after in zip(fragment.pieces[:-1], fragment.events, fragment.pieces[1:], strict=True):
        assert before.fstate is event.pre and event.post is after.istate
        assert before.end_s == pytest.approx(event.time_s) == pytest.approx(after.start_s)
        assert event.cause
    assert fragment.dur_s == pytest.approx(horizon_s)
    samples = fragment.samples()
    assert samples.time_s[0] == 0.0 and samples.time_s[-1] == pytest.approx(horizon_s)
    np.testing.assert_allclose(np.diff(samples.time_s), fragment.timing.dt_s)


def test_example1_timing_env_every_tau_env_and_one_periodic_plan() -> None:
    planner = CountingPlanner()
    automaton = HybridAutomaton(planner, always_feasible, AutomatonTiming(0.2, 7.8, 1.0, 0.01), env_counter)
    fragment = automaton.simulate(0, TABLE_II_INITIAL_STATE, 12.0)
    np.testing.assert_allclose(fragment.times_s(Label.ENV), 0.2 * np.arange(1, 61), atol=1e-9)
    np.testing.assert_allclose(fragment.times_s(Label.PL), [7.8], atol=1e-9)
    assert fragment.times_s(Label.RPL).size == 0
    assert len(planner.calls) == 2  # the initial plan and the one at 7.8 s
    assert fragment.fstate.env == 60
    check_fragment_structure(fragment, 12.0)
    # the tracked vehicle converged from Table II's initial condition
    assert abs(fragment.fstate.vehicle.y_m) < 1e-6
    assert fragment.fstate.vehicle.x_m == pytest.approx(16.75 * 12.0)


def test_simultaneous_env_and_pl_fire_env_first() -> None:
    automaton = HybridAutomaton(straight_planner, always_feasible, AutomatonTiming(0.2, 0.6, 0.2, 0.05))
    fragment = automaton.simulate(None, START, 1.2)
    assert [e.label for e in fragment.events if e.time_s == pytest.approx(0.6)] == [Label.ENV, Label.PL]
    at = next(i for i, e in enumerate(fragment.events) if e.time_s == pytest.approx(0.6))
    point = fragment.pieces[at + 1]
    assert point.dur_s == 0.0 and point.samples is None


def test_rpl_follows_an_infeasible_check_and_safety_mode_lasts_tau_safe() -> None:
    timing = AutomatonTiming(0.2, 7.8, 1.0, 0.01)
    automaton = HybridAutomaton(straight_planner, infeasible_at({20}), timing, env_counter)
    fragment = automaton.simulate(0, START, 12.0)
    assert fragment.labels.count(Label.RPL) == 1
    rpl = next(e for e in fragment.events if e.label is Label.RPL)
    assert rpl.time_s == pytest.approx(4.0)  # the paper's replan at 4 s
    assert rpl.pre.delta is Delta.PLUS and "env #20" in rpl.cause
    after = [e for e in fragment.events if e.time_s > rpl.time_s + 1e-9 and e.label is Label.PL]
    assert after[0].time_s == pytest.approx(5.0) and after[0].pre.mode is Mode.SAFE
    assert after[0].post.mode is Mode.TRACK and after[0].post.delta is Delta.NOT
    # the next periodic plan is tau_pl after the post-safety plan, past the horizon here
    assert [e.time_s for e in after] == [pytest.approx(5.0)]
    safe = [p for p in fragment.pieces if p.istate.mode is Mode.SAFE]
    assert sum(p.dur_s for p in safe) == pytest.approx(1.0)
    speeds = np.concatenate([p.samples.speed_mps for p in safe if p.samples is not None])
    np.testing.assert_allclose(speeds[-1], 16.75 - 4.0 * 1.0)  # default safety mode: brake at 4 m/s^2
    assert np.all(np.diff(speeds) <= 0.0)
    check_fragment_structure(fragment, 12.0)


@settings(derandomize=True, deadline=None, max_examples=25)
@given(
    env_steps=st.integers(1, 4),
    n=st.integers(1, 6),
    safe_extra=st.integers(0, 9),
    bad=st.sets(st.integers(0, 40), max_size=6),
)
def test_firing_laws_hold_for_any_timing(env_steps: int, n: int, safe_extra: int, bad: set[int]) -> None:
    dt = 0.05
    tau_env = env_steps * dt
    timing = AutomatonTiming(tau_env, n * tau_env, tau_env + safe_extra * dt, dt)
    horizon_steps = 80
    horizon = horizon_steps * dt
    planner = CountingPlanner()
    fragment = HybridAutomaton(planner, infeasible_at(bad), timing, env_counter).simulate(0, START, horizon)
    check_fragment_structure(fragment, horizon)
    record_case(f"rpl transitions: {min(fragment.labels.count(Label.RPL), 2)}")
    # env: exactly every tau_env, from the start, whatever else happens
    env_times = fragment.times_s(Label.ENV)
    np.testing.assert_allclose(env_times, tau_env * np.arange(1, env_times.size + 1), atol=1e-9)
    assert env_times.size == horizon_steps // env_steps
    for i, event in enumerate(fragment.events):
        if event.label is Label.RPL:
            # rpl only when Delta = + while tracking, and right after the check that set it
            assert event.pre.delta is Delta.PLUS and event.pre.mode is Mode.TRACK
            # safety mode lasts tau_safe, then the pl that ends it
            end = next((e for e in fragment.events[i + 1:] if e.label is not Label.ENV), None)
            if event.time_s + timing.tau_safe_s <= horizon + 1e-9:
                assert end is not None and end.label is Label.PL
                assert end.time_s - event.time_s == pytest.approx(timing.tau_safe_s)
        elif event.pre.mode is Mode.TRACK and event.pre.delta is Delta.PLUS:
            raise AssertionError(f"{event.label} fired at {event.time_s} while rpl was enabled")
        if event.label is Label.PL and event.pre.mode is Mode.TRACK:
            # periodic pl: Delta = not and exactly tau_pl after the previous pl
            assert event.pre.delta is Delta.NOT
            assert event.pre.clock(Clock.PL) == timing.pl_steps
    # a state left with Delta = + while tracking is always followed by rpl at the same instant
    for before, event in zip(fragment.pieces[:-1], fragment.events, strict=True):
        if before.fstate.delta is Delta.PLUS and before.fstate.mode is Mode.TRACK:
            assert event.label is Label.RPL and before.dur_s == 0.0
    pl_count = fragment.labels.count(Label.PL)
    assert len(planner.calls) == pl_count + 1
    if not bad:
        np.testing.assert_allclose(fragment.times_s(Label.PL), timing.tau_pl_s * np.arange(1, pl_count + 1))
        assert pl_count == horizon_steps // (n * env_steps)


def test_infeasible_initial_plan_goes_to_safety_mode_at_time_zero() -> None:
    fragment = HybridAutomaton(straight_planner, infeasible_at({0}), AutomatonTiming(0.2, 1.0, 0.4, 0.05),
                               env_counter).simulate(0, START, 1.0)
    assert fragment.events[0].label is Label.RPL and fragment.events[0].time_s == 0.0
    assert fragment.pieces[0].dur_s == 0.0


def test_user_safety_mode_replaces_the_default() -> None:
    def to_right_lane(env: object, vehicle: VehicleState) -> SafetyManoeuvre:
        # a smooth 6 m move over 38 m (a -6 m step reference would saturate the steering and
        # spin the physical, saturated plant; the linear loop used to absorb it)
        move = lane_change_reference(vehicle.x_m, vehicle.y_m, -6.0 - vehicle.y_m, 38.0)
        return SafetyManoeuvre(move, 0.0, description="jump to the right lane")

    automaton = HybridAutomaton(straight_planner, infeasible_at({1}), AutomatonTiming(0.2, 7.8, 3.0, 0.01),
                                env_counter, safety_mode=to_right_lane)
    fragment = automaton.simulate(0, START, 3.1)  # safety mode from 0.2 s to 3.2 s
    rpl = next(e for e in fragment.events if e.label is Label.RPL)
    assert "jump to the right lane" in rpl.cause
    assert fragment.fstate.mode is Mode.SAFE
    assert fragment.fstate.vehicle.y_m == pytest.approx(-6.0, abs=0.05)
    assert fragment.fstate.vehicle.speed_mps == 16.75


def test_transition_table_is_data() -> None:
    table = transition_table(AutomatonTiming(0.2, 7.8, 1.0, 0.01))
    assert [t.label for t in table] == [Label.ENV, Label.RPL, Label.PL, Label.PL]
    assert table[0].guard.describe(0.01) == "t_env = 0.2 s"
    assert table[3].guard.describe(0.01) == "t_pl = 7.8 s and Delta = not and mode = track"
    assert table[1].reset.safety and table[3].reset.replan and table[0].reset.environment


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"tau_pl_s": 0.7}, "tau_pl_s"),
        ({"tau_pl_s": 0.0}, "tau_pl_s"),
        ({"tau_safe_s": 0.1}, "tau_safe_s"),
        ({"tau_safe_s": 0.205}, "tau_safe_s"),
        ({"tau_env_s": 0.0}, "tau_env_s"),
        ({"tau_env_s": 0.015}, "tau_env_s"),
        ({"dt_s": 0.0}, "dt_s"),
        ({"dt_s": -0.01}, "dt_s"),
    ],
)
def test_bad_timing(kwargs: dict, field: str) -> None:
    with pytest.raises(HybridConfigError, match=f"^{field} = "):
        AutomatonTiming(**({"tau_env_s": 0.2, "tau_pl_s": 7.8, "tau_safe_s": 1.0, "dt_s": 0.01} | kwargs))


def test_bad_callables_and_answers() -> None:
    with pytest.raises(HybridConfigError, match=r"^planner = "):
        HybridAutomaton("not a planner", always_feasible)  # type: ignore[arg-type]  # the wrong type is the point
    with pytest.raises(HybridConfigError, match=r"^accel_fraction = "):
        HybridAutomaton(straight_planner, always_feasible, accel_fraction=2.0)
    bad_fcu = HybridAutomaton(straight_planner, lambda env, vehicle, plan: "yes")  # type: ignore[arg-type, return-value]
    with pytest.raises(HybridConfigError, match=r"^feasibility = "):
        bad_fcu.simulate(None, START, 1.0)
    backwards = HybridAutomaton(lambda env, vehicle: [[0.0, 0.0], [-1.0, 0.0]], always_feasible)
    with pytest.raises(HybridConfigError, match=r"^waypoints_m = "):
        backwards.simulate(None, START, 1.0)
    with pytest.raises(HybridConfigError, match=r"^horizon_s = "):
        HybridAutomaton(straight_planner, always_feasible).simulate(None, START, 0.005)
