"""Fuzzing the typed configs: any value of any type builds when it is valid and raises the
package's ConfigError when it is not.

Never a TypeError, ValueError or traceback from inside numpy, scipy or cvxpy, never a config
that rejects a valid value, and never one that silently accepts NaN, an infinity, a bool for a
number or a value out of its documented range. Whether a value is valid is decided by the
domains below, written from the parameters' documentation (independently of
``rapq_verify._validate``); a domain answers ``None`` where it cannot decide alone (a value
whose validity depends on the other fields), and then only "never NaN" is checked.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import numpy as np
import pytest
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

Domain = Callable[[Any], "bool | None"]


# ------------------------------------------------------------------ the domains (the oracle)

def _number(v: Any) -> float | None:
    """``v`` as a float when it is a real number (Python or numpy, never a bool), else None."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
        return None
    return float(v)


def _has_nan(v: Any) -> bool:
    if isinstance(v, (list, tuple)):
        return any(_has_nan(x) for x in v)
    x = _number(v)
    return x is not None and math.isnan(x)


def finite(v: Any) -> bool:
    x = _number(v)
    return x is not None and math.isfinite(x)


def positive(v: Any) -> bool:
    return finite(v) and float(v) > 0


def non_negative(v: Any) -> bool:
    return finite(v) and float(v) >= 0


def probability(v: Any) -> bool:
    return finite(v) and 0 <= float(v) <= 1


def integer_at_least_1(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)) and int(v) >= 1


def one_of(*allowed: object) -> Domain:
    return lambda v: isinstance(v, str) and v in allowed


def undecided_unless(basic: Domain) -> Domain:
    """Invalid outside ``basic``; inside, valid or not by the other fields (None)."""
    return lambda v: None if basic(v) else False


def flag(v: Any) -> bool:
    return isinstance(v, bool)


def _builds_or_config_error(make: Callable[[], object], valid: bool | None, value: Any = None) -> object | None:
    """Build with ``make``: it must build when ``valid`` is True, raise ConfigError when False,
    and one of the two when None; a value holding NaN never builds."""
    try:
        built = make()
    except ConfigError as err:
        assert valid is not True, f"a valid value was refused: {err}"
        assert "\n" not in str(err)
        return None
    assert valid is not False, f"an invalid value {value!r} was accepted"
    assert not _has_nan(value), f"NaN was accepted: {value!r}"
    return built


def test_the_domains_can_fail() -> None:
    """The check refuses a constructor that accepts everything and one that refuses everything."""
    def accepts(v: object) -> object:
        return v

    def refuses(v: object) -> object:
        raise ConfigError("x", v, "nothing")

    with pytest.raises(AssertionError, match="invalid value"):
        _builds_or_config_error(lambda: accepts(-1.0), positive(-1.0), -1.0)
    with pytest.raises(AssertionError, match="NaN was accepted"):
        _builds_or_config_error(lambda: accepts(math.nan), None, math.nan)
    with pytest.raises(AssertionError, match="valid value was refused"):
        _builds_or_config_error(lambda: refuses(2.0), positive(2.0), 2.0)


# ------------------------------------------------------------------ the typed configs

GRID: dict[str, Domain] = {"rows": integer_at_least_1, "cols": integer_at_least_1, "cell_width_m": positive,
                           "cell_length_m": positive, "y_min_m": finite, "x_min_m": finite}


@FUZZ
@given(field=st.sampled_from(sorted(GRID)), value=anything)
def test_grid_spec(field, value) -> None:
    built = _builds_or_config_error(lambda: GridSpec(**{"rows": 3, "cols": 4, field: value}), GRID[field](value), value)
    if built is not None:
        assert getattr(built, field) == value


def _controller_valid(field: str, value: Any) -> bool | None:
    default = ControllerModel()
    if field in ("p_straight_success", "p_turn_success"):
        if not probability(value):
            return False
        p_s = value if field == "p_straight_success" else default.p_straight_success
        p_t = value if field == "p_turn_success" else default.p_turn_success
        return default.source != "constant" or p_t <= p_s    # the paper: turns succeed no more often than straight
    return {"turn_columns": integer_at_least_1, "p_turn_short": probability,
            "source": one_of("constant", "measured"),
            # None (the ideal profile) is the only value of `anything` that can be one (lo, hi) per column
            "turn_sweep": lambda v: v is None}[field](value)


@FUZZ
@given(field=st.sampled_from(["p_straight_success", "p_turn_success", "turn_columns", "p_turn_short", "source",
                              "turn_sweep"]), value=anything)
def test_controller(field, value) -> None:
    _builds_or_config_error(lambda: ControllerModel(**{field: value}), _controller_valid(field, value), value)


