"""The highway-env part of the report: its data (:func:`highway_env_report`), its figures
(:func:`highway_env_figures`) and its events table (:func:`events_html`).

The JSON part: per episode its outcome (crash, the monitor's flags, high-risk exposure,
speed, lane changes) under ``figures.episodes`` with the ego's trace per decision; the
totals under ``summary``; and the 95 % Wilson score intervals of the crash rate (the
verdict's qualification) and of the flag rate (``figures.outcomes``). The figures are
drawn from ``report.json`` alone: the ego's speed over time per episode with the flags and
crashes marked, and the episodes' outcomes (exposure, flags, crash).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
from matplotlib.figure import Figure

from .. import palette
from ..highway_env import HighwayEnvResult
from ..report import CONFIDENCE, _arr, _esc, _name, _table, _verdict_entry, wilson_interval
from .highway_env import KIND, judge_highway_env

__all__ = ["highway_env_report", "highway_env_figures", "events_html"]


def _wilson(k: int, n: int) -> dict[str, Any]:
    low, high = wilson_interval(k, n)
    return {"runs": n, "count": k, "wilson_low": low, "wilson_high": high}


def highway_env_report(scenario_file: Any, result: HighwayEnvResult) -> dict:
    """The highway-env part of :func:`~rapq_verify.report.build_report`.

    Parameters
    ----------
    scenario_file : ScenarioFile or None
    result : HighwayEnvResult
    """
    cfg = result.config
    eps = result.episodes
    n, crashes, flagged = len(eps), result.crashes, sum(e.flagged for e in eps)
    crash = _wilson(crashes, n)
    variant = cfg.policy
    qualification = {"confidence": CONFIDENCE,
                     "method": "Wilson score interval of the crash rate per episode (seeded highway-env "
                               "episodes, highway-env's own collision check)",
                     "variants": {variant: {"runs": n, "collisions": crashes, "wilson_low": crash["wilson_low"],
                                            "wilson_high": crash["wilson_high"]}}}
    crashed = [e for e in eps if e.crashed]
    episodes = [{**{k: v for k, v in e.summary().items() if k != "flags"},
                 "n_flags": len(e.flags), "flag_times_s": [f.time_s for f in e.flags],
                 "flags": [{"time_s": f.time_s, "witness_time_s": f.witness_time_s, "box_m": list(f.box_m),
                            "box_s": list(f.box_s), "p_collision": f.p_collision, "ego_xy_m": list(f.ego_xy_m)}
                           for f in e.flags],
                 "t_s": list(e.trace["t_s"]), "x_m": list(e.trace["x_m"]), "y_m": list(e.trace["y_m"]),
                 "speed_mps": list(e.trace["speed_mps"]), "lane": list(e.trace["lane"])} for e in eps]
    summary = {variant: {
        "episodes": n, "crashes": crashes, "crash_rate_wilson_low": crash["wilson_low"],
        "crash_rate_wilson_high": crash["wilson_high"], "flagged_episodes": flagged,
        "flag_rate_wilson_low": _wilson(flagged, n)["wilson_low"],
        "flag_rate_wilson_high": _wilson(flagged, n)["wilson_high"],
        "crashes_flagged_before": sum(bool(e.flagged_before_crash) for e in crashed),
        "flags": sum(len(e.flags) for e in eps), "exposure_s": sum(e.exposure_s for e in eps),
        "mean_speed_mps": float(np.mean([e.mean_speed_mps for e in eps])),
        "lane_changes_per_episode": float(np.mean([e.lane_changes for e in eps]))}}
    outcomes = {"policy": cfg.policy, "alpha": cfg.alpha, "env_id": cfg.env_id, "monitor": cfg.monitor,
                "confidence": CONFIDENCE, "crash_rate": crash, "flag_rate": _wilson(flagged, n),
                "recall": _wilson(sum(bool(e.flagged_before_crash) for e in crashed), len(crashed))}
    return {
        "kind": KIND.name,
        "name": _name(scenario_file, KIND.name),
        "verdict": _verdict_entry(judge_highway_env(result), qualification),
        "summary": summary,
        "figures": {"episodes": episodes, "outcomes": outcomes},
        "certificates": [],
        "config": {"highway_env": cfg},
        "seeds": {"episodes": [e.seed for e in eps]},
        "timings": {"episodes": [{"seed": e.seed, "env_s": e.env_s, "monitor_s": e.monitor_s,
                                  "planner_s": float(sum(e.planner_s)), "decisions": e.steps} for e in eps]},
    }


def _speed_figure(fig: Figure, report: Mapping[str, Any]) -> tuple[str, str]:
    ax = fig.add_subplot()
    for i, e in enumerate(report["figures"]["episodes"]):
        colour = palette.variant_colour(i, str(e["seed"]))
        t, v = _arr(e["t_s"]), _arr(e["speed_mps"])
        ax.plot(t, v, color=colour, lw=1.2, label=f"seed {e['seed']}" + (" (crash)" if e["crashed"] else ""))
        flags = _arr(e["flag_times_s"])
        if flags.size:
            ax.plot(flags, np.interp(flags, t, v), "v", color=colour, ms=5, mec="black", mew=0.5)
        if e["crashed"] and e["crash_time_s"] is not None:
            ax.plot([e["crash_time_s"]], [v[-1]], "X", color=palette.FCU_WITNESS, ms=11, mec="black", zorder=5)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("ego speed [m/s]")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    return ("The ego's speed in every episode",
            "Each line is one seeded episode's ego speed at every decision; triangles mark the decisions the "
            "monitor flagged (an infeasible FCU check of the intended motion) and a cross marks a crash.")


def _outcome_figure(fig: Figure, report: Mapping[str, Any]) -> tuple[str, str]:
    eps = report["figures"]["episodes"]
    out = report["figures"]["outcomes"]
    seeds = [str(e["seed"]) for e in eps]
    x = np.arange(len(eps))
    ax, bx = fig.subplots(1, 2)
    ax.bar(x, [e["exposure_s"] for e in eps], color=palette.SAFETY["hr"], edgecolor="black",
           label="high-risk exposure")
    ax.bar(x, [e["n_flags"] / max(e["steps"], 1) * e["duration_s"] for e in eps], width=0.35, color="0.3",
           label="flagged decisions x decision period")
    for i, e in enumerate(eps):
        if e["crashed"]:
            ax.annotate("crash", (i, e["exposure_s"]), ha="center", va="bottom", color=palette.FCU_WITNESS)
    ax.set_xticks(x, seeds)
    ax.set_xlabel("episode seed")
    ax.set_ylabel("time [s]")
    ax.legend(fontsize=8)
    rates = [("crash rate", out["crash_rate"]), ("flag rate", out["flag_rate"]),
             ("crashes flagged before", out["recall"])]
    for i, (_label, r) in enumerate(rates):
        p = r["count"] / r["runs"] if r["runs"] else np.nan
        bx.errorbar([i], [p], yerr=[[p - r["wilson_low"] if r["runs"] else 0.0],
                                    [r["wilson_high"] - p if r["runs"] else 0.0]],
                    fmt="o", color="black", capsize=6)
        bx.annotate(f"{r['count']}/{r['runs']}", (i, p if r["runs"] else 0.5), xytext=(8, 0),
                    textcoords="offset points", va="center")
    bx.set_xticks(range(len(rates)), [label for label, _ in rates])
    bx.set_xlim(-0.5, len(rates) - 0.5)
    bx.set_ylim(-0.05, 1.05)
    bx.set_xlabel("rate")
    bx.set_ylabel(f"proportion ({out['confidence']:.0%} Wilson interval)")
    return ("The episodes' outcomes",
            "Left: per episode, the time the ego spent in a high-risk cell and the time of the decisions the "
            "monitor flagged; right: the crash rate, the flag rate and the share of crashes flagged before, each "
            "with its Wilson score interval over these episodes.")


def highway_env_figures() -> tuple:
    """The report's figures: ``(name, maker)`` pairs, each drawn from ``report.json`` alone."""
    return (("speed", _speed_figure), ("outcomes", _outcome_figure))


def events_html(report: Mapping[str, Any]) -> str:
    """The monitor's flags, one table per episode (the report page's events)."""
    out = []
    for e in report["figures"]["episodes"]:
        rows: list[Mapping[str, Any]] = [{"time_s": f["time_s"], "witness_time_s": f["witness_time_s"], "p_collision": f["p_collision"],
                 "box_m": f["box_m"], "ego_xy_m": f["ego_xy_m"]} for f in e["flags"]]
        tail = f", crash at {e['crash_time_s']:.1f} s" if e["crashed"] else ""
        out.append(f"<details><summary>seed {_esc(e['seed'])}: {len(rows)} flags{_esc(tail)}</summary>"
                   + _table(rows, ["time_s", "witness_time_s", "p_collision", "box_m", "ego_xy_m"]) + "</details>")
    return "".join(out)
