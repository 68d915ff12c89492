"""Example 2's part of the report: its data (:func:`overtaking_report`) and its figures (:func:`overtaking_figures`).

The figures: the road and its grid of conflict probabilities with the three policies'
paths; progress, lateral offset and speed over time; the experiments against realised
traffic; the collision probability per interval (planner, always overtake, never
overtake); the planner's event timeline; the computation time per module.

The verdict (:func:`~rapq_verify.plugins.overtaking.judge_overtaking`) is *violated* when the
planner's summed collision probability (Althoff et al. 2009) exceeds the RAU's high-risk
threshold ``tau_p`` in some evaluation interval (the witness: the first such interval with
the ego's state at its start), or when one of its experiments against realised traffic
collides. Its statistical qualification counts the experiments (their seeds under
``seeds``; none without experiments, when nothing is sampled). Its certificates are those
of the plan made at each environment update of the run against the prediction alone.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping

import numpy as np
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure

from .. import palette
from ..overtaking import LANE_WIDTH_M, OvertakingResult
from ..report import (CONFIDENCE, _EVENT_STYLE, _arr, _name, _stacked, _table, _verdict_entry,
                      wilson_interval)
from .overtaking import KIND, judge_overtaking

__all__ = ["overtaking_report", "overtaking_figures", "events_html", "OVERTAKING_FIGURES"]


_POLICY_LABEL = {"always_overtake": "always overtake", "never_overtake": "never overtake"}
# the planner often drives exactly as never-overtake: drawn dashed over a wide, light line
_POLICY_STYLE = {"planner": dict(color=palette.POLICY["planner"], lw=1.8, ls="--", zorder=4),
                 "always_overtake": dict(color=palette.POLICY["always_overtake"], lw=2.0, ls="-", zorder=3),
                 "never_overtake": dict(color=palette.POLICY["never_overtake"], lw=4.5, ls="-", alpha=0.55,
                                        zorder=2)}
def overtaking_report(scenario_file: Any, result: OvertakingResult) -> dict:
    """Example 2's part of :func:`build_report`."""
    cfg = result.config
    grid, conflict = result.grid, result.conflict     # what the run's RAU saw: never recomputed here
    n_preview = max(1, round(cfg.preview_s / cfg.prediction_dt_s))
    road = {"s_range_m": list(grid.s_range_m), "d_range_m": list(grid.d_range_m), "ds_m": grid.ds_m,
            "dd_m": grid.dd_m, "lane_width_m": LANE_WIDTH_M,
            "windows": [{"t_start_s": 0.0, "t_end_s": n_preview * cfg.prediction_dt_s,
                         "label": "the RAU's preview at t = 0 s",
                         "p_conflict_max": conflict[:n_preview].max(axis=0)},
                        {"t_start_s": 0.0, "t_end_s": cfg.n_intervals * cfg.prediction_dt_s,
                         "label": "the whole run", "p_conflict_max": conflict[:cfg.n_intervals].max(axis=0)}],
            "tau_p": cfg.thresholds.tau_p, "p_negligible": cfg.thresholds.p_negligible}
    paths = {name: {"time_s": run.times_s, "s_m": run.s_m, "d_m": run.d_m, "speed_mps": run.speed_mps,
                    "progress_m": run.progress_m} for name, run in result.runs.items()}
    probability = {"interval_start_s": result.interval_start_s, "interval_end_s": result.interval_end_s,
                   "participants": list(result.participants), "tau_p": cfg.thresholds.tau_p,
                   "policies": {name: {"p_collision_sum": run.p_collision_sum, "p_collision": run.p_collision}
                                for name, run in result.runs.items()}}
    events = [{"time_s": e.time_s, "label": e.kind, "cause": e.cause, "lane": e.lane, "plan_end": e.plan_end,
               "expected_cost": e.expected_cost, "check": e.check, "rejected": e.rejected}
              for e in result.events]
    summary = {name: {"max_p_collision": run.max_p_collision, "progress_m": run.progress_m}
               for name, run in result.runs.items()}
    timings = {"modules": dict(result.timings_s),
               "policies": {name: dict(run.timings_s) for name, run in result.runs.items()}}
    experiments: list[dict[str, Any]] = [
                   {"seed": e.seed, "hypotheses": list(e.traffic.hypotheses), "collision_s": e.collision_s,
                    "collided_with": e.collided_with, "overtakes": e.overtakes, "progress_m": e.progress_m,
                    "time_s": e.times_s, "s_m": e.s_m, "d_m": e.d_m, "speed_mps": e.speed_mps}
                   for e in result.experiments]
    if experiments:
        n, k = len(experiments), sum(e["collision_s"] is not None for e in experiments)
        low, high = wilson_interval(k, n)
        qualification = {"confidence": CONFIDENCE,
                         "method": "Wilson score interval of the collision rate per experiment (the planner "
                                   "against seeded realised traffic, observed at every update); the collision "
                                   "probability per interval is computed from the Markov-chain prediction alone",
                         "variants": {"neutral" if cfg.alpha == 0 else "averse":
                                      {"runs": n, "collisions": k, "wilson_low": low, "wilson_high": high}}}
        summary["experiments"] = {"runs": n, "collisions": k, "overtakes": sum(e["overtakes"] for e in experiments),
                                  "progress_min_m": min(e["progress_m"] for e in experiments),
                                  "progress_max_m": max(e["progress_m"] for e in experiments)}
        timings["experiments"] = [dict(e.timings_s) for e in result.experiments]
    else:
        qualification = {"method": "deterministic: the probabilities are computed from the Markov-chain "
                                   "prediction, no run is sampled", "runs": 1}
    # built, loaded or rebuilt depends on this machine's cache, not on the run: with the timings
    timings["reach_matrices"] = [{"participant": name, "status": None if rec is None else rec.status,
                                  "rejected": None if rec is None else rec.rejected} for name, rec in result.matrices]
    return {
        "kind": KIND.name,
        "name": _name(scenario_file, KIND.name),
        "verdict": _verdict_entry(judge_overtaking(result), qualification),
        "summary": summary,
        "figures": {"road": road, "paths": paths, "collision_probability": probability, "events": events,
                    "experiments": experiments},
        "certificates": [{"time_s": e.time_s, "solver": e.solver, "status": e.status,
                          "residual": e.certificate.residual, "bound": e.certificate.bound,
                          "relative": e.certificate.relative, "entry_relative": e.certificate.entry_relative,
                          "n_unresolved": e.certificate.n_unresolved, "rounding": e.certificate.rounding,
                          "form": e.certificate.form,
                          "lower_bound": e.certificate.lower_bound, "plan_end": e.plan_end}
                         for e in result.events if e.certificate is not None],
        "config": {"overtaking": cfg},
        "reach_matrices": [{"participant": name, "input_digest": None if rec is None else rec.input_digest,
                            "content_digest": None if rec is None else rec.content_digest}
                           for name, rec in result.matrices],
        "seeds": {"overtaking": [e.seed for e in result.experiments]},
        "timings": timings,
    }


