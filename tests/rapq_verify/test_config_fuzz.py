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

