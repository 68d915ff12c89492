"""Example 2 (overtaking a bicycle before a T-intersection): planner against both baselines."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import reach
from rapq_verify.errors import ConfigError
from rapq_verify.overtaking import (
    POLICIES,
    OvertakingConfig,
    OvertakingModel,
    OvertakingResult,
    build_overtaking,
    run_overtaking,
)
from rapq_verify.rau import RiskThresholds, combine


@pytest.fixture(scope="module")
def paper_model() -> OvertakingModel:
    return build_overtaking(OvertakingConfig(), use_cache=False)


@pytest.fixture(scope="module")
def paper_run(paper_model: OvertakingModel) -> OvertakingResult:
    return run_overtaking(paper_model)


@pytest.fixture(scope="module")
def clear_run() -> OvertakingResult:
    """The side-road car surely turns left (ahead of the ego): nobody comes down the overtaking lane."""
    model = build_overtaking(OvertakingConfig(p_turn_right=0.0, p_turn_left=1.0), use_cache=False)
    return run_overtaking(model)


@pytest.fixture(scope="module")
def fast_model() -> OvertakingModel:
    """Althoff's ego speed (16 m/s): the planner wants to overtake and the check replans."""
    return build_overtaking(OvertakingConfig(ego_speed_mps=16.0), use_cache=False)


SMALL: dict[str, Any] = dict(horizon_s=4.0, preview_s=2.0, tau_env_s=0.5, plan_columns=4)


def test_defaults_are_the_papers_parameters() -> None:
    cfg = OvertakingConfig()
    assert (cfg.preview_s, cfg.tau_env_s, cfg.gamma, cfg.alpha, cfg.horizon_s) == (3.0, 0.45, 0.22, 0.25, 10.0)
    assert cfg.ego_speed_mps == 5.0
    assert (cfg.ego_length_m, cfg.ego_width_m) == (3.5, 2.0)
    assert (cfg.bicycle_length_m, cfg.bicycle_width_m) == (2.0, 1.0)
    assert (cfg.car_length_m, cfg.car_width_m) == (2.0, 2.0)
    assert (cfg.overtake_out_m, cfg.overtake_back_m) == ((20.0, 60.0), (85.0, 125.0))
    assert cfg.n_updates == 23 and cfg.n_intervals == 20


def test_model_uses_the_configured_bodies_and_weights() -> None:
    cfg = OvertakingConfig(bicycle_length_m=2.5, car_width_m=1.8, p_turn_right=0.3, p_turn_left=0.7, **SMALL)
    sc = build_overtaking(cfg, use_cache=False).scenario
    assert (sc.bicycle.body.length_m, sc.bicycle.body.width_m) == (2.5, 1.0)
    assert (sc.side_car.body.length_m, sc.side_car.body.width_m) == (2.0, 1.8)
    assert [(h.name, h.p_weight) for h in sc.side_car.hypotheses] == [("turn_right", 0.3), ("turn_left", 0.7)]


def test_judged_properties_with_the_papers_parameters(paper_run: OvertakingResult) -> None:
    """Planner never riskier than always-overtake in any interval; progress at least never-overtake's."""
    planner = paper_run.p_collision_sum("planner")
    always = paper_run.p_collision_sum("always_overtake")
    assert planner.shape == always.shape == (20,)
    assert np.all(planner <= always), np.nonzero(planner > always)[0]
    assert paper_run.progress_m("planner") >= paper_run.progress_m("never_overtake")
    # always-overtake does meet the traffic: the comparison is not between zeros
    assert always.max() > 0.05


def test_planner_overtakes_when_the_overtaking_lane_stays_clear(clear_run: OvertakingResult) -> None:
    planner = clear_run.runs["planner"]
    # the LQR-tracked ego overshoots the overtaking lane's centre line by centimetres only
    assert 3.5 <= planner.d_m.max() <= 3.5 + 0.15
    assert any(e.kind in ("pl", "rpl") and e.lane == 1 for e in clear_run.events)
    assert clear_run.progress_m("planner") > clear_run.progress_m("never_overtake") + 20.0
    assert planner.max_p_collision < clear_run.runs["always_overtake"].max_p_collision
    # the lateral motion follows the decision: in the overtaking lane one lane change later
    cfg = clear_run.config
    start = next(e.time_s for e in clear_run.events if e.lane == 1)
    i = round((start + cfg.lane_change_s) / cfg.control_dt_s)
    assert planner.d_m[i] == pytest.approx(3.5, abs=0.15) and planner.d_m[round(start / cfg.control_dt_s)] == 0.0


