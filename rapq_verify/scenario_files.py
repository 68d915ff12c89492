"""Scenario files: TOML mapped onto the typed, frozen configs of the two examples.

A scenario file holds what a run needs and nothing else; every key is checked:

.. code-block:: toml

    kind = "highway"            # or "overtaking"
    name = "highway"
    description = "one line shown by `rapq-verify scenarios`"
    seed = 0                    # integer >= 0: first seed of the runs
    runs = 10                   # integer >= 1 (overtaking: experiments against realised traffic)
    alpha = 0.2                 # risk factor >= 0 of the planner

    # kind = "highway": Example 1 (HighwayScenario + HighwaySettings)
    [grid]        # GridSpec: rows, cols, cell_width_m, cell_length_m, y_min_m, x_min_m
    [ego]         # x_m, y_m, speed_mps: the runs' initial state ((0, 1) m at 16.75 m/s; side-slip and
                  # yaw rate from Table II)
    [[vehicles]]  # Vehicle: x_m, y_m, speed_mps, length_m, width_m (one table per vehicle;
                  # ``vehicles = []``: no traffic)
    [mdp]         # gamma, goal_rows, edge_rows
    [controller]  # ControllerModel: p_straight_success, p_turn_success
    [rewards]     # RewardModel: dominance_ratio, and [rewards.sa|un|tg] (mean, std),
                  # [rewards.hr|lr] (mean, std, low, high)
    [thresholds]  # RiskThresholds: tau_p, p_negligible
    [settings]    # HighwaySettings without alpha and thresholds (n_samples optional)

    # kind = "overtaking": Example 2
    [overtaking]  # OvertakingConfig without alpha, with [overtaking.thresholds],
                  # [overtaking.controller] and [overtaking.rewards.*] as above

Every field is required except those whose type admits ``None`` (``settings.n_samples``:
omitted means the exact model, TOML having no null). Every number has a physical range
(:data:`RANGES`, e.g. ``grid.cell_length_m`` in [0.1, 100] m), and the scenario's memory
and run-time estimate must be within the limits (:mod:`rapq_verify.limits`), both checked
before any model is built. An unknown key, a missing field, a value of the wrong type,
NaN or infinity, an out-of-range value, a scenario above the limits or unparsable TOML
raise :class:`ScenarioFileError`, whose one-line message names the file and the dotted key::

    highway.toml: vehicles[2].speed_mps = 'fast': expected a number

The keys of each table are the fields of its dataclass, read from the dataclass itself,
so the file format follows the configs. The shipped files (:data:`SHIPPED`) are the
paper's two scenarios with exactly the defaults of :func:`~rapq_verify.highway.paper_highway`,
:class:`~rapq_verify.pipeline.HighwaySettings` and :class:`~rapq_verify.overtaking.OvertakingConfig`.

:func:`parse` and :func:`from_mapping` are pure; :func:`load` reads the file that
:func:`resolve` finds. Laws: ``from_mapping(sf.to_mapping(), sf.source) == sf``, and
``load(name)`` for a shipped name equals the paper's configuration.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import json
import math
import os
import re
import tomllib
import types
import typing
from dataclasses import dataclass
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any, Callable, Literal, Mapping, NoReturn, Sequence


from ._lite import SHIPPED_SCENARIOS, parse_value
from .errors import ConfigError
from .limits import DEFAULT_LIMITS, Limits, check as check_limits
from .highway import HighwayScenario, Vehicle
from .mdp import ControllerModel, GridSpec
from .overtaking import OvertakingConfig
from .pipeline import HighwaySettings
from .rau import RiskThresholds
from .rewards import RewardModel

__all__ = ["Kind", "KINDS", "SHIPPED", "ScenarioFile", "ScenarioFileError", "resolve", "load", "parse", "not_a_file",
           "from_mapping", "shipped", "locate", "parse_value", "template", "OPTIONAL_KEYS", "RANGES", "range_of"]

Kind = Literal["highway", "overtaking", "highway-env"]
KINDS: tuple[Kind, ...] = ("highway", "overtaking", "highway-env")
SHIPPED: tuple[str, ...] = SHIPPED_SCENARIOS
"""Names of the scenario files shipped in :mod:`rapq_verify.scenarios`."""


class ScenarioFileError(ConfigError):
    """A scenario file is unreadable, not TOML, or does not describe a valid scenario.

    Parameters
    ----------
    file : str
        The file (as given, or the shipped file's path).
    field : str
        Dotted key inside the file (``vehicles[2].speed_mps``); ``line N`` for TOML syntax.
    value : object
        The offending value.
    expected : str
        What would have been accepted.
    """

    def __init__(self, file: str, field: str, value: object, expected: str) -> None:
        super().__init__(field, value, expected)
        self.file = file
        self.args = (f"{file}: {self.args[0]}",)


class _Missing:
    def __repr__(self) -> str:
        return "(missing)"


_MISSING: Any = _Missing()


@dataclass(frozen=True, slots=True)
class ScenarioFile:
    """A scenario as a file describes it, with the configs it maps onto.

    Attributes
    ----------
    kind : {"highway", "overtaking"}
    name, description : str
    seed : int
        First seed of the runs (``seed, seed + 1, ...``): Example 1's runs, Example 2's
        experiments.
    runs : int
        Independent runs (Example 1); experiments against realised traffic (Example 2, beside
        its one run of the three policies against the prediction).
    alpha : float
        Risk factor of the planner; equal to the ``alpha`` of the configs below.
    source : str
        Where the scenario was read from (also ``os.fspath(scenario_file)``).
    highway, settings : HighwayScenario, HighwaySettings or None
        Example 1's scenario and run settings (``kind = "highway"``).
    overtaking : OvertakingConfig or None
        Example 2's configuration (``kind = "overtaking"``).
    highway_env : HighwayEnvConfig or None
        The highway-env plug-in's configuration (``kind = "highway-env"``, its ``[highway_env]``
        table, :func:`rapq_verify.highway_env.parse_config`).
    """

    kind: Kind
    name: str
    description: str
    seed: int
    runs: int
    alpha: float
    source: str
    highway: HighwayScenario | None = None
    settings: HighwaySettings | None = None
    overtaking: OvertakingConfig | None = None
    highway_env: Any = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError("kind", self.kind, f"one of {list(KINDS)}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError("seed", self.seed, "an integer seed >= 0")
        if isinstance(self.runs, bool) or not isinstance(self.runs, int) or self.runs < 1:
            raise ConfigError("runs", self.runs, "an integer number of runs >= 1")
        if isinstance(self.alpha, bool) or not isinstance(self.alpha, (int, float)) \
                or not math.isfinite(self.alpha) or self.alpha < 0:
            raise ConfigError("alpha", self.alpha, "a finite risk factor >= 0")
        object.__setattr__(self, "alpha", float(self.alpha))
        if self.kind == "highway-env":            # plug-in kind: its config is rapq_verify.highway_env's
            from .highway_env import HighwayEnvConfig
            if not (isinstance(self.highway_env, HighwayEnvConfig) and self.highway is None
                    and self.settings is None and self.overtaking is None):
                raise ConfigError("highway_env", self.highway_env, "a HighwayEnvConfig (and no other config)")
            alphas = (self.highway_env.alpha,)
        elif self.kind == "highway":
            if not (isinstance(self.highway, HighwayScenario) and isinstance(self.settings, HighwaySettings)
                    and self.overtaking is None):
                raise ConfigError("highway", self.highway, "a HighwayScenario and HighwaySettings (and no overtaking)")
            alphas = (self.highway.alpha, self.settings.alpha)
        else:
            if not (isinstance(self.overtaking, OvertakingConfig) and self.highway is None and self.settings is None
                    and self.highway_env is None):
                raise ConfigError("overtaking", self.overtaking, "an OvertakingConfig (and no highway)")
            alphas = (self.overtaking.alpha,)
        if any(a != self.alpha for a in alphas):
            raise ConfigError("alpha", alphas, f"the scenario's alpha = {self.alpha:g} in every config")

    def with_overrides(self, *, runs: int | None = None, alpha: float | None = None,
                       seed: int | None = None) -> "ScenarioFile":
        """A new scenario with ``runs``, ``alpha`` (into every config) or ``seed`` replaced."""
        runs = self.runs if runs is None else runs
        seed = self.seed if seed is None else seed
        if alpha is None:
            return dataclasses.replace(self, runs=runs, seed=seed)
        if isinstance(alpha, bool) or not isinstance(alpha, (int, float)) or not math.isfinite(alpha) or alpha < 0:
            raise ConfigError("alpha", alpha, "a finite risk factor >= 0")
        alpha = float(alpha)
        if self.kind == "highway-env":
            return dataclasses.replace(self, runs=runs, seed=seed, alpha=alpha,
                                       highway_env=dataclasses.replace(self.highway_env, alpha=alpha))
        if self.kind == "highway":
            return dataclasses.replace(self, runs=runs, seed=seed, alpha=alpha,
                                       highway=dataclasses.replace(self.highway, alpha=alpha),
                                       settings=dataclasses.replace(self.settings, alpha=alpha))
        return dataclasses.replace(self, runs=runs, seed=seed, alpha=alpha,
                                   overtaking=dataclasses.replace(self.overtaking, alpha=alpha))

    def with_settings(self, settings: Sequence[tuple[str, Any]], source: str | None = None,
                      limits: Limits = DEFAULT_LIMITS) -> "ScenarioFile":
        """A new scenario with every ``(dotted key, value)`` of ``settings`` set, as in the file.

        A key names a value of the file's layout (:meth:`to_mapping`): ``alpha``,
        ``settings.n_samples``, ``vehicles[1].x_m``; ``alpha`` reaches every config. The
        result is checked as a file would be, and errors name ``source`` (default: this
        scenario's source with ``(--set)``) and the key.
        """
        source = f"{self.source} (--set)" if source is None else source
        mapping = copy.deepcopy(self.to_mapping())
        for key, value in settings:
            container, last = locate(mapping, key, source=source, field=str(key))
            container[last] = copy.deepcopy(value)
        return from_mapping(mapping, source, limits)

    def __fspath__(self) -> str:
        """The file the scenario was read from (:attr:`source`): a ScenarioFile is an ``os.PathLike``."""
        return self.source

    def attribute(self, err: ConfigError) -> "ScenarioFileError":
        """``err``, raised by a config of this scenario while running it, named by its key in the file.

        (Some checks need the run's products, e.g. that Example 2's ego stays on the road.)
        """
        if isinstance(err, ScenarioFileError):
            return err
        field = err.field
        if field == "alpha":
            key = field
        elif self.kind == "overtaking":
            key = f"overtaking.{field}"
        elif field.split(".")[0] in {f.name for f in dataclasses.fields(HighwaySettings)}:
            key = f"settings.{field}"
        else:
            key = {"gamma": "mdp.gamma"}.get(field, field)
        return ScenarioFileError(self.source, key, err.value, err.expected)

    def to_mapping(self) -> dict[str, Any]:
        """The scenario in the file's layout: JSON- and TOML-ready (lists, numbers, strings)."""
        out: dict[str, Any] = {"kind": self.kind, "name": self.name, "description": self.description,
                               "seed": self.seed, "runs": self.runs, "alpha": self.alpha}
        if self.kind == "overtaking":
            out["overtaking"] = _plain(self.overtaking, exclude=("alpha",))
            return out
        if self.kind == "highway-env":
            out["highway_env"] = {k: v for k, v in self.highway_env.to_mapping().items() if k != "alpha"}
            return out
        hw = self.highway
        out["grid"] = _plain(hw.grid)
        out["ego"] = _plain(_Ego(hw.ego_x_m, hw.ego_y_m, hw.ego_speed_mps))
        out["vehicles"] = [_plain(v) for v in hw.vehicles]
        out["mdp"] = _plain(_Mdp(hw.gamma, hw.goal_rows, hw.edge_rows))
        out["controller"] = _plain(hw.controller)
        out["rewards"] = _plain(hw.rewards)
        out["thresholds"] = _plain(self.settings.thresholds)
        out["settings"] = _plain(self.settings, exclude=("alpha", "thresholds"))
        return out


#: Keys a scenario file may omit (their value is None) and :func:`locate` still finds.
OPTIONAL_KEYS: frozenset[tuple[str, ...]] = frozenset({("settings", "n_samples")})
_SEGMENT = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)")