def _policy(name: str, report: Mapping[str, Any]) -> dict:
    """Line style and legend label of an Example 2 policy; the planner's label names its real alpha."""
    if name == "planner":
        alpha = report["config"]["resolved"]["overtaking"]["alpha"]
        label = f"planner, risk {'neutral' if alpha == 0 else 'averse'} (α = {alpha:g})"
    else:
        label = _POLICY_LABEL.get(name, name)
    return dict(_POLICY_STYLE.get(name, dict(color="0.3", lw=1.5)), label=label)


def _fig_overtaking_road(fig: Figure, report: Mapping[str, Any]) -> tuple[str, str]:
    road, paths = report["figures"]["road"], report["figures"]["paths"]
    windows = road["windows"]
    fig.set_size_inches(11, 1.8 + 3.0 * len(windows))
    axes = fig.subplots(len(windows), 1, sharex=True, squeeze=False)[:, 0]
    s0, s1 = road["s_range_m"]
    d0, d1 = road["d_range_m"]
    w = road["lane_width_m"]
    lo = max(road["p_negligible"], 1e-6)
    witness = report["verdict"].get("witness")
    for ax, window in zip(axes, windows, strict=True):
        p = np.array([_arr(row) for row in window["p_conflict_max"]])
        image = ax.imshow(np.ma.masked_less(p, lo), origin="lower", extent=(s0, s1, d0, d1), aspect="auto",
                          cmap="magma_r", norm=LogNorm(vmin=lo, vmax=1.0), interpolation="nearest")
        fig.colorbar(image, ax=ax, label="conflict probability [-]", pad=0.01)
        for d, style in ((-w / 2, "-"), (w / 2, "--"), (1.5 * w, "-")):
            ax.axhline(d, color="0.3", lw=1, ls=style)
        for name, data in paths.items():
            ax.plot(_arr(data["s_m"]), _arr(data["d_m"]), **_policy(name, report))
        if isinstance(witness, Mapping) and isinstance(witness.get("ego"), Mapping):
            e = witness["ego"]
            ax.plot([e["s_m"]], [e["d_m"]], marker="X", ms=12, color=palette.WITNESS, mec="white", ls="none",
                    zorder=6, label=f"witness: planner at t = {e['time_s']:.2f} s")
        ax.text(s1 - 2, -w / 2 + 0.15, "ego lane", ha="right", va="bottom", fontsize=9, color="0.2")
        ax.text(s1 - 2, w / 2 + 0.15, "overtaking (oncoming) lane", ha="right", va="bottom", fontsize=9,
                color="0.2")
        ax.set_title(f"largest conflict probability over t in [{window['t_start_s']:g}, {window['t_end_s']:g}] s "
                     f"({window['label']}); white: below {lo:g}, high risk from {road['tau_p']:g}", fontsize=9)
        ax.set_ylabel("lateral offset d [m] (left +)")
        ax.set_ylim(d0, d1)
        ax.legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("progress along the ego lane s [m]")
    return (f"Road and RAU grid ({road['ds_m']:g} m x {road['dd_m']:g} m cells) with the three policies' paths",
            "Each cell shows the largest predicted probability that another road user occupies it within the "
            "time window (a space-time summary, not a snapshot), with the paths of the planner and the two "
            "baselines and, for a violation, the planner's position at the witness interval.")


