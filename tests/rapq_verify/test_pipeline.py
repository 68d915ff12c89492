"""Example 1 end to end: the paper's judged figures, automaton timing, determinism."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import hybrid
from rapq_verify.errors import ConfigError
from rapq_verify.fcu import FeasibilityChecker
from rapq_verify.highway import HighwayScenario, Vehicle, paper_highway
from rapq_verify.mdp import GridSpec
from rapq_verify.pipeline import (HighwaySettings, _footprints_of, assess_risk, check_plan, plan_waypoints, run_highway,
                                  run_many)


@pytest.fixture(scope="module")
def averse():
    return run_many(10, seed=0, settings=HighwaySettings(alpha=0.2))


@pytest.fixture(scope="module")
def neutral():
    return run_many(10, seed=0, settings=HighwaySettings(alpha=0.0))


def test_no_collision_in_any_of_ten_runs(averse, neutral) -> None:
    for runs in (averse, neutral):
        assert runs.collisions == 0
        assert all(r.min_clearance_m > 0 for r in runs.runs)


def test_fcu_detects_an_infeasible_plan_and_a_replan_follows(averse) -> None:
    for run in averse.runs:
        first = run.first_infeasible()
        assert first is not None
        labels = [(t, label) for t, label, _ in run.events if label in ("rpl", "pl")]
        rpl = next(t for t, label in labels if label == "rpl")
        assert rpl == pytest.approx(first.time_s)
        # the replan (pl after the safety mode) follows tau_safe later
        assert any(label == "pl" and t == pytest.approx(rpl + run.settings.tau_safe_s) for t, label in labels)
        w = (first.nominal if not first.nominal.feasible else first.tube).witness
        assert w.p_collision > run.settings.p_threshold and w.time_s >= first.time_s


def test_the_car_follows_the_plans_it_is_checked_on(averse, neutral) -> None:
    """The FCU checks the reference the vehicle tracks, and the vehicle stays close to it.

    (Whether risk aversion narrows the lateral band is a measured figure of
    ``bench/fidelity.py``, not a property the software can promise.)
    """
    # over all runs and times, as bench/fidelity.py measures it (there: 0.14 m over 200 runs)
    dev = np.concatenate([r.plan_deviation_m for runs in (averse, neutral) for r in runs.runs])
    assert dev.size > 0 and np.median(dev) <= 0.3
    for runs in (averse, neutral):
        for run in runs.runs:
            for plan in run.plans:
                assert plan.controller.turn_columns > 1        # lane changes are manoeuvres, not one-cell jumps
                x, y = plan.waypoints_m[:, 0], plan.waypoints_m[:, 1]
                assert np.all(np.diff(x) > 0) and np.all(np.abs(np.diff(y)) < run.settings.fcu_horizon_s)
    assert np.all(averse.y_q10_m <= averse.y_mean_m + 1e-9) and np.all(averse.y_mean_m <= averse.y_q90_m + 1e-9)


def test_env_fires_every_tau_env_and_plans_are_certified(averse) -> None:
    run = averse.runs[0]
    env = np.array([t for t, label, _ in run.events if label == "env"])
    assert np.allclose(np.diff(env), run.settings.tau_env_s)
    assert env[0] == pytest.approx(run.settings.tau_env_s) and env[-1] == pytest.approx(run.settings.horizon_s)
    assert all(p.result.certificate.relative <= 1e-8 for p in run.plans)
    # every env transition runs the FCU on the tracked plan (or records it idle in safety mode)
    causes = [c for _, label, c in run.events if label == "env"]
    assert all("FCU at t" in c or "FCU idle in safety mode" in c for c in causes)
    assert len(run.fcu) == sum("FCU at t" in c for c in causes) + len(run.plans)


def test_same_seed_same_run_and_another_seed_differs() -> None:
    a, b, c = run_highway(seed=3), run_highway(seed=3), run_highway(seed=4)
    assert np.array_equal(a.y_m, b.y_m) and a.events == b.events
    assert not np.array_equal(a.y_m, c.y_m)


def test_end_to_end_on_a_small_grid() -> None:
    # a shorter preview (24 columns, 84 m) and one static obstacle in the ego's lane
    grid = GridSpec(rows=11, cols=24, cell_width_m=2.0, cell_length_m=3.5, y_min_m=-11.0, x_min_m=-1.75)
    scenario = HighwayScenario(grid=grid, ego_x_m=0.0, ego_y_m=0.0, ego_speed_mps=16.75,
                               vehicles=(Vehicle(80.0, 0.0, 0.0),), rewards=paper_highway().rewards, gamma=0.3)
    for seed in (0, 1):
        run = run_highway(scenario, HighwaySettings(horizon_s=10.0, n_plan=24, fcu_horizon_s=3.0), seed=seed)
        assert not run.collided and run.min_clearance_m > 0
        assert run.x_m[-1] > 120.0
        # it passed the obstacle beside it (|y| > 2 m + 1 m of ego half-width), not through it
        at = np.argmin(np.abs(run.x_m - 80.0))
        assert abs(run.y_m[at]) > 3.0


@pytest.mark.parametrize("kwargs, match", [
    (dict(alpha=-1.0), r"alpha = -1\.0"),
    (dict(tau_env_s=0.0), r"tau_env_s = 0\.0"),
    (dict(n_plan=0), r"n_plan = 0"),
    (dict(p_threshold=1.5), r"p_threshold = 1\.5"),
    (dict(n_samples=0), r"n_samples = 0"),
    (dict(speed_walk_mps=-0.1), r"speed_walk_mps = -0\.1"),
])
def test_bad_settings(kwargs, match) -> None:
    with pytest.raises(ConfigError, match=match):
        HighwaySettings(**kwargs)


def test_no_traffic_at_all() -> None:
    import dataclasses

    run = run_highway(dataclasses.replace(paper_highway(), vehicles=()), HighwaySettings(horizon_s=3.0), seed=0)
    assert not run.collided and run.min_clearance_m == np.inf and run.first_infeasible() is None


def test_a_vehicle_overlapping_the_ego_at_t0_is_a_violation_with_a_witness() -> None:
    import dataclasses

    scenario = dataclasses.replace(paper_highway(), vehicles=(Vehicle(0.0, 1.0, 16.75),))
    run = run_highway(scenario, HighwaySettings(horizon_s=3.0), seed=0)
    assert run.collided and run.first_collision_s == 0.0 and run.min_clearance_m < 0
    bad = run.first_infeasible()
    assert bad is not None and bad.nominal.witness is not None
    w = bad.nominal.witness
    assert w.time_s == 0.0 and w.p_collision > 0.9 and w.ego_xy_m == (0.0, 1.0)


def test_convex_planner_falls_back_at_paper_magnitudes_and_records_why() -> None:
    run = run_highway(settings=HighwaySettings(horizon_s=1.0, method="convex"), seed=0)
    assert run.plans and all(p.result.solver == "value-iteration" for p in run.plans)
    assert all((p.result.fallback_reason or "").startswith("convex-exact/CLARABEL (range)") for p in run.plans)
    assert all(p.result.certificate.relative <= 1e-8 for p in run.plans)
    with pytest.raises(ConfigError, match=r"method = 'newton'"):
        HighwaySettings(method="newton")  # type: ignore[arg-type]  # the wrong value is the point


def test_the_safety_mode_goes_on_with_the_plan_unless_something_else_is_safer() -> None:
    import hybrid
    from rapq_verify.fcu import FeasibilityChecker, RiskSet
    from rapq_verify.pipeline import safest_lane_manoeuvre, safety_horizon_s

    settings = HighwaySettings()
    assert safety_horizon_s(settings, 16.75, 4.0) == pytest.approx(5.2)      # tau_safe + 16.75 / 4, in FCU samples
    assert safety_horizon_s(settings, 40.0, 4.0) == pytest.approx(settings.fcu_horizon_s)
    tracker, checker = hybrid.LateralTracker(), FeasibilityChecker(settings.p_threshold)
    ego = hybrid.VehicleState(0.0, 0.0, 0.0, 0.0, 0.0, 16.75)
    plan = hybrid.manoeuvre.lane_change_reference(0.0, 0.0, 2.0, 40.0)
    free = safest_lane_manoeuvre(checker, tracker, settings, 0.0, ego, RiskSet.empty(), (-6.0, 0.0, 6.0),
                                 current=plan)
    assert free.reference is plan and free.decel_mps2 == 0.0
    # a high-risk box on the plan's path 2-3 s ahead: the car holds its lane (y = 0) instead, at speed
    box = RiskSet(np.array([2.0]), np.array([3.0]), np.array([30.0]), np.array([60.0]), np.array([1.3]),
                  np.array([3.0]), np.array([0.9]), np.array([[6, 9]]))
    blocked = safest_lane_manoeuvre(checker, tracker, settings, 0.0, ego, box, (-6.0, 0.0, 6.0), current=plan)
    assert blocked.reference is not plan and blocked.decel_mps2 == 0.0
    assert "y = 0 m at constant speed" in blocked.description


def test_a_body_beyond_the_road_edge_is_a_road_departure() -> None:
    """The ego starts with its 2 m body half off the 22 m road (centre 0.2 m inside the edge)."""
    scenario = paper_highway()
    edge = dataclasses.replace(scenario, ego_y_m=scenario.grid.y_min_m + 0.2)
    run = run_highway(edge, HighwaySettings(horizon_s=0.4), seed=0)
    assert run.first_off_road_s == 0.0
    inside = run_highway(scenario, HighwaySettings(horizon_s=0.4), seed=0)
    assert inside.first_off_road_s is None


def test_the_fcu_tube_from_a_handed_over_run_equals_the_tube_from_its_own_simulation() -> None:
    # check_plan hands reach_tube the tracked run when it reached no limit; the tube's
    # footprints must be those of a tube that simulates its own linear nominal
    scenario, settings = paper_highway(), HighwaySettings()
    tracker, checker = hybrid.LateralTracker(), FeasibilityChecker(settings.p_threshold)
    settled = dataclasses.replace(scenario.initial_state(), yaw_rad=0.0, sideslip_rad=0.0, yaw_rate_radps=0.0)
    saturated = []
    for ego in (settled, scenario.initial_state()):
        risk = assess_risk(scenario, settings, 0.0, ego, scenario.predicted())
        reference = plan_waypoints(scenario, settings, ego, scenario.predicted(), np.random.default_rng(0), tracker)[1]
        run = hybrid.simulate_tracking(tracker, reference, ego, settings.fcu_horizon_s, settings.fcu_dt_s)
        saturated.append(bool(run.saturated.any()))
        nominal, _tube, footprints = check_plan(checker, tracker, settings, 0.0, ego, reference, risk, run=run)
        own = hybrid.reach_tube(tracker, reference,
                                hybrid.Zonotope.box(ego.lateral, np.array([settings.tube_initial_m, 0.0, 0.0, 0.0])),
                                ego.x_m, ego.speed_mps, settings.fcu_dt_s, run.time_s.size - 1,
                                np.array(settings.tube_disturbance))
        lo, hi = own.interval_hull()
        assert footprints is not None
        np.testing.assert_array_equal(footprints.y_m, (lo[:, 0] + hi[:, 0]) / 2)
        np.testing.assert_array_equal(footprints.x_m, own.x_m)
        again = checker.check(_footprints_of(run, 0.0, 1, hybrid.EGO_LENGTH_M, hybrid.EGO_WIDTH_M), risk)
        assert nominal.feasible == again.feasible and np.array_equal(nominal.pairs, again.pairs)
    assert saturated == [False, True]     # the settled car's run is handed over, Table II's is not