@pytest.mark.parametrize("policy", POLICIES)
def test_probabilities_in_unit_interval(paper_run: OvertakingResult, clear_run: OvertakingResult, policy: str) -> None:
    for result in (paper_run, clear_run):
        run = result.runs[policy]
        assert run.p_collision.shape == (2, result.config.n_intervals)
        assert np.all((run.p_collision >= 0.0) & (run.p_collision <= 1.0))
        np.testing.assert_allclose(run.p_collision_sum, run.p_collision.sum(axis=0))


def test_collision_probability_agrees_with_maps_built_on_the_fly(paper_model: OvertakingModel,
                                                                 paper_run: OvertakingResult) -> None:
    """The precomputed conflict maps give what reach computes from the geometry directly."""
    cfg, grid = paper_model.config, paper_model.grid
    run = paper_run.runs["always_overtake"]
    per = round(cfg.prediction_dt_s / cfg.control_dt_s)
    p_ego = np.zeros((cfg.n_prediction_steps, grid.n_d * grid.n_s))
    p_ego[: cfg.n_intervals] = grid.plan_occupancy(run.s_m[:-1].reshape(-1, per), run.d_m[:-1].reshape(-1, per))
    preds = [reach.predict(p, paper_model.settings, c) for p, c in zip(paper_model.scenario.participants,
                                                                      paper_model.chains, strict=True)]
    direct = reach.collision_probability(grid.body_regions(paper_model.scenario.ego_body), p_ego, preds)
    np.testing.assert_allclose(direct.p_collision[:, : cfg.n_intervals], run.p_collision, rtol=1e-12, atol=1e-15)
    assert paper_run.participants == ("bicycle", "side_car")


def test_determinism(paper_model: OvertakingModel, paper_run: OvertakingResult) -> None:
    again = run_overtaking(paper_model)
    assert again.events == paper_run.events
    for policy in POLICIES:
        a, b = again.runs[policy], paper_run.runs[policy]
        for name in ("times_s", "s_m", "d_m", "speed_mps", "p_collision", "p_collision_sum"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), (policy, name)
        assert a.progress_m == b.progress_m


def test_baselines_do_what_they_say(paper_model: OvertakingModel, paper_run: OvertakingResult) -> None:
    never, always = paper_run.runs["never_overtake"], paper_run.runs["always_overtake"]
    assert np.all(never.d_m == 0.0)
    assert np.all(np.diff(never.s_m) >= 0.0) and np.all(np.diff(always.s_m) >= 0.0)
    # Althoff's geometry: out over s = 20..60 m, back over 85..125 m
    assert np.all(always.d_m[always.s_m < 20.0] == pytest.approx(0.0, abs=1e-9))
    assert np.all(always.d_m[(always.s_m > 60.5) & (always.s_m < 84.5)] == pytest.approx(3.5, abs=1e-6))
    assert np.all(always.d_m[always.s_m > 125.5] == pytest.approx(0.0, abs=1e-6))
    # always overtakes at full throttle: never slower than the one that stays behind
    assert np.all(always.s_m >= never.s_m - 1e-9)
    assert always.progress_m > never.progress_m


def test_friction_circle_on_the_overtaking_path(paper_model: OvertakingModel, paper_run: OvertakingResult) -> None:
    """sqrt(a_T^2 + a_N^2) <= 5 m/s^2 along Althoff's curved path (a_N = v^2 / rho)."""
    run = paper_run.runs["always_overtake"]
    dt = paper_model.config.control_dt_s
    a_t = np.diff(run.speed_mps) / dt
    path = paper_model.overtaking_path
    sigma = np.interp(run.s_m[:-1], path.xy_m[:, 1], path.s_m)
    a_n = run.speed_mps[:-1] ** 2 / path.radius_m(sigma)
    assert np.max(np.hypot(a_t, a_n)) <= 5.0 + 0.05
    assert np.max(a_n) > 1.0  # the lane changes do load the friction circle


