"""Size limits of scenarios and campaigns: a memory and time estimate made before anything is allocated.

A scenario file is plain numbers, and a few of them multiply into the size of a run: the
grid's cells, the preview samples, the integration and check steps, the vehicles, the
runs; a campaign multiplies again by its seeds and variants. :func:`estimate` turns a
scenario's mapping (the file's layout, :meth:`~rapq_verify.scenario_files.ScenarioFile.to_mapping`)
into an :class:`Estimate` of its peak memory and its run time by the terms that scale,
without building anything, and :func:`check` refuses one above the :class:`Limits` with
a one-line error that names the quantity, its estimate, the limit and the option that
raises it (``--max-memory-gib``, ``--max-time-s``).

The coefficients are coarse upper-ish figures measured on the shipped scenarios (a run of
the shipped highway, 600 steps and 60 risk assessments on 429 cells, takes about 1 s);
the estimate's job is to tell a 1e5 x 1e5 grid (7 PiB) or ``horizon_s = 1e9`` from a
real scenario, not to predict to a percent. A campaign's estimate is the sum over its
variants of one run's time times its seeds (:func:`campaign_estimate`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping

from .errors import ConfigError, Text

#: How a caller builds its own error for a refused estimate: ``error(source, key, value, expected)``
#: (e.g. the scenario file's or the campaign file's error class).
ErrorFactory = Callable[[str, str, object, str], ConfigError]

__all__ = ["Limits", "DEFAULT_LIMITS", "Estimate", "estimate", "highway_estimate", "overtaking_estimate", "check", "campaign_check", "LimitError"]

_GIB = 1024 ** 3
_F8 = 8.0                      # bytes of a float64


class LimitError(ConfigError):
    """A scenario or campaign whose estimated memory or run time is above the limit."""


@dataclass(frozen=True, slots=True)
class Limits:
    """The largest estimated peak memory [GiB] and run time [s] accepted.

    ``max_time_s`` bounds one scenario run (``rapq-verify run``: all its runs), and a
    campaign's total (every run of every variant, before dividing among workers).
    """

    max_memory_gib: float = 4.0
    max_time_s: float = 3600.0
    max_campaign_time_s: float = 7 * 24 * 3600.0

    def __post_init__(self) -> None:
        for name in ("max_memory_gib", "max_time_s", "max_campaign_time_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value <= 0:
                raise ConfigError(name, value, "a positive finite number")


DEFAULT_LIMITS = Limits()


@dataclass(frozen=True, slots=True)
class Estimate:
    """Estimated peak memory [bytes] and run time [s], by term (``(key, what, amount)``)."""

    memory_terms: tuple[tuple[str, str, float], ...]
    time_terms: tuple[tuple[str, str, float], ...]

    @property
    def memory_bytes(self) -> float:
        return sum(t[2] for t in self.memory_terms)

    @property
    def time_s(self) -> float:
        return sum(t[2] for t in self.time_terms)

    def largest(self, which: str) -> tuple[str, str, float]:
        terms = self.memory_terms if which == "memory" else self.time_terms
        return max(terms, key=lambda t: t[2])


def _num(mapping: Mapping[str, Any], *path: str, default: float = 1.0) -> float:
    node: Any = mapping
    for step in path:
        if not isinstance(node, Mapping) or step not in node:
            return default
        node = node[step]
    if isinstance(node, bool) or not isinstance(node, (int, float)) or not math.isfinite(node):
        return default
    return float(node)


def _steps(span_s: float, dt_s: float) -> float:
    return max(span_s, 0.0) / dt_s if dt_s > 0 else math.inf


def estimate(mapping: Mapping[str, Any]) -> Estimate:
    """The estimate of the scenario in the file's layout (a parsed file, before any model is built),
    by its kind's :attr:`~rapq_verify.kinds.ScenarioKind.estimate`."""
    from .kinds import kind_named

    return kind_named(mapping.get("kind")).estimate(mapping)


def overtaking_estimate(mapping: Mapping[str, Any]) -> Estimate:
    """The estimate of an Example 2 file's mapping (its ``[overtaking]`` table and ``runs``).

    Parameters
    ----------
    mapping : Mapping
        The file's layout.
    """
    return _overtaking(mapping.get("overtaking", {}), _num(mapping, "runs"))


def _term(what: str, amount: float, *factors: tuple[str, float, float]) -> tuple[str, str, float]:
    """A term of an estimate, named by the factor furthest above its shipped value (``(key, value, shipped)``)."""
    key = max(factors, key=lambda f: f[1] / f[2] if f[2] > 0 else math.inf)[0]
    return key, what, amount


