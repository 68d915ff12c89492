"""The ``highway-env`` plug-in: seeded episodes of highway-env (Farama, Gymnasium) with the risk-averse
planner (or highway-env's IDM, or constant IDLE) as the ego policy and the RAU + FCU as a monitor beside it
(``scenarios/highway-env.toml``, docs/highway-env.md).

Its config is :class:`~rapq_verify.highway_env.HighwayEnvConfig` (one ``[highway_env]`` table,
``alpha`` at the top level); a run is one episode per seed ``seed, seed + 1, ...``
(:func:`~rapq_verify.highway_env.run_episodes`), its result a
:class:`~rapq_verify.highway_env.HighwayEnvResult`. The verdict is *violated* when an episode
crashes (highway-env's own collision check), *failed* when a planner decision has no finite
certificate, else *verified*. The report part (episodes' crash / flag / exposure numbers with
Wilson intervals, figures) lives in :mod:`rapq_verify.plugins._highway_env_report`, the
recording part (the ego and the observed vehicles per decision, the monitor's flags) in
:mod:`rapq_verify.plugins._highway_env_recording`. A campaign runs one episode per task
(seed), so ``rapq-verify campaign`` sweeps seeds and any ``highway_env.*`` key (e.g. the
density). highway-env itself is imported only when an episode runs.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Mapping

from ..highway_env import Episode, HighwayEnvConfig, HighwayEnvResult, run_episodes
from ..kinds import CampaignPart, ScenarioKind, lazy, register_kind
from ..limits import Estimate
from ..scenario_files import DURATION_S, LENGTH_M, PROB, FileReader, plain_table
from ..verdict import Judgement

__all__ = ["KIND", "judge_highway_env", "parse_highway_env", "HIGHWAY_ENV_RANGES", "decision_s"]

#: The physical range of every number of a highway-env file's ``[highway_env]`` table.
HIGHWAY_ENV_RANGES: dict[str, tuple[float, float]] = {
    "highway_env.lanes_count": (1, 20), "highway_env.vehicles_count": (0, 1000),
    "highway_env.vehicles_density": (0.01, 100.0), "highway_env.duration_s": DURATION_S,
    "highway_env.policy_frequency_hz": (0.1, 100.0), "highway_env.target_speeds_mps[]": (2.0, 40.0),
    "highway_env.monitor_horizon_s": (0.01, 60.0), "highway_env.monitor_dt_s": (0.001, 10.0),
    "highway_env.lookahead_s": (0.0, 60.0), "highway_env.cell_length_m": LENGTH_M,
    "highway_env.preview_m": (1.0, 1000.0), "highway_env.tau_p": PROB, "highway_env.gamma": (0.0, 1.0),
}

#: A rough upper bound of the wall-clock time of one decision (env step, planner, monitor) [s].
DECISION_S = 0.25
#: Making the env and measuring highway-env's lane-change time, once per run [s].
SETUP_S = 5.0


def decision_s(config: HighwayEnvConfig) -> float:
    """Decisions of one episode (``duration_s`` x ``policy_frequency_hz``)."""
    return config.duration_s * config.policy_frequency_hz


def parse_highway_env(r: FileReader, data: Mapping[str, Any], alpha: float) -> HighwayEnvConfig:
    """The config from the ``[highway_env]`` table of a parsed file (errors name the file and the key).

    Parameters
    ----------
    r : FileReader
    data : Mapping
        The parsed TOML document.
    alpha : float
        The file's risk factor (its one place: the table has no ``alpha``).
    """
    config: HighwayEnvConfig = r.dataclass(HighwayEnvConfig, data["highway_env"], "highway_env",
                                           fixed={"alpha": ("alpha", alpha)})
    return config


def _file_key(field_name: str) -> str:
    return field_name if field_name.startswith("highway_env.") else f"highway_env.{field_name}"


def _estimate(mapping: Mapping[str, Any]) -> Estimate:
    table = mapping.get("highway_env", {})

    def num(key: str, default: float) -> float:
        value = table.get(key, default) if isinstance(table, Mapping) else default
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        return float(value) if ok else default

    runs = mapping.get("runs", 1)
    runs = float(runs) if isinstance(runs, int) and not isinstance(runs, bool) else 1.0
    decisions = num("duration_s", 40.0) * num("policy_frequency_hz", 5.0)
    vehicles = num("vehicles_count", 50.0)
    trace = runs * decisions * (vehicles + 10.0) * 5 * 8.0 * 4.0      # the traces: floats, boxed in Python
    return Estimate((("highway_env.vehicles_count", "the episodes' traces", trace),),
                    (("runs", "the episodes' decisions", runs * decisions * DECISION_S),))


def _steps(sf: Any) -> int:
    return int(sf.runs)


def _run(sf: Any, on_step: Callable[[str], None], on_done: Callable[[], None]) -> HighwayEnvResult:
    config: HighwayEnvConfig = sf.config
    seeds = range(sf.seed, sf.seed + sf.runs)
    label = f"{config.policy} in {config.env_id}"
    on_step(f"{label}: episode 1 of {sf.runs}")

    def done(episode: Episode) -> None:
        on_done()
        if episode.seed + 1 < seeds.stop:
            on_step(f"{label}: episode {episode.seed - seeds.start + 2} of {sf.runs}")

    return run_episodes(config, seeds, done)


def property_of(result: HighwayEnvResult) -> str:
    """The property the episodes of ``result`` are judged by."""
    return (f"no crash of the ego ({result.config.policy} in {result.config.env_id}, highway-env's own collision "
            f"check, info['crashed']) in any of {len(result.episodes)} episodes; every planner decision certified")


def judge_highway_env(result: HighwayEnvResult) -> Judgement:
    """*violated* when an episode crashed (the witness: the first, its seed, time and whether the monitor
    flagged it before); *failed* when a planner decision carries no finite certificate; else *verified*."""
    n = len(result.episodes)
    prop = property_of(result)
    crash = result.first_crash()
    if crash is not None:
        k = result.crashes
        witness = {"type": "crash", "seed": crash.seed, "time_s": crash.crash_time_s, "x_m": crash.trace["x_m"][-1],
                   "y_m": crash.trace["y_m"][-1], "speed_mps": crash.trace["speed_mps"][-1],
                   "flagged_before_crash": crash.flagged_before_crash, "lead_time_s": crash.lead_time_s}
        return Judgement("violated", f"VIOLATED: {k}/{n} episodes crash; the first, seed {crash.seed}, at "
                                     f"{crash.crash_time_s:.1f} s", prop, witness)
    worst = max((e.certificate_max for e in result.episodes), default=0.0)
    if not math.isfinite(worst):
        return Judgement("failed", "FAILED: a planner decision has no finite certificate", prop, None)
    flagged = sum(e.flagged for e in result.episodes)
    return Judgement("verified", f"VERIFIED: 0/{n} episodes crash ({flagged} flagged by the monitor)", prop, None)


def _summary(_sf: Any, result: HighwayEnvResult) -> list[str]:
    eps = result.episodes
    n = len(eps)
    speed = sum(e.mean_speed_mps for e in eps) / n
    changes = sum(e.lane_changes for e in eps) / n
    cfg = result.config
    line = (f"{cfg.policy} (alpha {cfg.alpha:g}) in {cfg.env_id}, density {cfg.vehicles_density:g}: "
            f"{result.crashes}/{n} episodes crash, mean speed {speed:.2f} m/s, {changes:.1f} lane changes per episode")
    if cfg.monitor:
        crashed = [e for e in eps if e.crashed]
        line += (f"; monitor: {sum(e.flagged for e in eps)}/{n} episodes flagged, "
                 f"{sum(bool(e.flagged_before_crash) for e in crashed)}/{len(crashed)} crashes flagged before, "
                 f"high-risk exposure {sum(e.exposure_s for e in eps):.1f} s")
    return [line]


# --- campaigns --------------------------------------------------------------------------------

def _campaign_run(sf: Any, seed: int, _shared: Any) -> tuple[HighwayEnvResult, dict]:
    return run_episodes(sf.config, (seed,)), {}


def _record(result: HighwayEnvResult) -> tuple[dict[str, Any], dict[str, float]]:
    (e,) = result.episodes
    fields = {"crashed": e.crashed, "crash_time_s": e.crash_time_s, "mean_speed_mps": e.mean_speed_mps,
              "lane_changes": e.lane_changes, "exposure_s": e.exposure_s, "n_flags": len(e.flags),
              "flagged": e.flagged, "flagged_before_crash": e.flagged_before_crash, "lead_time_s": e.lead_time_s,
              "max_certificate_relative": e.certificate_max if e.planner_s else None,
              "progress_m": float(e.trace["x_m"][-1] - e.trace["x_m"][0]), "steps": e.steps}
    timings = {"env": e.env_s, "monitor": e.monitor_s, "planner": float(sum(e.planner_s))}
    return fields, timings


def _number(v: object, nullable: bool = False) -> bool:
    if v is None:
        return nullable
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


_RECORD_FIELDS: dict[str, Callable[[Any], bool]] = {
    "crashed": lambda v: isinstance(v, bool), "flagged": lambda v: isinstance(v, bool),
    "flagged_before_crash": lambda v: v is None or isinstance(v, bool),
    "crash_time_s": lambda v: _number(v, True), "lead_time_s": lambda v: _number(v, True),
    "mean_speed_mps": _number, "exposure_s": lambda v: _number(v) and v >= 0, "progress_m": _number,
    "max_certificate_relative": lambda v: v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)),
    "lane_changes": lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0,
    "n_flags": lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0,
    "steps": lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 1,
}


def _check_record(record: Mapping[str, Any]) -> str | None:
    for key, ok in _RECORD_FIELDS.items():
        if key not in record:
            return f"{key}: missing"
        if not ok(record[key]):
            return f"{key} = {record[key]!r}: not a highway-env episode's value"
    return None


def _check_report(doc: Any) -> None:
    doc.need("figures.episodes", lambda v: isinstance(v, list) and len(v) > 0 and all(
        isinstance(e, dict) and isinstance(e.get("t_s"), list) and isinstance(e.get("x_m"), list)
        and isinstance(e.get("speed_mps"), list) and isinstance(e.get("flag_times_s"), list) for e in v),
        "a non-empty array of episodes (t_s, x_m, speed_mps, flag_times_s)")
    doc.need("figures.outcomes", lambda v: isinstance(v, dict), "an object")


KIND = register_kind(ScenarioKind(
    name="highway-env", title="highway-env (Gymnasium) episodes, monitored by the RAU and FCU",
    config_type=HighwayEnvConfig, result_type=HighwayEnvResult, tables=("highway_env",), parse=parse_highway_env,
    to_mapping=lambda config: {"highway_env": plain_table(config, exclude=("alpha",))},
    with_alpha=lambda config, alpha: dataclasses.replace(config, alpha=alpha), file_key=_file_key,
    ranges=HIGHWAY_ENV_RANGES, estimate=_estimate, steps=_steps, run=_run, judge=judge_highway_env,
    summary=_summary,
    report=lazy("rapq_verify.plugins._highway_env_report", "highway_env_report"),
    figures=lazy("rapq_verify.plugins._highway_env_report", "highway_env_figures"),
    recording=lazy("rapq_verify.plugins._highway_env_recording", "highway_env_recording"),
    check_report=_check_report,
    campaign=CampaignPart(
        run=_campaign_run, record=_record,
        outcomes=("status", "crashed", "crash_time_s", "flagged", "n_flags", "flagged_before_crash", "lead_time_s",
                  "exposure_s", "mean_speed_mps", "lane_changes", "progress_m", "max_certificate_relative",
                  "wall_s"),
        metrics=("exposure_s", "mean_speed_mps", "lane_changes", "n_flags", "progress_m", "crash_time_s"),
        rate=("crashes", "crashed"),
        counted=lambda record: bool(record.get("crashed")),
        property="no episode's ego crashes (highway-env's own collision check), every planner decision certified",
        check_record=_check_record,
        margin=("exposure_s", "time in a high-risk cell in an episode [s]",
                "Each episode's high-risk exposure (the time the ego's cell was at an occupancy of at least tau_p), "
                "over the episodes of each variant.", False),
        columns=(("median exposure [s]", "exposure_s"), ("median speed [m/s]", "mean_speed_mps"),
                 ("median lane changes", "lane_changes"))),
    run_time_s=lambda sf: SETUP_S + sf.runs * decision_s(sf.config) * DECISION_S,
    html={"events": lazy("rapq_verify.plugins._highway_env_report", "events_html"),
          "glossary_skip": frozenset({"space-time grid", "env / pl / rpl"}), "witness_drawn": False}))