def test_end_to_end_small_configuration() -> None:
    cfg = OvertakingConfig(**SMALL)
    result = run_overtaking(build_overtaking(cfg, use_cache=False))
    assert result.config is cfg
    assert result.interval_start_s.shape == result.interval_end_s.shape == (8,)
    np.testing.assert_allclose(result.interval_end_s - result.interval_start_s, 0.5)
    assert len(result.events) == cfg.n_updates == 8
    np.testing.assert_allclose([e.time_s for e in result.events], 0.5 * np.arange(8))
    lane = 0
    for event in result.events:
        assert event.kind in ("env", "pl", "rpl")
        assert (event.lane != lane) == (event.kind in ("pl", "rpl"))
        lane = event.lane
    for policy in POLICIES:
        run = result.runs[policy]
        assert run.times_s.shape == run.s_m.shape == run.d_m.shape == run.speed_mps.shape == (81,)
        assert run.times_s[-1] == pytest.approx(4.0)
        assert np.all(run.speed_mps >= 0.0) and np.all(run.speed_mps <= 20.0)
        assert np.all((run.d_m >= -1e-12) & (run.d_m <= 3.5 + 1e-12))
        assert run.progress_m == run.s_m[-1] > 0.0
        assert set(run.timings_s) == {"simulate", "evaluate"}
    assert set(result.timings_s) == {"rau", "plan", "planner_total", "baselines", "evaluate", "total"}
    with pytest.raises(ConfigError, match="policy"):
        result.progress_m("sometimes_overtake")  # type: ignore[arg-type]  # deliberately no policy


def test_results_are_read_only(paper_run: OvertakingResult) -> None:
    run = paper_run.runs["planner"]
    with pytest.raises(ValueError):
        run.p_collision[0, 0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        run.progress_m = 0.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        paper_run.runs["planner"] = run  # type: ignore[index]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(gamma=1.0), r"gamma = 1\.0: expected a discount factor in \(0, 1\)"),
        (dict(alpha=-0.1), r"alpha = -0\.1"),
        (dict(preview_s=0.0), r"preview_s = 0\.0"),
        (dict(ego_speed_mps=25.0), r"ego_speed_mps = 25\.0"),
        (dict(p_turn_right=0.6), r"p_turn_left = 0\.5: expected 1 - p_turn_right"),
        (dict(p_turn_right=1.5, p_turn_left=-0.5), r"p_turn_right = 1\.5"),
        (dict(tau_env_s=4.0), r"tau_env_s = 4\.0: expected an update period <= preview_s"),
        (dict(tau_env_s=0.47), r"tau_env_s = 0\.47: expected a positive multiple of control_dt_s"),
        (dict(horizon_s=10.2), r"horizon_s = 10\.2: expected a positive multiple of prediction_dt_s"),
        (dict(lane_change_s=1.5), r"lane_change_s = 1\.5: .*friction circle"),
        (dict(overtake_back_m=(50.0, 90.0)), r"overtake_back_m = \(50\.0, 90\.0\)"),
        (dict(overtake_out_m=(60.0, 20.0)), r"overtake_out_m = \(60\.0, 20\.0\)"),
        (dict(p_lead_quantile=0.5), r"p_lead_quantile = 0\.5"),
        (dict(n_inputs=1), r"n_inputs = 1"),
        (dict(plan_columns=0), r"plan_columns = 0"),
        (dict(grid_dd_m=0.3), r"grid_dd_m = 0\.3"),
        (dict(grid_ds_m=3.0), r"grid_ds_m = 3\.0"),
        (dict(thresholds=0.1), r"thresholds = 0\.1: expected a RiskThresholds"),
        (dict(method="newton"), r"method = 'newton'"),
    ],
)
def test_config_errors(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        OvertakingConfig(**kwargs)


def test_build_errors() -> None:
    with pytest.raises(ConfigError, match=r"horizon_s = 12\.0: .*stays on the 200 m road"):
        build_overtaking(OvertakingConfig(horizon_s=12.0), use_cache=False)
    with pytest.raises(ConfigError, match="config"):
        build_overtaking({"horizon_s": 4.0}, use_cache=False)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="model"):
        run_overtaking(OvertakingConfig())  # type: ignore[arg-type]