def _fig_overtaking_paths(fig: Figure, report: Mapping[str, Any]) -> tuple[str, str]:
    paths = report["figures"]["paths"]
    ax_s, ax_d, ax_v = fig.subplots(1, 3)
    for name, data in paths.items():
        t = _arr(data["time_s"])
        kw = _policy(name, report)
        ax_s.plot(t, _arr(data["s_m"]), **kw)
        ax_d.plot(t, _arr(data["d_m"]), **kw)
        if data.get("speed_mps") is not None:
            ax_v.plot(t, _arr(data["speed_mps"]), **kw)
    witness = report["verdict"].get("witness")
    if isinstance(witness, Mapping) and isinstance(witness.get("ego"), Mapping):
        for ax in (ax_s, ax_d, ax_v):
            ax.axvline(witness["ego"]["time_s"], color=palette.WITNESS, lw=1.2, label="witness interval start")
    ax_s.set_ylabel("progress s [m]")
    ax_d.set_ylabel("lateral offset d [m] (left +)")
    ax_v.set_ylabel("speed [m/s]")
    for ax in (ax_s, ax_d, ax_v):
        ax.set_xlabel("time t [s]")
        ax.grid(alpha=0.3)
    ax_s.legend(fontsize=8)
    return ("Progress, lateral offset and speed of the three policies over time",
            "The planner against always and never overtaking: how far along the lane each gets, when it pulls "
            "out into the oncoming lane (d > 0) and how fast it drives.")


