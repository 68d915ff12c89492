"""Scenario files: TOML mapped onto the typed, frozen config of the scenario's kind.

A scenario file holds what a run needs and nothing else; every key is checked:

.. code-block:: toml

    kind = "highway"            # a registered kind: "highway", "overtaking", "lane_closure", ...
    name = "highway"
    description = "one line shown by `rapq-verify scenarios`"
    seed = 0                    # integer >= 0: first seed of the runs
    runs = 10                   # integer >= 1 (overtaking: experiments against realised traffic)
    alpha = 0.2                 # risk factor >= 0 of the planner

    # then the kind's tables (rapq_verify.kinds.ScenarioKind.tables), read by its plug-in:
    # kind = "highway" (rapq_verify.plugins.highway): [grid], [ego] (initial state and body),
    #   [[vehicles]], [mdp], [controller], [rewards], [thresholds], [settings]
    # kind = "overtaking" (rapq_verify.plugins.overtaking): [overtaking]
    # kind = "lane_closure" (rapq_verify.plugins.lane_closure): the highway's tables and [closure]

The common keys are read here; the kind's tables by its plug-in
(:attr:`~rapq_verify.kinds.ScenarioKind.parse`, with a :class:`FileReader`), into one
typed, immutable config, :attr:`ScenarioFile.config`, whose ``alpha`` is the scenario's.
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
:class:`~rapq_verify.pipeline.HighwaySettings` and :class:`~rapq_verify.overtaking.OvertakingConfig`,
and the lane closure (``docs/scenarios.md``).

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
from .kinds import kind_named, kinds
from .limits import DEFAULT_LIMITS, Limits, check as check_limits

__all__ = ["SHIPPED", "ScenarioFile", "ScenarioFileError", "FileReader", "resolve", "load", "parse", "not_a_file",
           "from_mapping", "shipped", "locate", "parse_value", "template", "OPTIONAL_KEYS", "RANGES", "range_of",
           "plain_table", "TOP_RANGES", "PLANNER_RANGES"]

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
    """A scenario as a file describes it: the common keys and the one typed config of its kind.

    Attributes
    ----------
    kind : str
        The scenario's kind, a registered plug-in (:func:`rapq_verify.kinds.kind_named`).
    name, description : str
    seed : int
        First seed of the runs (``seed, seed + 1, ...``): Example 1's runs, Example 2's
        experiments.
    runs : int
        Independent runs (Example 1); experiments against realised traffic (Example 2, beside
        its one run of the three policies against the prediction).
    source : str
        Where the scenario was read from (also ``os.fspath(scenario_file)``).
    config : object
        The kind's typed, immutable config (``kinds.kind_named(kind).config_type``), e.g.
        :class:`~rapq_verify.plugins.highway.HighwayConfig` or
        :class:`~rapq_verify.overtaking.OvertakingConfig`. The planner's risk factor is
        ``config.alpha``, its one place (:attr:`alpha` reads it).
    """

    kind: str
    name: str
    description: str
    seed: int
    runs: int
    source: str
    config: Any

    def __post_init__(self) -> None:
        kind = kind_named(self.kind)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError("seed", self.seed, "an integer seed >= 0")
        if isinstance(self.runs, bool) or not isinstance(self.runs, int) or self.runs < 1:
            raise ConfigError("runs", self.runs, "an integer number of runs >= 1")
        if not isinstance(self.config, kind.config_type):
            raise ConfigError("config", type(self.config).__name__,
                              f"a {kind.config_type.__name__} (the config of a {self.kind!r} scenario)")
        _check_alpha(self.config.alpha)

    @property
    def alpha(self) -> float:
        """The planner's risk factor (>= 0), read from the config (:attr:`config`)."""
        return float(self.config.alpha)

    def with_overrides(self, *, runs: int | None = None, alpha: float | None = None,
                       seed: int | None = None) -> "ScenarioFile":
        """A new scenario with ``runs``, ``alpha`` (the config's) or ``seed`` replaced."""
        runs = self.runs if runs is None else runs
        seed = self.seed if seed is None else seed
        if alpha is None:
            return dataclasses.replace(self, runs=runs, seed=seed)
        config = kind_named(self.kind).with_alpha(self.config, _check_alpha(alpha))
        return dataclasses.replace(self, runs=runs, seed=seed, config=config)

    def with_settings(self, settings: Sequence[tuple[str, Any]], source: str | None = None,
                      limits: Limits = DEFAULT_LIMITS) -> "ScenarioFile":
        """A new scenario with every ``(dotted key, value)`` of ``settings`` set, as in the file.

        A key names a value of the file's layout (:meth:`to_mapping`): ``alpha``,
        ``settings.n_samples``, ``vehicles[1].x_m``. The result is checked as a file would
        be, and errors name ``source`` (default: this scenario's source with ``(--set)``)
        and the key.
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
        """``err``, raised by the config of this scenario while running it, named by its key in the file.

        (Some checks need the run's products, e.g. that Example 2's ego stays on the road.)
        """
        if isinstance(err, ScenarioFileError):
            return err
        key = "alpha" if err.field == "alpha" else kind_named(self.kind).file_key(err.field)
        return ScenarioFileError(self.source, key, err.value, err.expected)

    def to_mapping(self) -> dict[str, Any]:
        """The scenario in the file's layout: JSON- and TOML-ready (lists, numbers, strings)."""
        return {"kind": self.kind, "name": self.name, "description": self.description, "seed": self.seed,
                "runs": self.runs, "alpha": self.alpha, **kind_named(self.kind).to_mapping(self.config)}