def _truncated_valid(mean: Any, std: Any, low: Any, high: Any) -> bool | None:
    lo, hi = _number(low), _number(high)
    if not (finite(mean) and positive(std)) or lo is None or hi is None or math.isnan(lo) or math.isnan(hi):
        return False
    if not lo < hi:
        return False
    a, b = (lo - float(mean)) / float(std), (hi - float(mean)) / float(std)
    # an interval within 8 standard deviations of the mean and wider than 1e-6 of one has a mass far
    # above underflow; otherwise whether its mass is representable is the implementation's numerics
    return True if (a < 8 and b > -8 and b - a > 1e-6) else None


@FUZZ
@given(mean=anything, std=anything, low=anything, high=anything)
def test_reward_distributions(mean, std, low, high) -> None:
    _builds_or_config_error(lambda: Normal(mean, std), finite(mean) and non_negative(std), [mean, std])
    _builds_or_config_error(lambda: TruncatedNormal(mean, std, low, high), _truncated_valid(mean, std, low, high),
                            [mean, std, low, high])


@FUZZ
@given(name=st.sampled_from(["sa", "un", "tg", "hr", "lr"]), key=st.sampled_from(["mean", "std", "low", "high"]),
       value=anything)
def test_reward_model_from_mapping(name, key, value) -> None:
    data: dict[str, dict[str, Any]] = {
        "sa": {"mean": 0, "std": 0.1}, "un": {"mean": 1e4, "std": 0.1}, "tg": {"mean": -1e4, "std": 0.1},
        "hr": {"mean": 1e3, "std": 1, "low": 0, "high": 1e4}, "lr": {"mean": 5, "std": 1, "low": 0, "high": 10}}
    truncated = "low" in data[name]
    entry = dict(data[name], **{key: value})
    valid: bool | None
    if truncated:
        valid = _truncated_valid(entry["mean"], entry["std"], entry["low"], entry["high"])
    elif key in ("low", "high"):
        valid = None            # a bound added to a normal entry: a truncated one, or refused with its key
    else:
        valid = finite(entry["mean"]) and non_negative(entry["std"])
    if key == "mean" and valid:
        valid = None            # the means are ordered (M_un >> M_hr > M_lr ...): valid by the others
    data[name] = entry
    _builds_or_config_error(lambda: RewardModel.from_mapping(data), valid, value)


_TIMING = undecided_unless(positive)      # steps of dt_s must divide the periods: valid by the other fields
SETTINGS: dict[str, Domain] = {
    "alpha": non_negative, "horizon_s": _TIMING, "tau_env_s": _TIMING, "n_plan": undecided_unless(integer_at_least_1),
    "tau_safe_s": _TIMING, "dt_s": _TIMING, "fcu_dt_s": _TIMING, "fcu_horizon_s": _TIMING,
    "p_threshold": probability, "tube_initial_m": positive, "speed_walk_mps": non_negative,
    "lateral_noise": non_negative, "n_samples": lambda v: v is None or integer_at_least_1(v),
    "tube_disturbance": lambda v: isinstance(v, (list, tuple)) and len(v) == 4 and all(non_negative(x) for x in v),
    "controller": one_of("measured", "constant"), "accel_fraction": lambda v: positive(v) and float(v) <= 1,
    "success_runs": lambda v: integer_at_least_1(v) and v <= 100_000,
    "slip_execution": flag, "shield": flag, "strips_per_row": lambda v: integer_at_least_1(v) and v <= 64,
}


@FUZZ
@given(field=st.sampled_from(sorted(SETTINGS)), value=anything)
def test_highway_settings(field, value) -> None:
    _builds_or_config_error(lambda: HighwaySettings(**{field: value}), SETTINGS[field](value), value)


@FUZZ
@given(field=st.sampled_from(["ego_x_m", "ego_y_m", "ego_speed_mps", "ego_sideslip_rad", "ego_yaw_rate_radps",
                              "goal_rows", "edge_rows", "vehicles"]), value=anything)
def test_highway_scenario(field, value) -> None:
    base = paper_highway()
    # the ego's state: finite numbers (its position on the road is checked by the run); the rows and the
    # traffic: collections that `anything` never draws validly, except an empty list of vehicles or rows
    empty = isinstance(value, list) and not value
    valid: bool | None = finite(value) if field.startswith("ego_") else (None if empty else False)
    if field == "ego_speed_mps":
        valid = None if finite(value) else False          # a speed the road's model may refuse
    if field == "ego_y_m" and valid:                      # on the road: inside its rows, half a body clear
        g = base.grid
        low, high = g.y_min_m, g.y_min_m + g.rows * g.cell_width_m
        valid = True if low + 1.0 <= value <= high - 1.0 else (None if low <= value < high else False)
    _builds_or_config_error(lambda: dataclasses.replace(base, **{field: value}), valid, value)