def _fig_overtaking_experiments(fig: Figure, report: Mapping[str, Any]) -> tuple[str, str] | None:
    runs = report["figures"].get("experiments") or []
    if not runs:
        return None
    ax_s, ax_d = fig.subplots(1, 2)
    style = _policy("planner", report)
    t = _arr(runs[0]["time_s"])
    for key, ax in (("s_m", ax_s), ("d_m", ax_d)):
        values = np.array([_arr(r[key]) for r in runs])
        for row in values:
            ax.plot(t, row, color=style["color"], lw=0.6, alpha=0.35)
        lo, mid, hi = np.quantile(values, [0.1, 0.5, 0.9], axis=0)
        ax.fill_between(t, lo, hi, color=style["color"], alpha=0.2, lw=0, label="10-90 % of the experiments")
        ax.plot(t, mid, color=style["color"], lw=1.8, label=f"median, {style['label']}")
        for r in runs:
            if r["collision_s"] is not None:
                k = int(np.argmin(np.abs(t - r["collision_s"])))
                ax.plot(t[k], _arr(r[key])[k], marker="X", ms=10, color=palette.WITNESS, ls="none",
                        label=f"collision (seed {r['seed']}, {r['collided_with']})")
        ax.set_xlabel("time t [s]")
        ax.grid(alpha=0.3)
    ax_s.set_ylabel("progress s [m]")
    ax_d.set_ylabel("lateral offset d [m] (left +)")
    ax_s.legend(fontsize=8)
    n = len(runs)
    overtook = sum(bool(r["overtakes"]) for r in runs)
    return (f"The planner in {n} experiments against realised traffic: progress and lateral offset",
            f"Each thin line is one seeded experiment, in which the RAU observes the drawn traffic at every "
            f"update; the band holds the middle 80 % at each time and the thick line the median; {overtook} of "
            f"{n} overtake, and a cross marks a collision.")


def _fig_overtaking_probability(fig: Figure, report: Mapping[str, Any]) -> tuple[str, str]:
    data = report["figures"]["collision_probability"]
    ax_lin, ax_log = fig.subplots(1, 2)
    start, end = _arr(data["interval_start_s"]), _arr(data["interval_end_s"])
    edges = np.append(start, end[-1])
    floor = 1e-6
    for name, run in data["policies"].items():
        p = _arr(run["p_collision_sum"])
        ax_lin.stairs(p, edges, baseline=None, **_policy(name, report))
        ax_log.stairs(np.maximum(p, floor), edges, baseline=None, **_policy(name, report))
    witness = report["verdict"].get("witness")
    for ax in (ax_lin, ax_log):
        ax.axhline(data["tau_p"], color=palette.THRESHOLD, ls="--", lw=1, label=f"τ_p = {data['tau_p']:g}")
        if isinstance(witness, Mapping) and witness.get("interval_start_s") is not None:
            ax.axvspan(witness["interval_start_s"], witness["interval_end_s"], color=palette.WITNESS, alpha=0.2,
                       label="witness interval")
        ax.set_xlabel("time t [s]")
        ax.set_ylabel("collision probability per interval [-]")
        ax.grid(alpha=0.3)
    ax_log.set_yscale("log")
    ax_log.set_ylim(floor, 1.0)
    ax_lin.set_title("linear scale", fontsize=10)
    ax_log.set_title(f"log scale (values below {floor:g} drawn at {floor:g})", fontsize=10)
    ax_lin.legend(fontsize=8)
    return ("Collision probability per evaluation interval: planner against always and never overtake",
            "The probability, summed over " + ", ".join(map(str, data["participants"])) + ", that the ego's "
            "footprint meets another road user in each interval (Althoff et al. 2009); the property holds while "
            "the planner's line stays below τ_p.")


