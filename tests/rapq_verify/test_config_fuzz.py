"""Fuzzing the typed configs: any value of any type either builds or raises the package's ConfigError.

Never a TypeError, ValueError or traceback from inside numpy, scipy or cvxpy.
"""

from __future__ import annotations


import numpy as np
from hypothesis import given, settings, strategies as st

from rapq_verify.errors import ConfigError, VerifyError
from rapq_verify.fcu import FeasibilityChecker, Footprints, RiskSet
from rapq_verify.highway import Vehicle, paper_highway
from rapq_verify.mdp import ControllerModel, GridSpec, LocalMDP, Transitions
from rapq_verify.pipeline import HighwaySettings
from rapq_verify.planner import ConvexSettings, draw_preview_samples, solve
from rapq_verify.rau import PredictedVehicle, RiskThresholds
from rapq_verify.rewards import Normal, RewardModel, TruncatedNormal

FUZZ = settings(derandomize=True, deadline=None, max_examples=150)

anything = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5), st.lists(st.floats(-5, 5), max_size=3), st.just(np.float64(np.nan)), st.just(np.int64(3)),
    st.just(-0.0), st.just(1e308), st.just(object()),
)


def _builds_or_config_error(make) -> None:
    try:
        make()
    except ConfigError:
        pass


@FUZZ
@given(field=st.sampled_from(["rows", "cols", "cell_width_m", "cell_length_m", "y_min_m", "x_min_m"]), value=anything)
def test_grid_spec(field, value) -> None:
    _builds_or_config_error(lambda: GridSpec(**{"rows": 3, "cols": 4, field: value}))


@FUZZ
@given(field=st.sampled_from(["p_straight_success", "p_turn_success", "turn_columns", "p_turn_short", "source",
                              "turn_sweep"]), value=anything)
def test_controller(field, value) -> None:
    _builds_or_config_error(lambda: ControllerModel(**{field: value}))


@FUZZ
@given(mean=anything, std=anything, low=anything, high=anything)
def test_reward_distributions(mean, std, low, high) -> None:
    _builds_or_config_error(lambda: Normal(mean, std))
    _builds_or_config_error(lambda: TruncatedNormal(mean, std, low, high))


@FUZZ
@given(name=st.sampled_from(["sa", "un", "tg", "hr", "lr"]), key=st.sampled_from(["mean", "std", "low", "high"]),
       value=anything)
def test_reward_model_from_mapping(name, key, value) -> None:
    data = {"sa": {"mean": 0, "std": 0.1}, "un": {"mean": 1e4, "std": 0.1}, "tg": {"mean": -1e4, "std": 0.1},
            "hr": {"mean": 1e3, "std": 1, "low": 0, "high": 1e4}, "lr": {"mean": 5, "std": 1, "low": 0, "high": 10}}
    data[name] = dict(data[name], **{key: value})
    _builds_or_config_error(lambda: RewardModel.from_mapping(data))


@FUZZ
@given(field=st.sampled_from(["alpha", "horizon_s", "tau_env_s", "n_plan", "tau_safe_s", "dt_s", "fcu_dt_s",
                              "fcu_horizon_s", "p_threshold", "tube_initial_m", "speed_walk_mps", "lateral_noise",
                              "n_samples", "tube_disturbance", "controller", "accel_fraction", "success_runs",
                              "slip_execution", "shield", "strips_per_row"]), value=anything)
def test_highway_settings(field, value) -> None:
    _builds_or_config_error(lambda: HighwaySettings(**{field: value}))


@FUZZ
@given(field=st.sampled_from(["ego_x_m", "ego_y_m", "ego_speed_mps", "ego_sideslip_rad", "ego_yaw_rate_radps",
                              "goal_rows", "edge_rows", "vehicles"]), value=anything)
def test_highway_scenario(field, value) -> None:
    import dataclasses

    base = paper_highway()
    _builds_or_config_error(lambda: dataclasses.replace(base, **{field: value}))


@FUZZ
@given(field=st.sampled_from(["x_m", "y_m", "speed_mps", "length_m", "width_m"]), value=anything)
def test_vehicles(field, value) -> None:
    _builds_or_config_error(lambda: Vehicle(**{"x_m": 1.0, "y_m": 0.0, field: value}))
    _builds_or_config_error(lambda: PredictedVehicle(**{"x_m": 1.0, "y_m": 0.0, "speed_mps": 1.0, field: value}))


@FUZZ
@given(tau=anything, low=anything)
def test_thresholds_and_checker(tau, low) -> None:
    _builds_or_config_error(lambda: RiskThresholds(tau_p=tau, p_negligible=low))
    _builds_or_config_error(lambda: RiskThresholds(tau_p=0.2, p_negligible=low))
    _builds_or_config_error(lambda: FeasibilityChecker(p_threshold=tau))
    _builds_or_config_error(lambda: ConvexSettings(max_log_range=tau, certificate_rtol=low))