VEHICLE: dict[str, Domain] = {"x_m": finite, "y_m": finite, "speed_mps": finite, "length_m": positive,
                              "width_m": positive}


@FUZZ
@given(field=st.sampled_from(sorted(VEHICLE)), value=anything)
def test_vehicles(field, value) -> None:
    valid = VEHICLE[field](value)
    _builds_or_config_error(lambda: Vehicle(**{"x_m": 1.0, "y_m": 0.0, field: value}), valid, value)
    _builds_or_config_error(lambda: PredictedVehicle(**{"x_m": 1.0, "y_m": 0.0, "speed_mps": 1.0, field: value}),
                            valid, value)


@FUZZ
@given(tau=anything, low=anything)
def test_thresholds_and_checker(tau, low) -> None:
    tau_ok = probability(tau) and 0 < float(tau) < 0.5
    _builds_or_config_error(lambda: RiskThresholds(tau_p=tau, p_negligible=low),
                            tau_ok and probability(low) and float(low) < float(tau), [tau, low])
    _builds_or_config_error(lambda: RiskThresholds(tau_p=0.2, p_negligible=low),
                            probability(low) and float(low) < 0.2, low)
    _builds_or_config_error(lambda: FeasibilityChecker(p_threshold=tau), probability(tau), tau)
    _builds_or_config_error(lambda: ConvexSettings(max_log_range=tau, certificate_rtol=low),
                            positive(tau) and float(tau) <= 700 and positive(low) and float(low) < 1, [tau, low])


@FUZZ
@given(value=anything, which=st.sampled_from(["t_s", "x_m", "length_m", "yaw_rad"]))
def test_footprints_and_risk_sets(value, which) -> None:
    base = dict(t_s=[0.0, 1.0], x_m=[0.0, 1.0], y_m=[0.0, 0.0], yaw_rad=[0.0, 0.0], length_m=3.5, width_m=2.0)
    # two samples per array: a list of 2 finite numbers is valid (a size: a positive scalar too)
    valid: bool | None
    if which == "length_m":
        valid = positive(value) or (isinstance(value, list) and len(value) == 2 and all(positive(x) for x in value))
        if isinstance(value, bool):
            valid = None        # fcu.py takes True as a size of 1 m: test_a_bool_is_not_a_footprint_size
    else:
        valid = (isinstance(value, list) and len(value) == 2 and all(finite(x) for x in value)) \
            or (None if finite(value) else False)
    _builds_or_config_error(lambda: Footprints(**dict(base, **{which: value})), valid, value)
    one = dict(t_start_s=[0.0], t_end_s=[1.0], x_min_m=[0.0], x_max_m=[1.0], y_min_m=[0.0], y_max_m=[1.0],
               p_collision=[0.5], cells=[[0, 0]])
    key = {"t_s": "t_start_s", "x_m": "x_min_m", "length_m": "p_collision", "yaw_rad": "cells"}[which]
    risk_valid = None if isinstance(value, list) or finite(value) else False
    _builds_or_config_error(lambda: RiskSet(**dict(one, **{key: value})), risk_valid, value)


@pytest.mark.xfail(strict=True, reason="Footprints checks its sizes with np.asarray(float): True is 1 m")
def test_a_bool_is_not_a_footprint_size() -> None:
    with pytest.raises(ConfigError):
        Footprints(t_s=np.array([0.0, 1.0]), x_m=np.array([0.0, 1.0]), y_m=np.zeros(2), yaw_rad=np.zeros(2),
                   length_m=True, width_m=np.full(2, 2.0))  # type: ignore[arg-type]  # the bool is the point


@FUZZ
@given(alpha=anything, n=anything, gamma=anything)
def test_solver_entry_points(alpha, n, gamma) -> None:
    p = np.zeros((2, 1, 2))
    p[0, 0, 1] = p[1, 0, 0] = 1.0
    mdp = LocalMDP(transitions=Transitions.from_dense(p), safety=np.array([1, 4]),
                   rewards=paper_highway().rewards, gamma=0.5)
    _builds_or_config_error(lambda: solve(mdp, alpha), undecided_unless(non_negative)(alpha), alpha)
    # a number of samples: refused below 1, else by the memory it needs; a discount: refused outside [0, 1]
    _builds_or_config_error(lambda: draw_preview_samples(mdp, n, 0), None if integer_at_least_1(n) else False, n)
    _builds_or_config_error(lambda: mdp.with_gamma(gamma), None if probability(gamma) else False, gamma)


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
    bounds = range_of(key)
    assert bounds is not None, f"{key} has no range"
    lo, hi = bounds
    container: Any = scenario.to_mapping()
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