def test_thresholds_are_the_documented_ones() -> None:
    assert OvertakingConfig().thresholds == RiskThresholds(tau_p=0.01, p_negligible=1e-3)


def test_feasibility_witnesses_are_entries_into_the_high_risk_set(fast_model: OvertakingModel) -> None:
    """Every FCU witness is the tracked ego centre entering a cell whose conflict probability,
    recomputed from reach, is at least tau_p in that interval; a clear plan has none."""
    result = run_overtaking(fast_model)
    cfg, grid = fast_model.config, fast_model.grid
    preds = [reach.predict(p, fast_model.settings, c) for p, c in zip(fast_model.scenario.participants,
                                                                     fast_model.chains, strict=True)]
    regions = grid.body_regions(fast_model.scenario.ego_body)
    conflict = combine(*(reach.occupancy_map(p, fast_model.settings, regions).apply(pr)
                         for p, pr in zip(fast_model.scenario.participants, preds, strict=True))).reshape((-1,) + grid.shape)
    replans = [e for e in result.events if e.kind == "rpl" and e.rejected is not None]
    assert replans, "the 16 m/s run exercises the replan"
    planned = [e for e in result.events if e.check is not None]
    reach_m = 0.5 * 20.0 * cfg.check_dt_s + grid.ds_m      # a sample's box: half a step at <= 20 m/s, and a cell
    for event in planned:
        for witness in (event.check, event.rejected):
            if witness is None or witness.p_conflict == 0.0:
                continue
            # a sample on an interval's boundary belongs to both intervals (closed in time)
            ks = sorted({int(np.floor(witness.time_s / cfg.prediction_dt_s + e)) for e in (-1e-9, 1e-9)})
            row = int(np.floor((witness.d_m - grid.d_range_m[0]) / grid.dd_m))
            j0 = max(int(np.floor((witness.s_m - reach_m) / grid.ds_m)), 0)
            j1 = min(int(np.ceil((witness.s_m + reach_m) / grid.ds_m)), grid.n_s)
            near = conflict[ks[0]:ks[-1] + 1, max(row - 1, 0):row + 2, j0:j1]
            assert near.max() >= cfg.thresholds.tau_p
            assert witness.p_conflict >= cfg.thresholds.tau_p
            window = (cfg.n_prediction_steps * cfg.prediction_dt_s if witness.lane == 1
                      else event.time_s + cfg.preview_s)
            assert event.time_s <= witness.time_s <= window + 1e-9
        assert event.check is not None and event.check.lane == event.lane
    for event in replans:
        assert event.rejected is not None and event.check is not None
        assert event.rejected.lane != event.lane
        assert event.rejected.p_conflict >= cfg.thresholds.tau_p > 0.0
        # replanned to a lane that is clear of R_h, or meets it later
        assert event.check.p_conflict == 0.0 or event.check.time_s > event.rejected.time_s


def test_fcu_high_risk_set_is_the_cells_at_or_above_tau_p(fast_model: OvertakingModel) -> None:
    """R_h's merged boxes cover exactly the grid cells whose conflict probability is >= tau_p."""
    from rapq_verify.overtaking import _risk_set, _rau_predict
    rau = _rau_predict(fast_model)
    risk = _risk_set(fast_model, rau)
    grid, cfg = fast_model.grid, fast_model.config
    covered = np.zeros(rau.conflict.shape, dtype=bool)
    for b in range(len(risk)):
        k = round(risk.t_start_s[b] / cfg.prediction_dt_s)
        r = round((risk.y_min_m[b] - grid.d_range_m[0]) / grid.dd_m)
        j0 = round((risk.x_min_m[b] - grid.s_range_m[0]) / grid.ds_m)
        j1 = round((risk.x_max_m[b] - grid.s_range_m[0]) / grid.ds_m)
        assert not covered[k, r, j0:j1].any(), "boxes do not overlap"
        covered[k, r, j0:j1] = True
        assert risk.p_collision[b] == rau.conflict[k, r, j0:j1].max()
    np.testing.assert_array_equal(covered, rau.conflict >= cfg.thresholds.tau_p)
    assert len(risk) > 0