@FUZZ
@given(value=anything, which=st.sampled_from(["t_s", "x_m", "length_m", "yaw_rad"]))
def test_footprints_and_risk_sets(value, which) -> None:
    base = dict(t_s=[0.0, 1.0], x_m=[0.0, 1.0], y_m=[0.0, 0.0], yaw_rad=[0.0, 0.0], length_m=3.5, width_m=2.0)
    _builds_or_config_error(lambda: Footprints(**dict(base, **{which: value})))
    one = dict(t_start_s=[0.0], t_end_s=[1.0], x_min_m=[0.0], x_max_m=[1.0], y_min_m=[0.0], y_max_m=[1.0],
               p_collision=[0.5], cells=[[0, 0]])
    key = {"t_s": "t_start_s", "x_m": "x_min_m", "length_m": "p_collision", "yaw_rad": "cells"}[which]
    _builds_or_config_error(lambda: RiskSet(**dict(one, **{key: value})))


@FUZZ
@given(alpha=anything, n=anything, gamma=anything)
def test_solver_entry_points(alpha, n, gamma) -> None:
    p = np.zeros((2, 1, 2))
    p[0, 0, 1] = p[1, 0, 0] = 1.0
    mdp = LocalMDP(transitions=Transitions.from_dense(p), safety=np.array([1, 4]),
                   rewards=paper_highway().rewards, gamma=0.5)
    _builds_or_config_error(lambda: solve(mdp, alpha))
    _builds_or_config_error(lambda: draw_preview_samples(mdp, n, 0))
    _builds_or_config_error(lambda: mdp.with_gamma(gamma))


def test_every_package_error_is_a_verify_error() -> None:
    from rapq_verify import errors

    for name in errors.__all__:
        assert issubclass(getattr(errors, name), VerifyError)



# ------------------------------------------------------------------ scenario files, records and files read back

_KEYS = sorted(k for k in __import__("rapq_verify.scenario_files", fromlist=["RANGES"]).RANGES if "[]" not in k
               and k.count(".") <= 2)


@FUZZ
@given(key=st.sampled_from(_KEYS), value=st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                                                   st.integers(-10**30, 10**30), st.just(1e300), st.just(-1e300)))
def test_a_number_in_a_scenario_file_is_in_its_range_or_refused(key, value) -> None:
    """Any number at any key of a scenario file: the scenario builds with it inside its physical range, or
    the file is refused with a ScenarioFileError naming the key (never an exception from numpy or FCL)."""
    from rapq_verify.scenario_files import ScenarioFileError, load, range_of

    kind = "overtaking" if key.startswith("overtaking.") else "highway"
    try:
        scenario = load(kind).with_settings([(key, value)])
    except ScenarioFileError:
        return
    lo, hi = range_of(key)
    container = scenario.to_mapping()
    for step in key.split("."):
        if not isinstance(container, dict) or step not in container:
            return                           # a key the config stores elsewhere (alpha, seed)
        container = container[step]
    assert lo <= container <= hi


_RECORD = {"record_version": 3, "index": 0, "key": "00000-0123456789ab", "variant": 0, "seed": 0,
           "versions": {"numpy": "2"}, "status": "verified", "summary": "verified", "witness": None,
           "programs_built": 0, "timings_s": {"wall": 1.0}, "collided": False, "first_collision_s": None,
           "first_off_road_s": None, "min_clearance_m": 5.0, "n_plans": 1, "n_replans": 1, "n_fcu_checks": 2,
           "n_infeasible": 1, "first_infeasible_s": 0.2, "max_certificate_relative": 1e-12,
           "solvers": {"value-iteration": 1}, "fallbacks": 0, "progress_m": 10.0, "final_speed_mps": 16.75,
           "n_infeasible_at_creation": 0, "n_clear_of_high_risk": 1, "plan_s": [0.1], "lane_change_columns": [11],
           "tracking_deviation_m": [0.0, 0.1], "time_s": [0.0, 0.02], "y_m": [1.0, 0.9]}
_IDENT = {k: _RECORD[k] for k in ("record_version", "key", "index", "variant", "seed")}
json_values = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
                           lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner,
                                                                                         max_size=3), max_leaves=8)


@FUZZ
@given(field=st.sampled_from(sorted(_RECORD)), value=json_values)
def test_a_mutated_record_is_judged_never_crashes(field, value) -> None:
    """The record schema answers (None or why) for any value in any field; it accepts the true record."""
    from rapq_verify.schemas import record_problem

    assert record_problem(_RECORD, "highway", _IDENT) is None
    why = record_problem({**_RECORD, field: value}, "highway", _IDENT)
    assert why is None or isinstance(why, str)
    dropped = record_problem({k: v for k, v in _RECORD.items() if k != field}, "highway", _IDENT)
    assert isinstance(dropped, str)


@FUZZ
@given(data=st.binary(max_size=64) | st.text(max_size=64).map(str.encode))
def test_any_bytes_read_back_are_json_or_one_schema_error(tmp_path_factory, data) -> None:
    from rapq_verify.schemas import SchemaError, check_campaign_report, check_manifest, check_run_report, read_json

    path = tmp_path_factory.mktemp("bytes") / "f.json"
    path.write_bytes(data)
    for check in (check_manifest, check_run_report, check_campaign_report):
        try:
            check(str(path), read_json(path, "a document"))
        except SchemaError as err:
            assert str(path) in str(err) and "\n" not in str(err)