def highway_estimate(m: Mapping[str, Any]) -> Estimate:
    """The estimate of an Example 1 file's mapping (grid, traffic, settings, runs).

    Parameters
    ----------
    m : Mapping
        The file's layout.
    """
    runs = _num(m, "runs")
    rows, cols = _num(m, "grid", "rows"), _num(m, "grid", "cols")
    cells = rows * cols
    s = m.get("settings", {})
    vehicles = float(len(m.get("vehicles", []))) if isinstance(m.get("vehicles"), list) else 1.0
    samples = _num(s, "n_samples", default=1.0)
    strips = _num(s, "strips_per_row")
    n_plan = _num(s, "n_plan")
    horizon = _num(s, "horizon_s")
    steps = _steps(horizon, _num(s, "dt_s"))
    updates = _steps(horizon, _num(s, "tau_env_s"))
    fcu_steps = _steps(_num(s, "fcu_horizon_s"), _num(s, "fcu_dt_s"))
    success = _num(s, "success_runs") if s.get("controller") == "measured" else 0.0
    modes = 2.0                                       # the file's alpha and risk neutral
    # each factor with its value in the shipped highway scenario, to name the one that grew
    f_cells = ("grid.rows x grid.cols", cells, 429.0)
    f_runs = ("runs", runs, 10.0)
    f_samples = ("settings.n_samples", samples, 1.0)
    f_strips = ("settings.strips_per_row", strips, 4.0)
    f_plan = ("settings.n_plan", n_plan, 39.0)
    f_horizon = ("settings.horizon_s", horizon, 12.0)
    f_steps = ("settings.dt_s", steps / max(horizon, 1e-9), 50.0)
    f_updates = ("settings.tau_env_s", updates / max(horizon, 1e-9), 5.0)
    f_fcu = ("settings.fcu_dt_s", fcu_steps, 156.0)
    f_vehicles = ("vehicles", vehicles, 4.0)
    memory = (
        _term(f"{cells:.3g} cells of the local MDP", cells * 3 * 64 * _F8, f_cells),
        _term(f"{samples:.3g} preview samples per (cell, action) of {cells:.3g} cells",
              cells * 3 * samples * 2 * _F8, f_samples, f_cells),
        _term(f"{strips:.3g} strips per row of {cells:.3g} cells over {n_plan:.3g} columns",
              cells * strips * max(n_plan, 1.0) * 2 * _F8, f_strips, f_cells, f_plan),
        _term(f"{steps:.3g} integration steps of {runs:.3g} runs", runs * modes * steps * 64 * _F8,
              f_steps, f_horizon, f_runs),
        _term(f"{updates:.3g} risk assessments of {cells:.3g} cells recorded in each of {runs:.3g} runs",
              runs * modes * updates * cells * strips * 4 * _F8, f_cells, f_updates, f_horizon, f_runs, f_strips),
        _term(f"{fcu_steps:.3g} FCU check steps of {cells:.3g} cells", fcu_steps * cells * 8 * _F8, f_fcu, f_cells),
        _term(f"{vehicles:.3g} vehicles over {steps:.3g} steps and {updates * fcu_steps:.3g} check steps",
              runs * modes * vehicles * (steps + updates * fcu_steps) * 8 * _F8,
              f_vehicles, f_steps, f_fcu, f_updates, f_horizon, f_runs),
    )
    time = (
        _term(f"{steps:.3g} integration steps of {runs:.3g} runs", runs * modes * steps * 3e-4,
              f_steps, f_horizon, f_runs),
        _term(f"{updates:.3g} risk assessments and plans of {cells:.3g} cells in each of {runs:.3g} runs",
              runs * modes * updates * cells * strips * (vehicles + 1) * 2e-6,
              f_cells, f_updates, f_horizon, f_runs, f_vehicles, f_strips),
        _term(f"{samples:.3g} preview samples per (cell, action)", runs * modes * updates * cells * 3 * samples * 2e-7,
              f_samples, f_cells, f_updates, f_horizon, f_runs),
        _term(f"{fcu_steps:.3g} FCU check steps per assessment",
              runs * modes * updates * fcu_steps * (vehicles + 1) * 1e-5,
              f_fcu, f_updates, f_horizon, f_runs, f_vehicles),
        _term(f"{vehicles:.3g} vehicles over {steps:.3g} steps", runs * modes * vehicles * steps * 2e-5,
              f_vehicles, f_steps, f_horizon, f_runs),
        _term(f"{success:.3g} closed-loop runs per action", success * 3 * 3e-3, ("settings.success_runs", success, 400.0)),
    )
    return Estimate(memory, time)