def test_config_from_mapping_rejects_unknown_keys() -> None:
    cfg = OvertakingConfig.from_mapping({"alpha": 0.0, "overtake_out_m": [25.0, 60.0],
                                         "thresholds": {"tau_p": 0.05, "p_negligible": 0.0}})
    assert cfg.alpha == 0.0 and cfg.overtake_out_m == (25.0, 60.0)
    assert cfg.thresholds == RiskThresholds(tau_p=0.05, p_negligible=0.0)
    with pytest.raises(ConfigError, match=r"^preveiw_s = 3\.0: expected one of the OvertakingConfig fields"):
        OvertakingConfig.from_mapping({"preveiw_s": 3.0})
    with pytest.raises(ConfigError, match=r"thresholds\.tau = 0\.1"):
        OvertakingConfig.from_mapping({"thresholds": {"tau": 0.1}})
    with pytest.raises(ConfigError, match=r"gamma = 2\.0"):
        OvertakingConfig.from_mapping({"gamma": 2.0})


@settings(max_examples=300, deadline=None)
@given(v=st.floats(0.0, 25.0), u=st.floats(-1.0, 1.0), radius=st.one_of(st.just(math.inf), st.floats(1.0, 1e4)))
def test_scalar_acceleration_is_the_ego_models(v: float, u: float, radius: float) -> None:
    """The closed loops' scalar acceleration equals reach's vectorised ego model."""
    from rapq_verify.overtaking import _accel
    model = reach.Example2EgoModel()
    assert _accel(model, v, u, radius) == pytest.approx(float(model.accel_mps2(v, u, radius)), rel=1e-12, abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(v=st.floats(0.5, 20.0), wanted=st.floats(-8.0, 8.0), a_normal=st.floats(0.0, 4.9))
def test_input_level_is_the_largest_within_the_wanted_acceleration(v: float, wanted: float, a_normal: float) -> None:
    """The bisection over input levels picks what a search over all levels picks."""
    from rapq_verify.overtaking import _Ego, _heun
    ego_model = reach.Example2EgoModel()
    levels = np.linspace(-1.0, 1.0, 41)
    radius = v * v / a_normal if a_normal > 1e-12 else math.inf
    acc = ego_model.accel_mps2(v, levels, radius)
    ok = np.nonzero(acc <= wanted)[0]
    expected = float(levels[int(ok[-1]) if ok.size else 0])
    ego = _Ego.__new__(_Ego)
    ego.model, ego.dt, ego.levels = ego_model, 0.05, levels
    ego.t, ego.s, ego.v, ego.d = np.zeros(2), np.zeros(2), np.array([v, 0.0]), np.zeros(2)
    ego.step(0, wanted, a_normal, 0.0)
    assert (ego.s[1], ego.v[1]) == _heun(ego_model, 0.0, v, expected, radius, 0.05)


def test_every_automaton_check_is_recorded_with_its_tube(paper_run: OvertakingResult) -> None:
    """The planner's FCU records: one per env and pl transition, each with the nominal and the tube
    verdict; the tube (around the linear run, which the unsaturated nominal run is) meets R_h
    whenever the nominal run does."""
    run = paper_run.runs["planner"]
    cfg = paper_run.config
    assert len(run.fcu) >= 2 * (cfg.n_updates - 1)          # env + pl at every update after the first
    for record in run.fcu:
        assert record.tube is not None and record.tube_footprints is not None
        if not record.nominal.feasible:
            assert not record.tube.feasible
        fp = record.tube_footprints
        assert np.all(fp.width_m >= 0.01) and np.all(np.diff(fp.t_s) > 0)
    assert all(len(p.fcu) == 0 for name, p in paper_run.runs.items() if name != "planner")