def _fig_overtaking_events(fig: Figure, report: Mapping[str, Any]) -> tuple[str, str]:
    events = report["figures"]["events"]
    fig.set_size_inches(11, 5.4)
    ax, ax_p = fig.subplots(2, 1, sharex=True, height_ratios=(1, 1.3))
    t = [e["time_s"] for e in events]
    ax.step(t, [e["lane"] for e in events], where="post", color="0.4", lw=1, label="target lane after update")
    for label, (marker, size, text) in _EVENT_STYLE.items():
        sel = [e for e in events if e["label"] == label]
        if sel:
            ax.plot([e["time_s"] for e in sel], [e["lane"] for e in sel], ls="none", marker=marker,
                    color=palette.EVENT[label], ms=size + 2 if label == "env" else size, label=text)
    witness = report["verdict"].get("witness")
    if isinstance(witness, Mapping) and witness.get("interval_start_s") is not None:
        for a in (ax, ax_p):
            a.axvspan(witness["interval_start_s"], witness["interval_end_s"], color=palette.WITNESS, alpha=0.2,
                      label="witness interval" if a is ax else None)
    ax.set_yticks([0, 1], ["0: ego lane", "1: overtaking lane"])
    ax.set_ylim(-0.5, 1.5)
    ax.set_ylabel("lane")
    ax.grid(axis="x", alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    checked = [(e["time_s"], e["check"]["p_conflict"]) for e in events if e.get("check")]
    rejected = [(e["time_s"], e["rejected"]["p_conflict"]) for e in events if e.get("rejected")]
    if checked:
        tc, pc = np.array(checked, dtype=float).T
        ax_p.plot(tc, pc, "o-", color=palette.EVENT["pl"], ms=4, lw=1, clip_on=False, label="checked manoeuvre taken")
    if rejected:
        tr, pr = np.array(rejected, dtype=float).T
        ax_p.plot(tr, pr, "X", color=palette.EVENT["rpl"], ms=9, clip_on=False, label="rejected manoeuvre (rpl)")
    tau = report["figures"]["collision_probability"]["tau_p"]
    ax_p.axhline(tau, color=palette.THRESHOLD, ls="--", lw=1, label=f"τ_p = {tau:g}")
    ax_p.set_xlabel("time t [s]")
    ax_p.set_ylabel("largest conflict on the manoeuvre [-]")
    ax_p.grid(alpha=0.3)
    ax_p.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    return ("Event timeline of the planner and its feasibility checks",
            "Top: the lane the planner aims for after each environment update (one decision per update); bottom: "
            "the largest conflict probability on the manoeuvre it checked, with the manoeuvres it rejected "
            "because they crossed τ_p.")


def _fig_overtaking_timings(fig: Figure, report: Mapping[str, Any]) -> tuple[str, str]:
    fig.set_size_inches(11, 2.4)
    ax = fig.add_subplot()
    m = {k: float(v) for k, v in report["timings"]["modules"].items() if isinstance(v, (int, float))}
    planner_other = m.get("planner_total", 0.0) - m.get("rau", 0.0) - m.get("plan", 0.0)
    total = m.get("total", 0.0)
    other = total - m.get("planner_total", 0.0) - m.get("baselines", 0.0) - m.get("evaluate", 0.0)
    groups = {"overtaking": {"rau": m.get("rau", 0.0), "plan": m.get("plan", 0.0), "planner_other": planner_other,
                             "baselines": m.get("baselines", 0.0), "evaluate": m.get("evaluate", 0.0),
                             "other": other, "total": total}}
    _stacked(ax, groups, ("rau", "plan", "planner_other", "baselines", "evaluate", "other"), "wall-clock time [s]")
    return ("Computation time per module",
            "The whole run split into prediction and risk assessment (RAU), planning, the rest of the planner's "
            "closed loop, the two baseline policies, the evaluation and the rest, so the segments add up to the "
            "whole run; wall-clock times are not reproducible.")


_Maker = Callable[[Figure, Mapping[str, Any]], "tuple[str, str] | None"]
OVERTAKING_FIGURES: tuple[tuple[str, _Maker], ...] = (
    ("road", _fig_overtaking_road), ("paths", _fig_overtaking_paths), ("experiments", _fig_overtaking_experiments),
    ("collision_probability", _fig_overtaking_probability), ("events", _fig_overtaking_events),
    ("timings", _fig_overtaking_timings))



def overtaking_figures() -> tuple[tuple[str, _Maker], ...]:
    """Example 2's figures: ``(name, maker)`` pairs, each drawn from ``report.json`` alone."""
    return OVERTAKING_FIGURES


def events_html(report: Mapping[str, Any]) -> str:
    """The report page's events: the planner's plans and replans (the environment updates counted)."""
    rows = [e for e in report["figures"]["events"] if e["label"] != "env"]
    return (f"<p>{len(report['figures']['events'])} environment updates; the plans and replans:</p>"
            + (_table(rows, ["time_s", "label", "lane", "cause"]) if rows else "<p>none (the lane was kept)</p>"))