def _check_alpha(alpha: object) -> float:
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float)) or not math.isfinite(alpha) or alpha < 0:
        raise ConfigError("alpha", alpha, "a finite risk factor >= 0")
    return float(alpha)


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
# Building blocks of the kinds' ranges (:attr:`rapq_verify.kinds.ScenarioKind.ranges`).

LENGTH_M = (0.1, 100.0)           # a body or cell dimension
WIDTH_M = (0.1, 20.0)
POSITION_M = (-1.0e4, 1.0e4)      # a coordinate on a road of at most 10 km
SPEED_MPS = (-100.0, 100.0)
PROB = (0.0, 1.0)
DURATION_S = (0.01, 3600.0)
_REWARD = (-1.0e6, 1.0e6)
_REWARD_STD = (0.0, 1.0e6)
#: The ranges of the keys every scenario file has (the top level).
TOP_RANGES: dict[str, tuple[float, float]] = {"seed": (0, 2 ** 63 - 1), "runs": (1, 100_000), "alpha": (0.0, 100.0)}
#: The ranges of the planner's tables (``[rewards]``, ``[thresholds]``, ``[controller]``), by key in the table.
PLANNER_RANGES: dict[str, tuple[float, float]] = {
    **{f"rewards.{name}.{field}": (_REWARD_STD if field == "std" else _REWARD)
       for name in ("sa", "un", "tg", "hr", "lr") for field in ("mean", "std", "low", "high")},
    "rewards.dominance_ratio": (0.0, 1.0e6),
    "thresholds.tau_p": PROB, "thresholds.p_negligible": PROB,
    "controller.p_straight_success": PROB, "controller.p_turn_success": PROB, "controller.p_turn_short": PROB,
    "controller.turn_columns": (1, 100),
}
_INDEX = re.compile(r"\[\d+\]")
_UNITS = (("_mps2", " m/s^2"), ("_mps", " m/s"), ("_m", " m"), ("_s", " s"))


def _all_ranges() -> dict[str, tuple[float, float]]:
    ranges = dict(TOP_RANGES)
    for kind in kinds().values():
        ranges.update(kind.ranges)
    return ranges


RANGES: dict[str, tuple[float, float]]
"""Every registered kind's ranges by dotted key (computed when read: the plug-ins register them)."""


def __getattr__(name: str) -> Any:
    if name == "RANGES":          # the registered kinds' ranges: known once the plug-ins are imported
        return _all_ranges()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def range_of(key: str, kind: str | None = None) -> tuple[float, float] | None:
    """The physical range of the number at the dotted file ``key`` (``vehicles[2].x_m``), or None.

    ``RANGES`` (a module attribute) holds every registered kind's ranges by key; with
    ``kind``, only that kind's (and the top level's) are searched.
    """
    bare = _INDEX.sub("[]", key)
    if bare in TOP_RANGES:
        return TOP_RANGES[bare]
    if kind is not None:
        return kind_named(kind).ranges.get(bare)
    return _all_ranges().get(bare)


