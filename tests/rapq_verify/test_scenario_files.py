"""Scenario files: the shipped files are the paper's defaults; every malformed key is named."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
from importlib import resources
from pathlib import Path
from typing import Any, Iterator

import pytest
from hypothesis import event, given, settings, strategies as st

from rapq_verify.errors import ConfigError
from rapq_verify.highway import paper_highway
from rapq_verify.overtaking import OvertakingConfig
from rapq_verify.pipeline import HighwaySettings
from rapq_verify.rau import RiskThresholds
from rapq_verify.scenario_files import (
    SHIPPED,
    ScenarioFile,
    ScenarioFileError,
    from_mapping,
    load,
    parse,
    parse_value,
    resolve,
    shipped,
)

PROPERTY = settings(derandomize=True, deadline=None, max_examples=40)
SOURCE = "case.toml"


def _shipped_text(name: str) -> str:
    return resources.files("rapq_verify.scenarios").joinpath(f"{name}.toml").read_text()


DATA = {name: load(name).to_mapping() for name in SHIPPED}


def _leaves(node: Any, path: tuple = ()) -> Iterator[tuple[tuple, Any]]:
    """(path, value) of every scalar or array-of-scalars value of a parsed document."""
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _leaves(value, path + (key,))
    elif isinstance(node, list) and node and isinstance(node[0], dict):
        for i, value in enumerate(node):
            yield from _leaves(value, path + (i,))
    else:
        yield path, node


def _tables(node: Any, path: tuple = ()) -> Iterator[tuple]:
    if isinstance(node, dict):
        yield path
        for key, value in node.items():
            yield from _tables(value, path + (key,))
    elif isinstance(node, list) and node and isinstance(node[0], dict):
        for i, value in enumerate(node):
            yield from _tables(value, path + (i,))


def _dotted(path: tuple) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else part)
    return out


def _with(name: str, path: tuple, value: Any = None, *, delete: bool = False) -> dict:
    data = copy.deepcopy(DATA[name])
    node = data
    for part in path[:-1]:
        node = node[part]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


def _raises_naming(data: dict, key: str) -> ScenarioFileError:
    with pytest.raises(ScenarioFileError) as info:
        from_mapping(data, SOURCE)
    err = info.value
    message = str(err)
    assert message.startswith(f"{SOURCE}: {key} = "), message
    assert "\n" not in message and err.file == SOURCE and err.field == key
    return err


LEAVES = [(name, path) for name in SHIPPED for path, _ in _leaves(DATA[name])]
VALUES = {name: dict(_leaves(DATA[name])) for name in SHIPPED}
NUMBERS = [(name, path) for name, path in LEAVES if isinstance(VALUES[name][path], float)]
TABLES = [(name, path) for name in SHIPPED for path in _tables(DATA[name])]
PROBABILITIES = [(name, path) for name, path in NUMBERS if path[-1].startswith("p_") or path[-1] == "tau_p"]


# --- the shipped files --------------------------------------------------------------------

def test_shipped_files_are_the_papers_defaults() -> None:
    highway, overtaking = shipped()
    assert (highway.kind, highway.name, highway.seed, highway.runs, highway.alpha) == ("highway", "highway", 0, 10, 0.2)
    assert highway.highway == paper_highway()
    assert highway.settings == HighwaySettings()
    assert highway.overtaking is None
    assert (overtaking.kind, overtaking.name, overtaking.runs, overtaking.alpha) == ("overtaking", "overtaking", 10, 0.25)
    assert overtaking.overtaking == OvertakingConfig()
    assert overtaking.highway is None and overtaking.settings is None
    assert all(f.description for f in (highway, overtaking))


def test_shipped_files_are_package_resources_and_load_as_paths(tmp_path: Path) -> None:
    for name in SHIPPED:
        file = resolve(name)
        assert file.name == f"{name}.toml" and file.is_file()
        copy_path = tmp_path / f"copy-{name}.toml"
        copy_path.write_text(_shipped_text(name))
        from_path = load(copy_path)
        assert from_path.source == str(copy_path)
        assert dataclasses.replace(from_path, source=load(name).source) == load(name)
        assert os.fspath(from_path) == str(copy_path)       # a ScenarioFile names its file
        assert load(from_path) == from_path


@pytest.mark.parametrize("name", SHIPPED)
def test_round_trip_through_the_files_layout(name: str) -> None:
    sf = load(name)
    data = sf.to_mapping()
    assert json.loads(json.dumps(data)) == data           # JSON-ready for the report
    assert from_mapping(data, sf.source) == sf


@PROPERTY
@given(alpha=st.floats(0.0, 5.0), seed=st.integers(0, 2**31), runs=st.integers(1, 50))
def test_overrides_reach_every_config_and_round_trip(alpha: float, seed: int, runs: int) -> None:
    base = load("highway")
    sf = base.with_overrides(runs=runs, alpha=alpha, seed=seed)
    assert (sf.runs, sf.seed, sf.alpha, sf.highway.alpha, sf.settings.alpha) == (runs, seed, alpha, alpha, alpha)
    assert base == load("highway")                        # a new object; the input is unchanged
    assert from_mapping(sf.to_mapping(), sf.source) == sf
    ot = load("overtaking").with_overrides(alpha=alpha, seed=seed)
    assert ot.overtaking.alpha == alpha and from_mapping(ot.to_mapping(), ot.source) == ot


def test_override_errors_name_the_field() -> None:
    with pytest.raises(ConfigError, match=r"^alpha = -1: expected a finite risk factor >= 0"):
        load("highway").with_overrides(alpha=-1)
    with pytest.raises(ConfigError, match=r"^runs = 0: expected an integer number of runs >= 1"):
        load("overtaking").with_overrides(runs=0)
    assert load("overtaking").with_overrides(runs=3).runs == 3       # Example 2's experiments


# --- every malformed key is named -----------------------------------------------------------

def test_the_documented_message() -> None:
    data = _with("highway", ("vehicles", 2, "speed_mps"), "fast")
    err = _raises_naming(data, "vehicles[2].speed_mps")
    assert str(err) == "case.toml: vehicles[2].speed_mps = 'fast': expected a number"
    assert isinstance(err, ConfigError) and isinstance(err, ValueError)


@pytest.mark.parametrize(("name", "path"), LEAVES, ids=[f"{n}:{_dotted(p)}" for n, p in LEAVES])
def test_wrong_type_names_the_key(name: str, path: tuple) -> None:
    value = VALUES[name][path]
    _raises_naming(_with(name, path, 3 if isinstance(value, str) else "fast"), _dotted(path))


@pytest.mark.parametrize(("name", "path"), LEAVES, ids=[f"{n}:{_dotted(p)}" for n, p in LEAVES])
def test_missing_field_names_the_key(name: str, path: tuple) -> None:
    err = _raises_naming(_with(name, path, delete=True), _dotted(path))
    assert "(missing)" in str(err)


def test_a_road_without_traffic_is_a_scenario() -> None:
    assert from_mapping(_with("highway", ("vehicles",), []), SOURCE).highway.vehicles == ()


def test_the_only_optional_key_is_n_samples() -> None:
    data = _with("highway", ("settings", "n_samples"), 20)
    assert from_mapping(data, SOURCE).settings.n_samples == 20
    assert load("highway").settings.n_samples is None


@pytest.mark.parametrize(("name", "path"), TABLES, ids=[f"{n}:{_dotted(p) or 'top'}" for n, p in TABLES])
def test_unknown_key_names_the_key(name: str, path: tuple) -> None:
    err = _raises_naming(_with(name, path + ("speed_mpss",), 1.0), _dotted(path + ("speed_mpss",)))
    if _dotted(path) == "ego" or (path and isinstance(path[-1], int)):
        assert "did you mean 'speed_mps'?" in str(err)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize(("name", "path"), NUMBERS, ids=[f"{n}:{_dotted(p)}" for n, p in NUMBERS])
def test_nan_and_infinity_name_the_key(name: str, path: tuple, bad: float) -> None:
    err = _raises_naming(_with(name, path, bad), _dotted(path))
    assert "finite" in err.expected


@PROPERTY
@given(case=st.sampled_from(PROBABILITIES),
       p=st.one_of(st.floats(1.0 + 1e-9, 1e6), st.floats(-1e6, -1e-9)))
def test_out_of_range_probability_names_the_key(case: tuple, p: float) -> None:
    name, path = case
    err = _raises_naming(_with(name, path, p), _dotted(path))
    assert "probability" in err.expected or "threshold" in err.expected or "quantile" in err.expected


def test_probabilities_are_found() -> None:
    keys = {(n, _dotted(p)) for n, p in PROBABILITIES}
    assert {("highway", "settings.p_threshold"), ("highway", "thresholds.tau_p"),
            ("highway", "controller.p_turn_success"), ("overtaking", "overtaking.p_turn_right"),
            ("overtaking", "overtaking.thresholds.p_negligible")} <= keys


@pytest.mark.parametrize(("path", "value", "key", "expected"), [
    (("kind",), "city", "kind", "'highway' or 'overtaking' or 'highway-env'"),
    (("seed",), -1, "seed", "an integer seed >= 0"),
    (("runs",), 0, "runs", "an integer number of runs >= 1"),
    (("alpha",), -0.5, "alpha", "a risk factor >= 0"),
    (("name",), " ", "name", "a non-empty name"),
    (("grid", "rows"), 11.0, "grid.rows", "an integer"),
    (("grid", "rows"), 0, "grid.rows", "a positive integer"),
    (("ego",), 3, "ego", "a table ([ego])"),
    (("ego", "speed_mps"), 0.0, "ego.speed_mps", "a forward speed > 0 m/s (the grid's time base)"),
    (("ego", "y_m"), 50.0, "ego.y_m", "a lateral position on the road [-11, 11) m"),
    (("vehicles",), {"x_m": 1.0}, "vehicles", "an array"),
    (("vehicles", 1, "width_m"), -4.0, "vehicles[1].width_m", "a positive finite number"),
    (("mdp", "gamma"), 1.5, "mdp.gamma", "a discount factor in (0, 1]"),
    (("mdp", "goal_rows"), [2, 11], "mdp.goal_rows", "one or more rows in [0, 11) (grid.rows = 11)"),
    (("mdp", "edge_rows"), [0, "x"], "mdp.edge_rows[1]", "an integer"),
    (("controller", "p_turn_success"), 0.99, "controller.p_turn_success",
     "a turn success probability <= p_straight_success = 0.95"),
    (("rewards", "hr", "mean"), 4.0, "rewards.hr.mean", "M_hr >> M_lr: M_hr > 5.0 and >= 10.0 * M_lr"),
    (("rewards", "lr", "std"), 0.0, "rewards.lr.std", "a parent standard deviation > 0"),
    (("rewards", "sa"), {"mean": 0.0}, "rewards.sa.std", "a value (the key is required)"),
    (("thresholds", "p_negligible"), 0.2, "thresholds.p_negligible", "a probability below tau_p = 0.1"),
    (("settings", "check_tube"), 1, "settings.check_tube", "true or false"),
    (("settings", "tube_disturbance"), [0.0, 0.0, 0.02], "settings.tube_disturbance", "an array of 4 values"),
    (("settings", "tube_disturbance"), [0.0, 0.0, 0.0, math.nan], "settings.tube_disturbance[3]",
     "a finite number (not NaN or infinite)"),
    (("settings", "n_plan"), 0, "settings.n_plan", "a positive integer"),
])
def test_highway_values_out_of_range_name_the_key(path: tuple, value: Any, key: str, expected: str) -> None:
    err = _raises_naming(_with("highway", path, value), key)
    assert err.expected == expected


@pytest.mark.parametrize(("path", "value", "key", "expected"), [
    (("runs",), 0, "runs", "an integer number of runs >= 1"),
    (("overtaking", "method"), "lp", "overtaking.method", "'vi' or 'convex'"),
    (("overtaking", "p_turn_left"), 0.6, "overtaking.p_turn_left", "1 - p_turn_right = 0.5 (weights sum to 1)"),
    (("overtaking", "overtake_out_m"), [60.0, 20.0], "overtaking.overtake_out_m", "an interval 0 <= lo < hi"),
    (("overtaking", "thresholds", "tau_p"), 0.7, "overtaking.thresholds.tau_p",
     "a risk threshold with 0 < tau_p < 0.5"),
    (("overtaking", "rewards", "tg", "mean"), 1.0, "overtaking.rewards.tg.mean",
     "Gamma << 0: Gamma < 0 and -Gamma >= 10.0 * M_lr"),
    (("overtaking", "alpha"), 0.3, "overtaking.alpha", None),
])
def test_overtaking_values_out_of_range_name_the_key(path: tuple, value: Any, key: str, expected: str | None) -> None:
    err = _raises_naming(_with("overtaking", path, value), key)
    if expected is not None:
        assert err.expected == expected
    else:                                       # alpha belongs to the top level only
        assert err.expected.startswith("one of the keys of [overtaking]")


@pytest.mark.parametrize(("text", "key", "expected"), [
    ('kind = "highway"\nseed = fast\n', "line 2", "valid TOML (Invalid value at column 8)"),
    ('kind = "highway"\n[grid\n', "line 2", "valid TOML (Expected ']' at the end of a table declaration at column 6)"),
    ('kind = "highway"\nseed = 1\nseed = 2\n', "line 3", None),
    ('kind = "highway"\nname', "line 2", None),
])
def test_unparsable_toml_names_the_line(text: str, key: str, expected: str | None) -> None:
    with pytest.raises(ScenarioFileError) as info:
        parse(text, SOURCE)
    assert str(info.value).startswith(f"{SOURCE}: {key} = ") and "\n" not in str(info.value)
    if expected is not None:
        assert info.value.expected == expected


def test_unreadable_and_unknown_files_are_named(tmp_path: Path) -> None:
    with pytest.raises(ScenarioFileError, match=r"^nowhere\.toml: scenario = 'nowhere\.toml': expected a shipped"):
        load("nowhere.toml")
    with pytest.raises(ScenarioFileError, match=r"^.*: scenario = .*: expected a shipped"):
        load(tmp_path)                          # a directory
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b'kind = "\xff\xfe"\n')
    with pytest.raises(ScenarioFileError, match=r"binary\.toml: file = .*: expected UTF-8 text"):
        load(binary)


def test_attribute_names_run_time_config_errors_by_file_key() -> None:
    highway, overtaking = shipped()
    err = overtaking.attribute(ConfigError("horizon_s", 10.0, "a run on the road"))
    assert str(err) == f"{overtaking.source}: overtaking.horizon_s = 10.0: expected a run on the road"
    assert highway.attribute(ConfigError("p_threshold", 2.0, "p")).field == "settings.p_threshold"
    assert highway.attribute(ConfigError("gamma", 2.0, "g")).field == "mdp.gamma"
    assert highway.attribute(ConfigError("alpha", -1.0, "a")).field == "alpha"
    named = ScenarioFileError("x.toml", "grid.rows", 0, "a positive integer")
    assert highway.attribute(named) is named


def test_scenario_file_checks_its_own_consistency() -> None:
    sf = load("highway")
    with pytest.raises(ConfigError, match=r"^alpha = \(0\.2, 0\.3\)"):
        dataclasses.replace(sf, settings=dataclasses.replace(sf.settings, alpha=0.3))
    with pytest.raises(ConfigError, match=r"^overtaking = "):
        dataclasses.replace(sf, kind="overtaking")
    with pytest.raises(ConfigError, match=r"^seed = True"):
        dataclasses.replace(sf, seed=True)
    assert isinstance(sf, ScenarioFile)
    assert RiskThresholds() == sf.settings.thresholds


def _nodes(node: Any, path: tuple = ()) -> Iterator[tuple]:
    """The path of every table, array and value below the top level."""
    if path:
        yield path
    children = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, value in children:
        yield from _nodes(value, path + (key,))


NODES = [(name, path) for name in SHIPPED for path in _nodes(DATA[name])]
TOML_VALUES = st.one_of(
    st.integers(-10**4, 10**4), st.floats(), st.text(max_size=4), st.booleans(),
    st.lists(st.one_of(st.integers(-2, 12), st.floats()), max_size=5),
    st.dictionaries(st.sampled_from(["mean", "std", "x_m", "tau_p", "rows"]), st.floats(), max_size=3))


@settings(derandomize=True, deadline=None, max_examples=300)
@given(case=st.sampled_from(NODES), value=TOML_VALUES)
def test_any_changed_value_loads_or_raises_one_named_error(case: tuple, value: Any) -> None:
    name, path = case
    try:
        sf = from_mapping(_with(name, path, value), SOURCE)
    except ScenarioFileError as err:
        assert str(err).startswith(f"{SOURCE}: ") and "\n" not in str(err)
    else:
        assert from_mapping(sf.to_mapping(), SOURCE) == sf


_EDITS = st.sampled_from(["delete", "insert", "duplicate_line", "swap_lines", "truncate"])
_NOISE = st.text(alphabet=st.sampled_from(list("=[]{}\"'.,#\n 0123456789-+eE_xabnaif")), min_size=1, max_size=6)


@settings(derandomize=True, deadline=None, max_examples=400)
@given(name=st.sampled_from(SHIPPED), edits=st.lists(st.tuples(_EDITS, st.floats(0, 1), st.floats(0, 1), _NOISE),
                                                     min_size=1, max_size=3))
def test_mangled_toml_text_loads_or_raises_one_named_error(name: str, edits: list) -> None:
    """Malformed TOML, not just changed values: random deletions, insertions, repeated or swapped lines."""
    text = _shipped_text(name)
    for kind, a, b, noise in edits:
        i, j = sorted((int(a * len(text)), int(b * len(text))))
        lines = text.splitlines(keepends=True) or [""]
        k, m = int(a * (len(lines) - 1)), int(b * (len(lines) - 1))
        if kind == "delete":
            text = text[:i] + text[j:]
        elif kind == "insert":
            text = text[:i] + noise + text[i:]
        elif kind == "duplicate_line":
            text = "".join(lines[:k + 1] + [lines[k]] + lines[k + 1:])
        elif kind == "swap_lines":
            lines[k], lines[m] = lines[m], lines[k]
            text = "".join(lines)
        else:
            text = text[:j]
    try:
        sf = parse(text, SOURCE)
    except ScenarioFileError as err:
        assert str(err).startswith(f"{SOURCE}: ") and "\n" not in str(err)
        event("refused: TOML syntax" if err.field.startswith("line ") else "refused: a key or value")
    else:
        assert from_mapping(sf.to_mapping(), SOURCE) == sf
        event("loaded")


# ------------------------------------------------------------------------------------ --set KEY=VALUE

def test_settings_set_any_dotted_key_as_a_file_would() -> None:
    base = load("highway")
    changed = base.with_settings([("settings.horizon_s", 2.0), ("vehicles[1].x_m", 60.0), ("alpha", 0.1),
                                  ("settings.n_samples", 50), ("settings.controller", "constant")])
    assert changed.settings.horizon_s == 2.0 and changed.highway.vehicles[1].x_m == 60.0
    assert changed.alpha == changed.settings.alpha == changed.highway.alpha == 0.1     # alpha reaches every config
    assert changed.settings.n_samples == 50 and changed.settings.controller == "constant"
    assert changed.highway.vehicles[0] == base.highway.vehicles[0] and base.settings.horizon_s != 2.0
    assert load("overtaking").with_settings([("overtaking.horizon_s", 4.0)]).overtaking.horizon_s == 4.0


@pytest.mark.parametrize("key, value, match", [
    ("settings.horizn_s", 1.0, r"\(--set\): settings.horizn_s = 'settings.horizn_s': expected a key of the scenario "
                               r"file; settings has \[.*\] \(did you mean 'horizon_s'\?\)"),
    ("vehicles[9].x_m", 1.0, r"vehicles\[9\]\.x_m = 'vehicles\[9\]\.x_m': expected a key .*vehicles has \['\[0\.\.3\]'\]"),
    ("settings..x", 1.0, r"expected a dotted key such as settings.speed_walk_mps"),
    ("settings.horizon_s", "long", r"\(--set\): settings.horizon_s = 'long': expected"),
    ("settings.controller", "constnt", r"settings.controller = 'constnt': expected 'measured' or 'constant'"),
])
def test_a_bad_setting_names_the_key(key: str, value: Any, match: str) -> None:
    with pytest.raises(ScenarioFileError, match=match):
        load("highway").with_settings([(key, value)])


@pytest.mark.parametrize("text, value", [("0.2", 0.2), ("100", 100), ("true", True), ("[1, 2]", [1, 2]),
                                         ('"constant"', "constant"), ("constant", "constant"), ("", "")])
def test_command_line_values_are_toml_else_text(text: str, value: Any) -> None:
    assert parse_value(text) == value and type(parse_value(text)) is type(value)