def locate(mapping: dict[str, Any], key: object, *, source: str, field: str,
           error: type[ScenarioFileError] | None = None) -> tuple[Any, Any]:
    """The container and last segment of the dotted ``key`` (``settings.speed_walk_mps``,
    ``vehicles[1].x_m``) in a scenario's ``mapping`` (:meth:`ScenarioFile.to_mapping`).

    Raises ``error`` (default :class:`ScenarioFileError`) for ``source`` and ``field`` when the
    key is malformed or names no value of the mapping, with the keys that exist there and
    the closest of them.
    """
    error = ScenarioFileError if error is None else error
    steps: list[Any] = []
    for part in key.split(".") if isinstance(key, str) else [None]:
        match = _SEGMENT.fullmatch(part) if part is not None else None
        if match is None:
            raise error(source, field, key, "a dotted key such as settings.speed_walk_mps or vehicles[1].x_m")
        steps.append(match.group(1))
        steps.extend(int(i) for i in re.findall(r"\[(\d+)\]", match.group(2)))
    node: Any = mapping
    for depth, step in enumerate(steps):
        if depth == len(steps) - 1 and isinstance(node, dict) and tuple(steps) in OPTIONAL_KEYS:
            return node, step               # an optional key the scenario leaves out (None)
        ok = (isinstance(node, dict) and isinstance(step, str) and step in node) or \
             (isinstance(node, list) and isinstance(step, int) and step < len(node))
        if not ok:
            options = sorted(node) if isinstance(node, dict) else [f"[0..{len(node) - 1}]"] if isinstance(node, list) \
                else []
            close = difflib.get_close_matches(str(step), [str(o) for o in options], n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            where = ".".join(str(s) for s in steps[:depth]) or "the scenario"
            raise error(source, field, key, f"a key of the scenario file; {where} has {options}{hint}")
        if depth == len(steps) - 1:
            return node, step
        node = node[step]
    raise AssertionError("unreachable")  # pragma: no cover



# --- physical ranges ---------------------------------------------------------------------

_LENGTH_M = (0.1, 100.0)          # a body or cell dimension
_WIDTH_M = (0.1, 20.0)
_POSITION_M = (-1.0e4, 1.0e4)     # a coordinate on a road of at most 10 km
_SPEED_MPS = (-100.0, 100.0)
_PROB = (0.0, 1.0)
_REWARD = (-1.0e6, 1.0e6)
_REWARD_STD = (0.0, 1.0e6)
_DURATION_S = (0.01, 3600.0)
_REWARD_TABLE = {f"rewards.{name}.{field}": (_REWARD_STD if field == "std" else _REWARD)
                 for name in ("sa", "un", "tg", "hr", "lr") for field in ("mean", "std", "low", "high")}
_COMMON = {
    "seed": (0, 2 ** 63 - 1), "runs": (1, 100_000), "alpha": (0.0, 100.0),
    **_REWARD_TABLE, "rewards.dominance_ratio": (0.0, 1.0e6),
    "thresholds.tau_p": _PROB, "thresholds.p_negligible": _PROB,
    "controller.p_straight_success": _PROB, "controller.p_turn_success": _PROB, "controller.p_turn_short": _PROB,
    "controller.turn_columns": (1, 100),
}
_OVERTAKING = {
    "preview_s": _DURATION_S, "tau_env_s": (0.01, 60.0), "gamma": (0.0, 1.0), "horizon_s": _DURATION_S,
    "ego_speed_mps": (0.0, 100.0), "ego_length_m": _LENGTH_M, "ego_width_m": _WIDTH_M,
    "bicycle_length_m": _LENGTH_M, "bicycle_width_m": _WIDTH_M, "car_length_m": _LENGTH_M, "car_width_m": _WIDTH_M,
    "p_turn_right": _PROB, "p_turn_left": _PROB, "prediction_dt_s": (0.01, 60.0), "plan_columns": (1, 1000),
    "control_dt_s": (1.0e-4, 1.0), "check_dt_s": (1.0e-3, 10.0), "lane_change_s": (0.01, 600.0),
    "overtake_out_m[]": _POSITION_M, "overtake_back_m[]": _POSITION_M, "side_car_initial_s_m[]": _POSITION_M,
    "follow_gap_m": (0.0, 1000.0),
    "follow_headway_s": (0.0, 60.0), "follow_decel_mps2": (0.0, 50.0), "follow_relax_s": (0.0, 60.0),
    "p_lead_quantile": _PROB, "n_inputs": (1, 10_000), "grid_ds_m": (0.01, 100.0), "grid_dd_m": (0.01, 100.0),
}
#: The physical range ``(low, high)`` (inclusive) of every number of a scenario file, by its
#: dotted key with ``[]`` for any index. A value outside is refused while the file is read, so
#: nothing downstream (FCL's collision geometry, the grids' allocations) ever sees 1e300.
RANGES: dict[str, tuple[float, float]] = {
    **_COMMON,
    "grid.rows": (1, 1000), "grid.cols": (1, 10_000), "grid.cell_width_m": _LENGTH_M,
    "grid.cell_length_m": _LENGTH_M, "grid.y_min_m": _POSITION_M, "grid.x_min_m": _POSITION_M,
    "ego.x_m": _POSITION_M, "ego.y_m": _POSITION_M, "ego.speed_mps": (0.0, 100.0),
    "vehicles[].x_m": _POSITION_M, "vehicles[].y_m": _POSITION_M, "vehicles[].speed_mps": _SPEED_MPS,
    "vehicles[].length_m": _LENGTH_M, "vehicles[].width_m": _WIDTH_M,
    "mdp.gamma": (0.0, 1.0), "mdp.goal_rows[]": (0, 999), "mdp.edge_rows[]": (0, 999),
    "settings.horizon_s": _DURATION_S, "settings.tau_env_s": (0.01, 60.0), "settings.n_plan": (1, 10_000),
    "settings.tau_safe_s": (0.01, 60.0), "settings.dt_s": (1.0e-4, 1.0), "settings.fcu_dt_s": (1.0e-3, 10.0),
    "settings.fcu_horizon_s": (0.01, 600.0), "settings.p_threshold": _PROB, "settings.tube_initial_m": (0.0, 100.0),
    "settings.tube_disturbance[]": (0.0, 100.0), "settings.speed_walk_mps": (0.0, 100.0),
    "settings.lateral_noise": (0.0, 10.0), "settings.accel_fraction": (0.0, 10.0),
    "settings.success_runs": (1, 1_000_000), "settings.strips_per_row": (1, 100), "settings.n_samples": (1, 1_000_000),
    **{f"overtaking.{key}": value for key, value in {**_OVERTAKING, **{k: v for k, v in _COMMON.items()
                                                                      if "." in k}}.items()},
}
#: Ranges said in the words of the check behind them.
_NOUNS = {"mdp.gamma": "a discount factor in (0, 1]", "overtaking.gamma": "a discount factor in (0, 1]"}
_INDEX = re.compile(r"\[\d+\]")
_UNITS = (("_mps2", " m/s^2"), ("_mps", " m/s"), ("_m", " m"), ("_s", " s"))


def range_of(key: str) -> tuple[float, float] | None:
    """The physical range of the number at the dotted file ``key`` (``vehicles[2].x_m``), or None."""
    return RANGES.get(_INDEX.sub("[]", key))


def _in_range(key: str, value: float) -> str | None:
    """None when ``value`` is in the range of ``key``, else what is expected."""
    bounds = range_of(key)
    if bounds is None or bounds[0] <= value <= bounds[1]:
        return None
    bare = _INDEX.sub("", key)
    unit = next((u for suffix, u in _UNITS if bare.endswith(suffix)), "")
    if key in _NOUNS:
        return _NOUNS[key]
    what = "a probability" if bounds == _PROB else "a value"
    return f"{what} in [{bounds[0]:g}, {bounds[1]:g}]{unit} (the physical range of {_INDEX.sub('[]', key)})"


@dataclass(frozen=True, slots=True)
class _Ego:
    """The ``[ego]`` table of a highway file."""

    x_m: float
    y_m: float
    speed_mps: float

    def __post_init__(self) -> None:
        if not self.speed_mps > 0:
            raise ConfigError("ego.speed_mps", self.speed_mps, "a forward speed > 0 m/s (the grid's time base)")


@dataclass(frozen=True, slots=True)
class _Mdp:
    """The ``[mdp]`` table of a highway file (the local MDP's remaining parameters)."""

    gamma: float
    goal_rows: tuple[int, ...]
    edge_rows: tuple[int, ...]


_TOP = ("kind", "name", "description", "seed", "runs", "alpha")
_HIGHWAY_TABLES = ("grid", "ego", "vehicles", "mdp", "controller", "rewards", "thresholds", "settings")


# --- reading -----------------------------------------------------------------------------

def resolve(scenario: str | os.PathLike[str]) -> Traversable | Path:
    """The file of a shipped scenario name (:data:`SHIPPED`), or ``scenario`` as a path.

    A shipped name wins over a file of the same name in the working directory (write
    ``./highway`` for that file). Raises :class:`ScenarioFileError` for neither.
    """
    text = os.fspath(scenario)
    if text in SHIPPED:
        return resources.files("rapq_verify.scenarios").joinpath(f"{text}.toml")
    path = Path(text)
    if not path.is_file():
        raise ScenarioFileError(text, "scenario", text,
                                f"a shipped scenario ({', '.join(SHIPPED)}) or the path of a TOML file "
                                f"({not_a_file(path)})")
    return path


def template(start: str, name: str) -> str:
    """The text of a new scenario file named ``name``: the shipped scenario ``start``
    (:data:`SHIPPED`) with its comments, under the new name.

    The result loads as the shipped scenario does, with only ``name`` changed.
    """
    if start not in SHIPPED:
        raise ConfigError("from", start, f"a shipped scenario ({', '.join(SHIPPED)})")
    if not isinstance(name, str) or not name.strip() or "\n" in name:
        raise ConfigError("name", name, "a non-empty one-line scenario name")
    text = resources.files("rapq_verify.scenarios").joinpath(f"{start}.toml").read_text(encoding="utf-8")
    line = f'name = "{start}"\n'
    if text.count(line) != 1:      # pragma: no cover - the shipped files have one such line
        raise AssertionError(f"the shipped {start}.toml has no single {line!r}")
    header = (f"# A scenario written by 'rapq-verify init' from the shipped {start!r} scenario, with its\n"
              f"# comments. Edit any value, then: rapq-verify run THIS_FILE.toml. An unknown key, a wrong\n"
              f"# type or an out-of-range value is refused with the key named; every table is the config\n"
              f"# class named in the comments (see its documentation for each field).\n#\n")
    return header + text.replace(line, f"name = {json.dumps(name.strip())}\n")


def not_a_file(path: Path) -> str:
    """Why ``path`` is not a readable file, for an error message: not found, a directory, ..."""
    if path.is_dir():
        return f"{path} is a directory"
    if path.is_symlink() and not path.exists():
        return f"{path} is a dangling symbolic link"
    if not path.exists():
        return f"no file {path.absolute()} was found"
    return f"{path} is not a regular file"


def load(scenario: str | os.PathLike[str], limits: Limits = DEFAULT_LIMITS) -> ScenarioFile:
    """Read and :func:`parse` the scenario file that :func:`resolve` finds."""
    file = resolve(scenario)
    source = str(file)
    try:
        data = file.read_bytes()
    except OSError as err:
        raise ScenarioFileError(source, "file", source, f"a readable file ({err.strerror or err})") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ScenarioFileError(source, "file", data[max(err.start - 10, 0):err.end + 10],
                                "UTF-8 text (TOML)") from None
    return parse(text, source, limits)


def shipped() -> tuple[ScenarioFile, ...]:
    """The shipped scenario files, in the order of :data:`SHIPPED`."""
    return tuple(load(name) for name in SHIPPED)


_AT = re.compile(r"\s*\(at (?:line (\d+), column (\d+)|end of document)\)")


def parse(text: str, source: str, limits: Limits = DEFAULT_LIMITS) -> ScenarioFile:
    """The scenario described by the TOML ``text`` read from ``source`` (pure); see :func:`from_mapping`."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        message = str(err)
        at = _AT.search(message)
        what = _AT.sub("", message)
        lines = text.splitlines() or [""]
        if at is not None and at.group(1):
            n, where = int(at.group(1)), f" at column {at.group(2)}"
        else:
            n, where = len(lines), " at the end of the file"
        line = lines[n - 1].strip() if n <= len(lines) else ""
        raise ScenarioFileError(source, f"line {n}", line, f"valid TOML ({what}{where})") from None
    except RecursionError:
        raise ScenarioFileError(source, "(document)", "nested too deeply to parse",
                                "a scenario file with tables nested a few levels deep") from None
    return from_mapping(data, source, limits)


def from_mapping(data: Mapping[str, Any], source: str, limits: Limits = DEFAULT_LIMITS) -> ScenarioFile:
    """The scenario described by a parsed TOML document (pure); ``source`` names it in errors.

    Every number is checked against its physical range (:data:`RANGES`), then the
    scenario's memory and run-time estimate against ``limits`` (:mod:`rapq_verify.limits`),
    before any model is built.
    """
    r = _Reader(source)
    if not isinstance(data, Mapping):
        r.fail("", data, "a TOML document (a table)")
    kind = data.get("kind", _MISSING)
    if kind not in KINDS:
        r.fail("kind", kind, " or ".join(repr(k) for k in KINDS))
    tables = {"highway": _HIGHWAY_TABLES, "overtaking": ("overtaking",), "highway-env": ("highway_env",)}[kind]
    r.keys(data, "", _TOP + tables)
    top = {"name": str, "description": str, "seed": int, "runs": int, "alpha": float}
    head = {key: r.value(tp, data[key], key) for key, tp in top.items()}
    if not head["name"].strip():
        r.fail("name", head["name"], "a non-empty name")
    if head["seed"] < 0:
        r.fail("seed", head["seed"], "an integer seed >= 0")
    if head["runs"] < 1:
        r.fail("runs", head["runs"], "an integer number of runs >= 1")
    alpha = head["alpha"]
    if alpha < 0:
        r.fail("alpha", alpha, "a risk factor >= 0")
    if kind == "highway-env":                     # plug-in kind: its own parser (rapq_verify.highway_env)
        from .highway_env import parse_config
        try:
            config = parse_config(data["highway_env"], alpha)
        except ConfigError as err:
            r.fail(err.field, err.value, err.expected)
        return ScenarioFile(kind=kind, source=source, highway_env=config, **head)
    if kind == "overtaking":
        config = r.dataclass(OvertakingConfig, data["overtaking"], "overtaking", fixed={"alpha": ("alpha", alpha)})
        r.ranges(data)
        check_limits(data, source, limits, ScenarioFileError)
        return ScenarioFile(kind=kind, source=source, overtaking=config, **head)
    grid = r.dataclass(GridSpec, data["grid"], "grid")
    ego = r.dataclass(_Ego, data["ego"], "ego")
    vehicles = r.value(tuple[Vehicle, ...], data["vehicles"], "vehicles")   # [] (no traffic) is allowed
    mdp = r.dataclass(_Mdp, data["mdp"], "mdp")
    for name in ("goal_rows", "edge_rows"):
        rows = getattr(mdp, name)
        if not rows or any(not 0 <= row < grid.rows for row in rows):
            r.fail(f"mdp.{name}", list(rows), f"one or more rows in [0, {grid.rows}) (grid.rows = {grid.rows})")
    controller = r.dataclass(ControllerModel, data["controller"], "controller")
    rewards = r.dataclass(RewardModel, data["rewards"], "rewards")
    thresholds = r.dataclass(RiskThresholds, data["thresholds"], "thresholds")
    settings = r.dataclass(HighwaySettings, data["settings"], "settings",
                           fixed={"alpha": ("alpha", alpha), "thresholds": ("thresholds", thresholds)})
    keys = {"gamma": "mdp.gamma", "point": "ego", "cell": "ego", "ego_x_m": "ego.x_m", "ego_y_m": "ego.y_m",
            "ego_speed_mps": "ego.speed_mps", "goal_rows": "mdp.goal_rows", "edge_rows": "mdp.edge_rows"}
    scenario = r.attempt(lambda field: keys.get(field, field), HighwayScenario, grid=grid, ego_x_m=ego.x_m,
                         ego_y_m=ego.y_m, ego_speed_mps=ego.speed_mps, vehicles=vehicles, rewards=rewards,
                         gamma=mdp.gamma, alpha=alpha, controller=controller, goal_rows=mdp.goal_rows,
                         edge_rows=mdp.edge_rows)
    r.ranges(data)
    check_limits(data, source, limits, ScenarioFileError)        # before the MDP below is built
    # the local MDP at t = 0 checks what the dataclasses leave open (gamma, the ego on the road)
    r.attempt(lambda field: keys.get(field, field), scenario.mdp, thresholds)
    return ScenarioFile(kind=kind, source=source, highway=scenario, settings=settings, **head)


class _Reader:
    """Type-directed conversion of TOML values, every error naming ``source`` and the key."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, value: object, expected: str) -> NoReturn:
        raise ScenarioFileError(self.source, key or "(document)", value, expected)

    def ranges(self, node: Any, path: str = "") -> None:
        """Every number under ``node`` (a type-checked table) within its physical range (:data:`RANGES`)."""
        if isinstance(node, Mapping):
            for key, value in node.items():
                self.ranges(value, _join(path, str(key)))
        elif isinstance(node, list):
            for i, value in enumerate(node):
                self.ranges(value, f"{path}[{i}]")
        elif isinstance(node, (int, float)) and not isinstance(node, bool):
            outside = _in_range(path, node)
            if outside is not None:
                self.fail(path, node, outside)

    def attempt(self, key_of: Callable[[str], str], fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        """``fn(*args, **kwargs)``, a :class:`ConfigError` re-raised under the file key ``key_of(field)``."""
        try:
            return fn(*args, **kwargs)
        except ScenarioFileError:
            raise
        except ConfigError as err:
            self.fail(key_of(err.field), err.value, err.expected)

    def keys(self, table: Mapping[str, Any], path: str, allowed: tuple[str, ...],
             optional: frozenset[str] = frozenset()) -> None:
        """No key outside ``allowed``, every key of ``allowed`` but the ``optional`` ones present."""
        for key in sorted(set(table) - set(allowed)):
            close = difflib.get_close_matches(key, allowed, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            where = f"[{path}]" if path else "the top level"
            self.fail(_join(path, key), table[key], f"one of the keys of {where}: {', '.join(allowed)}{hint}")
        for key in allowed:
            if key not in table and key not in optional:
                self.fail(_join(path, key), _MISSING, "a value (the key is required)")

    def dataclass(self, cls: type, table: object, path: str,
                  fixed: Mapping[str, tuple[str, Any]] | None = None) -> Any:
        """``cls`` from the TOML table at ``path``; ``fixed`` fields come from elsewhere (their file key, value)."""
        fixed = dict(fixed or {})
        if not isinstance(table, dict):
            self.fail(path, table, f"a table ([{path}])")
        hints = typing.get_type_hints(cls)
        fields = [f for f in dataclasses.fields(cls) if f.init and f.name not in fixed]
        optional = frozenset(f.name for f in fields if _optional(hints[f.name]) is not None)
        self.keys(table, path, tuple(f.name for f in fields), optional)
        kwargs = {name: value for name, (_key, value) in fixed.items()}
        for f in fields:
            if f.name in table:
                tp = hints[f.name]
                kwargs[f.name] = self.value(_optional(tp) or tp, table[f.name], _join(path, f.name))
            else:
                kwargs[f.name] = None
        names = {f.name for f in dataclasses.fields(cls)}

        def key_of(field: str) -> str:
            parts = field.split(".")
            if parts[0] in fixed:
                return fixed[parts[0]][0]
            for start in (0, 1):                       # "gamma", or "grid.rows" / "rewards.hr.mean"
                if len(parts) > start and parts[start] in names:
                    return _join(path, ".".join(parts[start:]))
            return path

        return self.attempt(key_of, cls, **kwargs)

    def value(self, tp: Any, value: object, key: str) -> Any:
        """``value`` converted to the type ``tp`` (a scalar, a tuple, a Literal or a dataclass)."""
        origin, args = typing.get_origin(tp), typing.get_args(tp)
        if tp is bool:
            if not isinstance(value, bool):
                self.fail(key, value, "true or false")
            return value
        if tp is int:
            if isinstance(value, bool) or not isinstance(value, int):
                self.fail(key, value, "an integer")
            return value
        if tp is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                self.fail(key, value, "a number")
            if not math.isfinite(value):
                self.fail(key, value, "a finite number (not NaN or infinite)")
            return float(value)
        if tp is str:
            if not isinstance(value, str):
                self.fail(key, value, "a string")
            return value
        if origin is Literal:
            if value not in args or not isinstance(value, str):
                self.fail(key, value, " or ".join(repr(a) for a in args))
            return value
        if origin is tuple:
            if not isinstance(value, list):
                self.fail(key, value, "an array")
            if len(args) == 2 and args[1] is Ellipsis:
                kinds = (args[0],) * len(value)
            else:
                if len(value) != len(args):
                    self.fail(key, value, f"an array of {len(args)} values")
                kinds = args
            return tuple(self.value(t, v, f"{key}[{i}]") for i, (t, v) in enumerate(zip(kinds, value)))
        if dataclasses.is_dataclass(tp):
            return self.dataclass(tp, value, key)
        raise TypeError(f"scenario files cannot hold a {tp!r} ({key})")  # pragma: no cover - a config type


def _optional(tp: Any) -> Any:
    """``X`` for ``X | None`` (``Optional[X]``), else None."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0]
    return None


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _plain(obj: Any, exclude: tuple[str, ...] = ()) -> Any:
    """A config as plain data in the file's layout (dataclass -> dict, tuple -> list, None omitted)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                if f.init and f.name not in exclude and getattr(obj, f.name) is not None}
    if isinstance(obj, tuple):
        return [_plain(v) for v in obj]
    return obj