def _in_range(key: str, value: float, kind: str) -> str | None:
    """None when ``value`` is in the range of ``key`` (for a file of ``kind``), else what is expected."""
    bounds = range_of(key, kind)
    if bounds is None or bounds[0] <= value <= bounds[1]:
        return None
    bare = _INDEX.sub("", key)
    unit = next((u for suffix, u in _UNITS if bare.endswith(suffix)), "")
    if bare.endswith("gamma") and bounds == (0.0, 1.0):
        return "a discount factor in (0, 1]"
    what = "a probability" if bounds == PROB else "a value"
    return f"{what} in [{bounds[0]:g}, {bounds[1]:g}]{unit} (the physical range of {_INDEX.sub('[]', key)})"


_TOP = ("kind", "name", "description", "seed", "runs", "alpha")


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

    The common keys are read here, the kind's tables by its plug-in
    (:attr:`rapq_verify.kinds.ScenarioKind.parse`). Every number is checked against its
    physical range (:func:`range_of`), then the scenario's memory and run-time estimate
    against ``limits`` (:mod:`rapq_verify.limits`), before any model is built.
    """
    r = FileReader(source)
    if not isinstance(data, Mapping):
        r.fail("", data, "a TOML document (a table)")
    registered = kinds()
    name = data.get("kind", _MISSING)
    if not isinstance(name, str) or name not in registered:
        r.fail("kind", name, " or ".join(repr(k) for k in registered))
    kind = registered[name]
    r.keys(data, "", _TOP + kind.tables)
    top = {"name": str, "description": str, "seed": int, "runs": int}
    head = {key: r.value(tp, data[key], key) for key, tp in top.items()}
    if not head["name"].strip():
        r.fail("name", head["name"], "a non-empty name")
    if head["seed"] < 0:
        r.fail("seed", head["seed"], "an integer seed >= 0")
    if head["runs"] < 1:
        r.fail("runs", head["runs"], "an integer number of runs >= 1")
    alpha = r.value(float, data["alpha"], "alpha")
    if alpha < 0:
        r.fail("alpha", alpha, "a risk factor >= 0")
    try:
        config = kind.parse(r, data, alpha)
    except ArithmeticError:            # e.g. 1e300 squared in a config's check: name the out-of-range key
        r.ranges(data, kind=name)
        raise
    r.ranges(data, kind=name)
    check_limits(data, source, limits, ScenarioFileError)        # before any model is built
    kind.check(r, config)
    return ScenarioFile(kind=name, source=source, config=config, **head)


class FileReader:
    """Type-directed conversion of TOML values, every error naming ``source`` and the key.

    A plug-in's :attr:`~rapq_verify.kinds.ScenarioKind.parse` reads its tables with it:
    :meth:`dataclass` maps a table onto a config dataclass by its fields, :meth:`value`
    converts one value by its type, :meth:`attempt` re-raises a config's
    :class:`ConfigError` under the file's key, :meth:`fail` raises a
    :class:`ScenarioFileError`.

    Parameters
    ----------
    source : str
        The file, named in every error.
    """

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, value: object, expected: str) -> NoReturn:
        raise ScenarioFileError(self.source, key or "(document)", value, expected)

    def ranges(self, node: Any, path: str = "", *, kind: str) -> None:
        """Every number under ``node`` (a type-checked table) within its physical range (:func:`range_of`)."""
        if isinstance(node, Mapping):
            for key, value in node.items():
                self.ranges(value, _join(path, str(key)), kind=kind)
        elif isinstance(node, list):
            for i, value in enumerate(node):
                self.ranges(value, f"{path}[{i}]", kind=kind)
        elif isinstance(node, (int, float)) and not isinstance(node, bool):
            outside = _in_range(path, node, kind)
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
            return tuple(self.value(t, v, f"{key}[{i}]") for i, (t, v) in enumerate(zip(kinds, value, strict=True)))
        if isinstance(tp, type) and dataclasses.is_dataclass(tp):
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


def plain_table(obj: Any, exclude: tuple[str, ...] = ()) -> Any:
    """A config as plain data in the file's layout (dataclass -> dict, tuple -> list, None omitted)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: plain_table(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                if f.init and f.name not in exclude and getattr(obj, f.name) is not None}
    if isinstance(obj, tuple):
        return [plain_table(v) for v in obj]
    return obj