def _overtaking(o: Any, runs: float = 1.0) -> Estimate:
    o = o if isinstance(o, Mapping) else {}
    horizon = _num(o, "horizon_s")
    preview = _num(o, "preview_s")
    prediction = _steps(horizon + preview, _num(o, "prediction_dt_s"))
    cells = _steps(200.0, _num(o, "grid_ds_m")) * _steps(7.0, _num(o, "grid_dd_m"))
    inputs = _num(o, "n_inputs")
    control = _steps(horizon, _num(o, "control_dt_s"))
    checks = _steps(horizon, _num(o, "check_dt_s"))
    updates = _steps(horizon, _num(o, "tau_env_s"))
    columns = _num(o, "plan_columns")
    f_cells = ("overtaking.grid_ds_m x overtaking.grid_dd_m", cells, 5600.0)
    f_inputs = ("overtaking.n_inputs", inputs, 41.0)
    f_prediction = ("overtaking.prediction_dt_s", prediction, 26.0)
    f_control = ("overtaking.control_dt_s", control, 200.0)
    f_checks = ("overtaking.check_dt_s", checks, 100.0)
    f_updates = ("overtaking.tau_env_s", updates, 22.2)
    f_columns = ("overtaking.plan_columns", columns, 6.0)
    memory = (
        _term(f"{cells:.3g} reach cells x {inputs:.3g} inputs", cells * inputs * 10 * 12.0 * 3, f_cells, f_inputs),
        _term(f"{prediction:.3g} prediction steps of {cells:.3g} cells", prediction * cells * 4 * _F8,
              f_prediction, f_cells),
        _term(f"{control:.3g} control steps", control * 3 * 64 * _F8, f_control),
        _term(f"{checks:.3g} check steps", checks * 3 * 64 * _F8, f_checks),
    )
    time = (
        _term(f"{cells:.3g} reach cells x {inputs:.3g} inputs", cells * inputs * 3 * 2e-6, f_cells, f_inputs),
        _term(f"{prediction:.3g} prediction steps of {cells:.3g} cells", prediction * cells * 3 * 5e-7,
              f_prediction, f_cells),
        _term(f"{control:.3g} control steps", control * 3 * 2e-4, f_control),
        _term(f"{checks:.3g} check steps", checks * 3 * 2e-4, f_checks),
        _term(f"{updates:.3g} plans of {columns:.3g} columns", updates * columns * 3e-3, f_updates, f_columns),
        _term(f"{runs:.3g} experiments of {updates:.3g} predictions of {prediction:.3g} steps",
              runs * updates * (prediction * cells * 3 * 5e-7 / 2 + columns * 3e-3 + control * 2e-4),
              ("runs", runs, 10.0), f_updates, f_prediction, f_cells),
    )
    return Estimate(memory, time)


def _size(n_bytes: float) -> str:
    if not math.isfinite(n_bytes):
        return "an unbounded amount"
    for unit, scale in (("EiB", 1024.0 ** 6), ("PiB", 1024.0 ** 5), ("TiB", 1024.0 ** 4), ("GiB", _GIB),
                        ("MiB", 1024.0 ** 2)):
        if n_bytes >= scale:
            return f"{n_bytes / scale:.3g} {unit}"
    return f"{n_bytes / 1024:.3g} KiB"


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "an unbounded time"
    for unit, scale in (("years", 365.25 * 86400), ("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if seconds >= scale:
            return f"{seconds / scale:.3g} {unit}"
    return f"{seconds:.3g} s"


def check(mapping: Mapping[str, Any], source: str, limits: Limits = DEFAULT_LIMITS,
          error: ErrorFactory | None = None) -> Estimate:
    """The estimate of ``mapping``; raises ``error(source, key, ...)`` (a :class:`LimitError` when
    None) when its memory or time is above ``limits``."""
    found = estimate(mapping)
    memory_limit = limits.max_memory_gib * _GIB
    if not found.memory_bytes <= memory_limit:
        key, what, _ = found.largest("memory")
        _refuse(error, source, key, what,
                f"a scenario needing at most {limits.max_memory_gib:g} GiB (estimated {_size(found.memory_bytes)} of "
                f"memory, mostly for this; raise the limit with --max-memory-gib)")
    if not found.time_s <= limits.max_time_s:
        key, what, _ = found.largest("time")
        _refuse(error, source, key, what,
                f"a scenario running at most {_duration(limits.max_time_s)} (estimated {_duration(found.time_s)}, "
                "mostly for this; raise the limit with --max-time-s)")
    return found


def campaign_check(per_run_s: float, n_runs: int, seeds: int, n_variants: int, source: str,
                   limits: Limits, error: ErrorFactory) -> None:
    """Refuse a campaign whose runs together are estimated above ``limits.max_campaign_time_s``.

    ``per_run_s`` is the largest estimate of one run among the variants.
    """
    total = per_run_s * n_runs
    if not total <= limits.max_campaign_time_s:
        key = "seeds" if seeds >= n_variants else "sweep"
        _refuse(error, source, key, f"{n_runs:.3g} runs ({n_variants} variants x {seeds} seeds)",
                f"a campaign running at most {_duration(limits.max_campaign_time_s)} in all (estimated "
                f"{_duration(total)} at {_duration(per_run_s)} a run; raise the limit with --max-time-s)")


def _refuse(error: ErrorFactory | None, source: str, key: str, what: str, expected: str) -> None:
    if error is None:
        raise LimitError(f"{source}: {key}", Text(what), expected)
    raise error(source, key, Text(what), expected)
