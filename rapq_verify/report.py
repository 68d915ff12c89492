"""Verification report: ``report.json`` (every figure's data, verdict, witness, configuration) and ``report.html``.

:func:`build_report` turns the results of a scenario run into a JSON-ready dict;
:func:`write_report` writes ``report.json`` and ONE self-contained ``report.html`` (the
figures as embedded PNG images) atomically; :func:`load_report` reads the JSON back and
:func:`render_html` draws the HTML from it alone, so a report can be re-rendered from its
``report.json`` (``rapq-verify report DIR``).

Determinism
-----------
Every float is rounded to :data:`SIGNIFICANT_DIGITS` significant digits (non-finite
floats become the strings ``"inf"``, ``"-inf"``, ``"nan"``), keys are sorted and the
wall-clock measurements live only under the top-level ``"timings"`` key: the same
scenario and seeds give a byte-identical ``report.json`` outside ``"timings"``.

Verdicts
--------
Example 1 (:class:`~rapq_verify.kinds.HighwayResult`): *violated* when the ego's
footprint met an actual vehicle's (exact geometry) in any run; the witness is the earliest
collision (variant, seed, time, ego and vehicle positions). The first infeasible FCU check
(:math:`\\Delta = +`, which triggers a replan) is reported with its witness whatever the
verdict.

Example 2 (:class:`~rapq_verify.overtaking.OvertakingResult`): *violated* when the planner's summed
collision probability (Althoff et al. 2009) exceeds the RAU's high-risk threshold
``tau_p`` in some evaluation interval; the witness is the first such interval with the
ego's state at its start. Example 2 is deterministic (no sampling): its seed is recorded as
``null``. Its certificates are those of the plan made at each environment update.

Figures
-------
Drawn from the report dict only (:func:`draw_figures`), with matplotlib's object-oriented
API on the Agg canvas (no pyplot state). Example 1: the road and grid with the safety
states at t = 0, planned and tracked paths with the [10 %, 90 %] band per variant, risk
averse against risk neutral, the FCU's collision probability over time, the event
timeline, the computation time per module. Example 2: the road and its grid of conflict
probabilities with the three policies' paths, progress and lateral offset over time,
collision probability per interval (planner, always overtake, never overtake), the
planner's event timeline, the computation time per module.
"""

from __future__ import annotations

import base64
import dataclasses
import html
import io
import json
import os
import platform
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import BoundaryNorm, ListedColormap, LogNorm
from matplotlib.figure import Figure
from matplotlib.patches import Patch, Rectangle

import hybrid

from ._atomic import write_texts
from ._provenance import versions
from ._json import SIGNIFICANT_DIGITS, plain as _plain, canonical_json as report_json
from .errors import ConfigError
from .highway import HighwayScenario, paper_highway
from .overtaking import LANE_WIDTH_M, OvertakingResult
from .kinds import HighwayResult, kind_of
from .safety import SafetyState
from .verdict import judge_highway, judge_overtaking

__all__ = ["SCHEMA_VERSION", "SIGNIFICANT_DIGITS", "PACKAGES", "build_report", "write_report", "load_report",
           "render_html", "draw_figures", "report_json"]

SCHEMA_VERSION = 1
PACKAGES = ("rapq-verify", "numpy", "scipy", "cvxpy", "clarabel", "control", "python-fcl", "rerun-sdk", "matplotlib")

JSON_NAME = "report.json"
HTML_NAME = "report.html"

_EGO_LENGTH_M, _EGO_WIDTH_M = hybrid.EGO_LENGTH_M, hybrid.EGO_WIDTH_M   # run_highway's defaults
_POLICY_LABEL = {"always_overtake": "always overtake", "never_overtake": "never overtake"}
# the planner often drives exactly as never-overtake: drawn dashed over a wide, light line
_POLICY_STYLE = {"planner": dict(color="tab:blue", lw=1.8, ls="--", zorder=4),
                 "always_overtake": dict(color="tab:red", lw=2.0, ls="-", zorder=3),
                 "never_overtake": dict(color="tab:green", lw=4.5, ls="-", alpha=0.55, zorder=2)}
_VARIANT_COLOUR = ("tab:blue", "tab:orange", "tab:green", "tab:purple")
_STATE_COLOUR = {"un": "#222222", "sa": "#f4f4f4", "hr": "#d62728", "lr": "#ffbf47", "tg": "#2ca02c",
                 "cp": "#1f77b4"}
_STATE_LABEL = {"un": "un: unsafe", "sa": "sa: safe", "hr": "hr: high risk", "lr": "lr: low risk",
                "tg": "tg: goal", "cp": "cp: ego"}
_EVENT_STYLE = {"env": ("|", "0.6", 6, "env: environment update"), "pl": ("^", "tab:blue", 8, "pl: plan"),
                "rpl": ("X", "tab:red", 9, "rpl: replan (FCU infeasible)")}


# --------------------------------------------------------------------------------------- JSON data

def _find(obj: Any, cls: type, depth: int = 3) -> Any:
    """The first instance of ``cls`` in ``obj`` or its dataclass fields / mapping values (``depth`` levels)."""
    if isinstance(obj, cls):
        return obj
    if depth == 0 or obj is None:
        return None
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        children = [getattr(obj, f.name) for f in dataclasses.fields(obj)]
    elif isinstance(obj, Mapping):
        children = list(obj.values())
    elif isinstance(obj, (list, tuple)):
        children = list(obj)
    else:
        return None
    for child in children:
        found = _find(child, cls, depth - 1)
        if found is not None:
            return found
    return None


def _name(scenario_file: Any, default: str) -> str:
    name = getattr(scenario_file, "name", None)
    if isinstance(scenario_file, Mapping):
        name = scenario_file.get("name")
    return name if isinstance(name, str) and name else default


def build_report(scenario_file: Any, results: object) -> dict:
    """The verification report of one scenario run, as JSON-ready, deterministic data.

    Parameters
    ----------
    scenario_file : object or None
        The loaded scenario configuration, recorded as data (dataclasses by field). With
        ``None`` the configurations carried by the results are the record (they are
        recorded in every case under ``config.resolved``).
    results : HighwayResult or OvertakingResult
        A scenario's result (:func:`rapq_verify.kinds.run_scenario`); its kind
        (:func:`rapq_verify.kinds.kind_of`) builds the kind's part of the report.

    Returns
    -------
    dict
        ``schema_version``, ``kind`` (``"highway"`` or ``"overtaking"``), ``name``,
        ``verdict`` (``status``, ``property``, ``witness``; Example 1 also
        ``first_infeasible``), ``summary``, ``figures`` (the data of every figure),
        ``certificates`` (per plan: time, solver, status, residual, bound, relative),
        ``config`` (``scenario_file`` and ``resolved``), ``seeds``, ``packages``,
        ``python`` and, apart, ``timings`` (wall-clock seconds, the only non-reproducible part).

    Raises
    ------
    ConfigError
        ``results`` is not the result of a scenario run.
    """
    report = kind_of(results).report(scenario_file, results)
    report.update(schema_version=SCHEMA_VERSION, packages=versions(PACKAGES), python=platform.python_version())
    report["config"] = {"scenario_file": _plain(scenario_file), "resolved": report["config"]}
    return json.loads(report_json(report))


# ------------------------------------------------------------------------------------- Example 1

def highway_report(scenario_file: Any, result: HighwayResult) -> dict:
    """Example 1's part of :func:`build_report`."""
    variants = dict(result.variants)
    scenario = _find(scenario_file, HighwayScenario)
    source = "scenario_file" if scenario is not None else "paper_highway()"
    scenario = paper_highway() if scenario is None else scenario
    grid = scenario.grid
    first = next(iter(variants.values())).runs[0]
    if not first.plans:
        raise ConfigError("results", f"run seed {first.seed} without a plan", "runs of run_highway (a plan at t = 0)")
    zmap = first.plans[0].safety_map          # the map the planner solved at t = 0 (the same for every seed)
    road = {
        "source": source,
        "grid": {"rows": grid.rows, "cols": grid.cols, "cell_width_m": grid.cell_width_m,
                 "cell_length_m": grid.cell_length_m, "x_min_m": grid.x_min_m, "y_min_m": grid.y_min_m},
        "safety": [[SafetyState.from_code(c).value for c in row] for row in zmap],
        "vehicles": [{"x_m": v.x_m, "y_m": v.y_m, "speed_mps": v.speed_mps, "length_m": v.length_m,
                      "width_m": v.width_m} for v in scenario.vehicles],
        "ego": {"x_m": scenario.ego_x_m, "y_m": scenario.ego_y_m, "length_m": _EGO_LENGTH_M,
                "width_m": _EGO_WIDTH_M},
        "lane_centres_m": [grid.centre_m(r, 0)[1] for r in scenario.goal_rows],
        "plans": {name: _waypoints(runs.runs[0].plans[0])
                  for name, runs in variants.items() if runs.runs[0].plans},
    }
    paths, probability, events, timings, certificates, summary = {}, {}, {}, {}, [], {}
    controllers: list[dict] = []
    for name, runs in variants.items():
        alpha = runs.runs[0].settings.alpha
        x = np.vstack([r.x_m for r in runs.runs])
        paths[name] = {
            "alpha": alpha, "time_s": runs.time_s, "x_mean_m": x.mean(axis=0), "y_mean_m": runs.y_mean_m,
            "y_q10_m": runs.y_q10_m, "y_q90_m": runs.y_q90_m, "lateral_spread_m": runs.lateral_spread_m,
            "runs": [{"seed": r.seed, "x_m": r.x_m, "y_m": r.y_m, "plan_deviation_m": r.plan_deviation_m,
                      "plans": [{"time_s": p.time_s, "end": p.end, "waypoints_m": _waypoints(p)}
                                for p in r.plans]} for r in runs.runs],
            "traffic": {"seed": runs.runs[0].seed, "x_m": runs.runs[0].traffic_x_m.T,
                        "y_m": runs.runs[0].traffic_y_m.T},
        }
        probability[name] = {
            "p_threshold": runs.runs[0].settings.p_threshold,
            "runs": [{"seed": r.seed, "time_s": [f.time_s for f in r.fcu],
                      "p_nominal": [f.nominal.p_violation for f in r.fcu],
                      "p_tube": [f.tube.p_violation if f.tube is not None else None for f in r.fcu],
                      "feasible": [f.feasible for f in r.fcu],
                      "first_collision_s": r.first_collision_s} for r in runs.runs],
        }
        events[name] = [{"seed": r.seed, "events": [{"time_s": t, "label": label, "cause": cause}
                                                     for t, label, cause in r.events]} for r in runs.runs]
        timings[name] = [{"seed": r.seed, **r.timings_s,
                          "plan_solve_s": [p.solve_s for p in r.plans],
                          "fcu_check_s": [f.check_s for f in r.fcu]} for r in runs.runs]
        for r in runs.runs:
            for p in r.plans:
                res, cert = p.result, p.result.certificate
                certificates.append({"variant": name, "seed": r.seed, "time_s": p.time_s, "solver": res.solver,
                                     "status": res.status, "residual": cert.residual, "bound": cert.bound,
                                     "relative": cert.relative, "form": cert.form,
                                     "lower_bound": cert.lower_bound, "iterations": res.iterations,
                                     "alpha": res.alpha, "gamma": res.gamma, "variant_operator": res.variant,
                                     "model": res.model, "plan_end": p.end,
                                     "fallback_reason": res.fallback_reason})
        deviation = np.concatenate([r.plan_deviation_m for r in runs.runs])
        summary[name] = {"alpha": alpha, "runs": len(runs.runs), "collisions": runs.collisions,
                         "min_clearance_m": min(r.min_clearance_m for r in runs.runs),
                         "lateral_spread_m": runs.lateral_spread_m,
                         "replans": sum(int(r.replan_times_s().size) for r in runs.runs),
                         "plans": sum(len(r.plans) for r in runs.runs),
                         "plans_infeasible_when_made": sum(not f.feasible for r in runs.runs for f in r.fcu
                                                           if f.time_s == f.plan_created_s),
                         "plans_clear_of_high_risk": sum(p.shielded for r in runs.runs for p in r.plans),
                         "plan_deviation_median_m": float(np.median(deviation)) if deviation.size else None,
                         "plan_deviation_max_m": float(deviation.max()) if deviation.size else None}
        for r in runs.runs:
            for p in r.plans:
                row = _controller_row(name, p.controller)
                match = next((c for c in controllers if c["key"] == row["key"]), None)
                if match is None:
                    controllers.append(row)
                else:
                    match["plans"] += 1
    timings_all = {"per_run": timings,
                   "mean_per_run": {name: {key: float(np.mean([r.timings_s[key] for r in runs.runs]))
                                           for key in runs.runs[0].timings_s} for name, runs in variants.items()}}
    return {
        "kind": "highway",
        "name": _name(scenario_file, "highway"),
        "verdict": judge_highway(result).report_entry(),
        "summary": summary,
        "figures": {"road": road, "paths": paths, "collision_probability": probability, "events": events},
        "certificates": certificates,
        "controllers": [{k: v for k, v in c.items() if k != "key"} for c in controllers],
        "config": {"settings": {name: runs.runs[0].settings for name, runs in variants.items()},
                   "road_scenario": scenario, "road_scenario_source": source},
        "seeds": {name: [r.seed for r in runs.runs] for name, runs in variants.items()},
        "timings": timings_all,
    }


def _controller_row(variant: str, controller: Any) -> dict:
    """One row of the report's controller table: what the local MDP's actions did, and the evidence."""
    ev = controller.evidence
    row = {"variant": variant, "source": controller.source, "lane_change_columns": controller.turn_columns,
           "p_straight_success": controller.p_straight_success, "p_turn_success": controller.p_turn_success,
           "p_turn_short": controller.p_turn_short, "plans": 1}
    if ev is not None:
        row.update(speed_mps=ev.spec.speed_mps, runs_per_action=ev.spec.n_runs,
                   yaw_accel_noise=ev.spec.yaw_accel_noise,
                   p_straight_interval=list(ev.success_interval("straight")),
                   p_turn_interval=list(ev.success_interval("lane_change")),
                   max_deviation_m=max(ev.straight.max_deviation_m, ev.lane_change.max_deviation_m))
    row["key"] = json.dumps({k: v for k, v in row.items() if k != "plans"}, sort_keys=True)
    return row


def _waypoints(plan: Any) -> list[list[float]]:
    """The plan's centre line at every column (the reference the vehicle tracked), in road coordinates."""
    return np.asarray(plan.waypoints_m, dtype=float).tolist()


# ------------------------------------------------------------------------------------- Example 2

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
    return {
        "kind": "overtaking",
        "name": _name(scenario_file, "overtaking"),
        "verdict": judge_overtaking(result).report_entry(),
        "summary": summary,
        "figures": {"road": road, "paths": paths, "collision_probability": probability, "events": events},
        "certificates": [{"time_s": e.time_s, "solver": e.solver, "status": e.status,
                          "residual": e.certificate.residual, "bound": e.certificate.bound,
                          "relative": e.certificate.relative, "form": e.certificate.form,
                          "lower_bound": e.certificate.lower_bound, "plan_end": e.plan_end}
                         for e in result.events if e.certificate is not None],
        "config": {"overtaking": cfg},
        "seeds": {"overtaking": None},
        "timings": timings,
    }


# ----------------------------------------------------------------------------------------- output

def load_report(out_dir: str | os.PathLike) -> dict:
    """Read ``out_dir/report.json`` written by :func:`write_report`.

    Raises
    ------
    ConfigError
        The file is missing, is not JSON, or has another schema version.
    """
    path = Path(out_dir) / JSON_NAME
    try:
        report = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(str(path), "missing", "a report.json written by rapq-verify run") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ConfigError(str(path), type(exc).__name__, f"a readable JSON report ({exc})") from None
    if isinstance(report, dict) and report.get("kind") == "campaign":
        raise ConfigError(f"{path}: kind", "campaign", "a run's report (a campaign's is re-drawn by "
                                                       "rapq_verify.campaign.rerender)")
    if not isinstance(report, dict) or report.get("schema_version") != SCHEMA_VERSION:
        found = report.get("schema_version") if isinstance(report, dict) else type(report).__name__
        raise ConfigError(f"{path}: schema_version", found, f"schema version {SCHEMA_VERSION}")
    return report


def write_report(out_dir: str | os.PathLike, report: Mapping[str, Any]) -> None:
    """Write ``report.json`` and the self-contained ``report.html`` into ``out_dir`` (created if needed).

    ``report.json`` is :func:`report_json` of ``report``; ``report.html`` is
    :func:`render_html` of that JSON read back, so it shows exactly what the JSON holds.

    Both texts are produced in memory, written to temporary files in ``out_dir`` and then
    renamed with :func:`os.replace`. On any exception (including ``KeyboardInterrupt``)
    the temporary files are removed, and a file already renamed by this call is removed
    too: no partial report remains.
    """
    texts = {JSON_NAME: report_json(report)}
    texts[HTML_NAME] = render_html(json.loads(texts[JSON_NAME]))
    write_texts(out_dir, texts)


def _png(fig: Figure) -> str:
    buf = io.BytesIO()
    FigureCanvasAgg(fig)
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _esc(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return "(" + ", ".join(_fmt(v) for v in value) + ")"
    return str(value)


def _table(rows: list[Mapping[str, Any]], columns: list[str]) -> str:
    head = "".join(f"<th>{_esc(c)}</th>" for c in columns)
    body = "".join("<tr>" + "".join(f"<td>{_esc(_fmt(r.get(c, '')))}</td>" for c in columns) + "</tr>"
                   for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _kv(data: Mapping[str, Any]) -> str:
    rows = "".join(f"<tr><th>{_esc(k)}</th><td>{_esc(_fmt(v))}</td></tr>" for k, v in data.items()
                   if not isinstance(v, (dict, list))
                   or isinstance(v, list) and len(v) <= 4 and not any(isinstance(x, (dict, list)) for x in v))
    return f"<table class='kv'>{rows}</table>"


_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;max-width:1180px;margin:2em auto;padding:0 1em;
color:#222;line-height:1.4}
h1{margin-bottom:.2em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
.verdict{padding:.8em 1.2em;border-radius:6px;font-size:1.2em;margin:1em 0}
.verified{background:#e3f4e1;border:2px solid #2ca02c}.violated,.failed{background:#fbe3e3;border:2px solid #d62728}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em}th,td{border:1px solid #ccc;padding:.2em .6em;
text-align:left;vertical-align:top}thead th{background:#f0f0f0}table.kv th{background:#f7f7f7}
figure{margin:1.2em 0}figure img{max-width:100%;border:1px solid #ddd}figcaption{font-size:.9em;color:#555}
pre{background:#f7f7f7;padding:.8em;overflow-x:auto;font-size:.8em}details{margin:.6em 0}
"""


def render_html(report: Mapping[str, Any]) -> str:
    """The self-contained HTML report drawn from the report dict alone.

    Parameters
    ----------
    report : dict
        As returned by :func:`build_report` or :func:`load_report`.

    Returns
    -------
    str
        One HTML document: the verdict and its witness at the top, the summary, every
        figure of :func:`draw_figures` as an embedded PNG image (``data:`` URI) with its
        title and axes in the caption, the certificates table, the events, the timings,
        seeds, package versions and the resolved configuration. No external resource.
    """
    kind, verdict = report["kind"], report["verdict"]
    status = verdict["status"]
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
             f"<title>rapq-verify report: {_esc(report['name'])}</title><style>{_CSS}</style></head><body>",
             f"<h1>Verification report: {_esc(report['name'])}</h1>",
             f"<p>Scenario kind <b>{_esc(kind)}</b> &middot; rapq-verify "
             f"{_esc(report['packages'].get('rapq-verify'))} &middot; schema {_esc(report['schema_version'])}</p>",
             f"<div class='verdict {_esc(status)}'>Verdict: <b>{_esc(status.upper())}</b> &mdash; "
             f"property: {_esc(verdict['property'])}</div>"]
    witness = verdict.get("witness")
    if witness is not None:
        parts.append("<h2>Witness of the violation</h2>" + _kv(witness))
        for key in ("ego", "p_collision"):
            if isinstance(witness.get(key), dict):
                parts.append(f"<p>{_esc(key)}:</p>" + _kv(witness[key]))
        if witness.get("vehicles"):
            parts.append("<p>vehicles at that time:</p>" + _table(witness["vehicles"], ["index", "x_m", "y_m"]))
    first = verdict.get("first_infeasible")
    if first is not None:
        parts.append("<h2>First infeasible FCU check (&Delta; = +, replan)</h2>" + _kv(first))
        if first.get("witness"):
            parts.append("<p>witness:</p>" + _kv(first["witness"]))
    parts.append("<h2>Summary</h2>")
    summary = report["summary"]
    columns = sorted({c for row in summary.values() for c in row})
    parts.append(_table([{"": name, **row} for name, row in summary.items()], [""] + columns))
    parts.append("<h2>Figures</h2>")
    for key, title, fig, alt in draw_figures(report):
        parts.append(f"<figure id='fig-{_esc(key)}'><img alt='{_esc(alt)}' src='data:image/png;base64,{_png(fig)}'>"
                     f"<figcaption><b>{_esc(title)}</b> &mdash; {_esc(alt)}</figcaption></figure>")
    if report.get("controllers"):
        parts.append("<h2>Low-level controller in the local MDP</h2><p>What a left or right action is: a "
                     "lane change over the given number of columns, derived from the tracked, saturated vehicle; "
                     "success probabilities measured by closed-loop runs (estimates with their 95 % Wilson "
                     "intervals) or set as constants. One row per distinct model, with the number of plans "
                     "that used it.</p>")
        columns = [c for c in ("variant", "source", "lane_change_columns", "speed_mps", "p_straight_success",
                               "p_straight_interval", "p_turn_success", "p_turn_interval", "p_turn_short",
                               "runs_per_action", "yaw_accel_noise", "max_deviation_m", "plans")
                   if any(row.get(c) is not None for row in report["controllers"])]
        parts.append(_table(report["controllers"], columns))
    parts.append("<h2>Planner certificates</h2>")
    certs = report["certificates"]
    if certs:
        parts.append("<p>Per plan: the solver, its status and the a-posteriori Bellman-residual certificate "
                     "(residual ||TQ - Q||, bound on ||Q - Q*||, bound relative to ||Q||).</p>")
        columns = [c for c in ("variant", "seed", "time_s", "solver", "status", "residual", "bound", "relative",
                               "form", "lower_bound", "iterations", "model", "plan_end", "fallback_reason")
                   if any(row.get(c) is not None for row in certs)]
        parts.append(_table(certs, columns))
    else:
        parts.append("<p>No plan was made in these results.</p>")
    parts.append("<h2>Events</h2>")
    parts.append(_events_html(report))
    parts.append("<h2>Computation time</h2><p>Wall-clock seconds; not reproducible, kept apart from the "
                 "rest of report.json under &quot;timings&quot;.</p>")
    parts.append(f"<details><summary>timings</summary><pre>{_esc(json.dumps(_timings_brief(report), indent=1))}"
                 "</pre></details>")
    parts.append("<h2>Configuration, seeds, versions</h2>")
    parts.append("<p>Seeds: " + _esc(json.dumps(report["seeds"], sort_keys=True)) + "</p>")
    parts.append(_kv({**report["packages"], "python": report["python"]}))
    parts.append("<details><summary>fully resolved configuration</summary><pre>"
                 f"{_esc(json.dumps(report['config'], sort_keys=True, indent=1))}</pre></details>")
    parts.append("</body></html>\n")
    return "".join(parts)


def _timings_brief(report: Mapping[str, Any]) -> Any:
    t = report.get("timings", {})
    return t.get("mean_per_run", t) if report["kind"] == "highway" else t


def _events_html(report: Mapping[str, Any]) -> str:
    if report["kind"] == "overtaking":
        rows = [e for e in report["figures"]["events"] if e["label"] != "env"]
        text = (f"<p>{len(report['figures']['events'])} environment updates; the plans and replans:</p>"
                + (_table(rows, ["time_s", "label", "lane", "cause"]) if rows else "<p>none (the lane was kept)</p>"))
        return text
    out = []
    for name, runs in report["figures"]["events"].items():
        rows = [{"seed": r["seed"], **e} for r in runs for e in r["events"] if e["label"] != "env"]
        out.append(f"<details><summary>{_esc(name)}: {len(rows)} plans and replans</summary>"
                   + _table(rows, ["seed", "time_s", "label", "cause"]) + "</details>")
    return "".join(out)


# ---------------------------------------------------------------------------------------- figures

def draw_figures(report: Mapping[str, Any]) -> list[tuple[str, str, Figure, str]]:
    """Every figure of the report, drawn from its dict on matplotlib's Agg canvas (no pyplot state).

    Returns
    -------
    list of (key, title, Figure, axes)
        ``axes`` names the axis labels (with units) of every panel, ``"axes: x / y; ..."``.
    """
    makers = _HIGHWAY_FIGURES if report["kind"] == "highway" else _OVERTAKING_FIGURES
    out = []
    for key, maker in makers:
        fig = Figure(figsize=(11, 4.2), layout="constrained")
        title = maker(fig, report)
        fig.suptitle(title, fontsize=13)
        axes = "; ".join(f"{ax.get_xlabel()} / {ax.get_ylabel()}" for ax in fig.axes
                         if ax.get_xlabel() and ax.get_ylabel())
        out.append((key, title, fig, f"axes: {axes}"))
    return out


def _arr(values: Any) -> np.ndarray:
    return np.array([np.nan if v is None or isinstance(v, str) else v for v in values], dtype=float)


def _policy(name: str, report: Mapping[str, Any]) -> dict:
    """Line style and legend label of an Example 2 policy; the planner's label names its real alpha."""
    if name == "planner":
        alpha = report["config"]["resolved"]["overtaking"]["alpha"]
        label = f"planner, risk {'neutral' if alpha == 0 else 'averse'} (α = {alpha:g})"
    else:
        label = _POLICY_LABEL.get(name, name)
    return dict(_POLICY_STYLE.get(name, dict(color="0.3", lw=1.5)), label=label)


def _variant_label(name: str, alpha: float) -> str:
    return f"{name} (α = {alpha:g})"


def _draw_road(ax: Any, road: Mapping[str, Any], alpha_cells: float = 1.0) -> None:
    g = road["grid"]
    codes = {s.value: i for i, s in enumerate(SafetyState)}
    z = np.array([[codes[s] for s in row] for row in road["safety"]])
    cmap = ListedColormap([_STATE_COLOUR[s.value] for s in SafetyState])
    norm = BoundaryNorm(np.arange(len(codes) + 1) - 0.5, len(codes))
    x0, y0 = g["x_min_m"], g["y_min_m"]
    x1, y1 = x0 + g["cols"] * g["cell_length_m"], y0 + g["rows"] * g["cell_width_m"]
    ax.imshow(z, origin="lower", extent=(x0, x1, y0, y1), cmap=cmap, norm=norm, aspect="auto",
              interpolation="nearest", alpha=alpha_cells)
    for c in range(g["cols"] + 1):
        ax.axvline(x0 + c * g["cell_length_m"], color="0.75", lw=0.3)
    for r in range(g["rows"] + 1):
        ax.axhline(y0 + r * g["cell_width_m"], color="0.75", lw=0.3)
    for v in road["vehicles"]:
        ax.add_patch(Rectangle((v["x_m"] - v["length_m"] / 2, v["y_m"] - v["width_m"] / 2), v["length_m"],
                               v["width_m"], fill=False, ec="black", lw=1.5))
    e = road["ego"]
    ax.add_patch(Rectangle((e["x_m"] - e["length_m"] / 2, e["y_m"] - e["width_m"] / 2), e["length_m"], e["width_m"],
                           fc="tab:blue", ec="navy", lw=1.2, alpha=0.8))
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)


def _fig_highway_road(fig: Figure, report: Mapping[str, Any]) -> str:
    road = report["figures"]["road"]
    ax = fig.add_subplot()
    _draw_road(ax, road)
    for i, (name, points) in enumerate(road["plans"].items()):
        p = np.array(points, dtype=float)
        alpha = report["figures"]["paths"][name]["alpha"]
        ax.plot(p[:, 0], p[:, 1], "o-", color=_VARIANT_COLOUR[i % 4], lw=1.5, ms=3,
                label=f"plan at t = 0 s, {_variant_label(name, alpha)}")
    handles, _ = ax.get_legend_handles_labels()
    handles += [Patch(fc=_STATE_COLOUR[s.value], ec="0.5", label=_STATE_LABEL[s.value]) for s in SafetyState]
    handles += [Patch(fill=False, ec="black", label="vehicle at t = 0 s")]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.set_xlabel("longitudinal position x [m]")
    ax.set_ylabel("lateral position y [m]")
    g = road["grid"]
    return (f"Road and {g['rows']} x {g['cols']} grid with the safety states of the local MDP the planner "
            f"solved at t = 0 s ({road['source']})")


def _fig_highway_paths(fig: Figure, report: Mapping[str, Any]) -> str:
    paths, road = report["figures"]["paths"], report["figures"]["road"]
    axes = fig.subplots(len(paths), 1, sharex=True, squeeze=False)[:, 0]
    fig.set_size_inches(11, 2.6 + 2.4 * len(paths))
    x_max = max(float(np.nanmax(_arr(run["x_m"]))) for data in paths.values() for run in data["runs"])
    for i, (ax, (name, data)) in enumerate(zip(axes, paths.items())):
        colour = _VARIANT_COLOUR[i % 4]
        g = road["grid"]
        ax.axhspan(g["y_min_m"], g["y_min_m"] + g["rows"] * g["cell_width_m"], color="0.95", zorder=0)
        for y in road["lane_centres_m"]:
            ax.axhline(y, color="0.6", lw=0.8, ls=":")
        for v in road["vehicles"]:
            ax.add_patch(Rectangle((v["x_m"] - v["length_m"] / 2, v["y_m"] - v["width_m"] / 2), v["length_m"],
                                   v["width_m"], fill=False, ec="black", lw=1.2))
        traffic = data["traffic"]
        for j, (tx, ty) in enumerate(zip(traffic["x_m"], traffic["y_m"])):
            ax.plot(_arr(tx), _arr(ty), color="0.3", lw=4, alpha=0.35, solid_capstyle="butt",
                        label=f"other vehicles, t = 0 s (box) and track (seed {traffic['seed']})" if j == 0 else None)
        for j, run in enumerate(data["runs"]):
            ax.plot(_arr(run["x_m"]), _arr(run["y_m"]), color=colour, lw=0.6, alpha=0.5,
                    label="tracked path, each run" if j == 0 else None)
        first = data["runs"][0]
        for k, plan in enumerate(first["plans"]):
            p = np.array(plan["waypoints_m"], dtype=float)
            if p.size:
                ax.plot(p[:, 0], p[:, 1], ls="--", marker=".", ms=4, lw=0.8, color="0.2", alpha=0.8,
                        label=f"planned waypoints, every plan of seed {first['seed']}" if k == 0 else None)
        x = _arr(data["x_mean_m"])
        ax.fill_between(x, _arr(data["y_q10_m"]), _arr(data["y_q90_m"]), color=colour, alpha=0.3,
                        label="[10 %, 90 %] band")
        ax.plot(x, _arr(data["y_mean_m"]), color=colour, lw=2, label="mean tracked path")
        ax.set_title(f"{_variant_label(name, data['alpha'])}: {len(data['runs'])} runs, "
                     f"mean band width {data['lateral_spread_m']:.2f} m", fontsize=10)
        ax.set_ylabel("lateral position y [m]")
        ax.set_xlim(float(np.nanmin(x)) - 5, x_max + 5)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    axes[-1].set_xlabel("longitudinal position x [m]")
    return "Planned and tracked paths with the [10 %, 90 %] quantile band"


def _fig_highway_compare(fig: Figure, report: Mapping[str, Any]) -> str:
    paths = report["figures"]["paths"]
    ax = fig.add_subplot()
    for i, (name, data) in enumerate(paths.items()):
        colour = _VARIANT_COLOUR[i % 4]
        t = _arr(data["time_s"])
        ax.fill_between(t, _arr(data["y_q10_m"]), _arr(data["y_q90_m"]), color=colour, alpha=0.25)
        ax.plot(t, _arr(data["y_mean_m"]), color=colour, lw=2,
                label=f"{_variant_label(name, data['alpha'])}: mean, band width {data['lateral_spread_m']:.2f} m")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("lateral position y [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=9)
    return "Risk averse against risk neutral: lateral position, mean and [10 %, 90 %] band over the runs"


def _fig_highway_tracking(fig: Figure, report: Mapping[str, Any]) -> str:
    paths = report["figures"]["paths"]
    ax = fig.subplots()
    for i, (name, data) in enumerate(paths.items()):
        colour = _VARIANT_COLOUR[i % 4]
        t = _arr(data["time_s"])
        dev = np.vstack([_arr(run["plan_deviation_m"]) for run in data["runs"]])
        q50, q90 = np.quantile(dev, [0.5, 0.9], axis=0)
        median = float(np.median(dev))
        ax.fill_between(t, 0.0, q90, color=colour, alpha=0.2)
        ax.plot(t, q50, color=colour, lw=1.5,
                label=f"{_variant_label(name, data['alpha'])}: median over runs (band: 90 %); overall median "
                      f"{median:.3f} m")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("|Y - Y_p| of the tracked car [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    return "Distance of the tracked car from the reference it follows: the plan the FCU checks, or the safety manoeuvre"


def _fig_highway_probability(fig: Figure, report: Mapping[str, Any]) -> str:
    prob = report["figures"]["collision_probability"]
    axes = fig.subplots(1, len(prob), sharey=True, squeeze=False)[0]
    for i, (ax, (name, data)) in enumerate(zip(axes, prob.items())):
        colour = _VARIANT_COLOUR[i % 4]
        for j, run in enumerate(data["runs"]):
            t = _arr(run["time_s"])
            p = np.fmax(_arr(run["p_nominal"]), _arr(run["p_tube"]))
            ax.plot(t, p, "o", color=colour, ms=3.5, alpha=0.6, label="FCU check, each run" if j == 0 else None)
            bad = ~np.array(run["feasible"], dtype=bool)
            ax.plot(t[bad], p[bad], "x", color="tab:red", ms=7, label="infeasible (Δ = +)" if j == 0 else None)
            if run["first_collision_s"] is not None:
                ax.axvline(run["first_collision_s"], color="black", lw=1.5,
                           label="collision" if j == 0 else None)
        ax.axhline(data["p_threshold"], color="tab:red", ls="--", lw=1, label=f"threshold {data['p_threshold']:g}")
        alpha = report["figures"]["paths"][name]["alpha"]
        ax.set_title(_variant_label(name, alpha), fontsize=10)
        ax.set_xlabel("time t [s]")
        ax.set_ylabel("collision probability with R_h [-]")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    return "Collision probability over time: largest overlap probability of the tracked plan with R_h (FCU)"


def _timeline(ax: Any, rows: list[tuple[str, list[Mapping[str, Any]]]]) -> None:
    for label, (marker, colour, size, text) in _EVENT_STYLE.items():
        first = True
        for y, (_, events) in enumerate(rows):
            t = [e["time_s"] for e in events if e["label"] == label]
            if t:
                ax.plot(t, [y] * len(t), ls="none", marker=marker, color=colour, ms=size,
                        label=text if first else None)
                first = False
    ax.set_yticks(range(len(rows)), [name for name, _ in rows], fontsize=8)
    ax.set_ylim(-0.7, len(rows) - 0.3)
    ax.invert_yaxis()
    ax.grid(axis="x", alpha=0.3)
    ax.set_xlabel("time t [s]")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)


def _fig_highway_events(fig: Figure, report: Mapping[str, Any]) -> str:
    rows = [(f"{name}, seed {r['seed']}", r["events"]) for name, runs in report["figures"]["events"].items()
            for r in runs]
    fig.set_size_inches(11, 1.6 + 0.28 * len(rows))
    ax = fig.add_subplot()
    _timeline(ax, rows)
    ax.set_ylabel("run (variant, seed)")
    return "Event timeline of the hybrid automaton (env, pl, rpl)"


def _bars(ax: Any, groups: Mapping[str, Mapping[str, float]], xlabel: str) -> None:
    modules = sorted({m for g in groups.values() for m in g}, key=lambda m: (m == "total", m))
    height = 0.8 / max(len(groups), 1)
    for i, (name, values) in enumerate(groups.items()):
        y = np.arange(len(modules)) + (i - (len(groups) - 1) / 2) * height
        v = [float(values.get(m, 0.0)) for m in modules]
        bars = ax.barh(y, v, height=height, color=_VARIANT_COLOUR[i % 4], label=name)
        ax.bar_label(bars, labels=[f"{x * 1e3:.1f} ms" for x in v], fontsize=8, padding=2)
    ax.set_yticks(range(len(modules)), modules)
    ax.invert_yaxis()
    ax.set_xlabel(xlabel)
    ax.set_ylabel("module")
    ax.margins(x=0.15)
    ax.grid(axis="x", alpha=0.3)
    if len(groups) > 1:
        ax.legend(fontsize=9)


def _fig_highway_timings(fig: Figure, report: Mapping[str, Any]) -> str:
    ax = fig.add_subplot()
    _bars(ax, report["timings"]["mean_per_run"], "wall-clock time per run, mean over the runs [s]")
    return "Computation time per module (RAU, planner, FCU, whole run)"


def _fig_overtaking_road(fig: Figure, report: Mapping[str, Any]) -> str:
    road, paths = report["figures"]["road"], report["figures"]["paths"]
    windows = road["windows"]
    fig.set_size_inches(11, 1.6 + 2.9 * len(windows))
    axes = fig.subplots(len(windows), 1, sharex=True, squeeze=False)[:, 0]
    s0, s1 = road["s_range_m"]
    d0, d1 = road["d_range_m"]
    w = road["lane_width_m"]
    lo = max(road["p_negligible"], 1e-6)
    for ax, window in zip(axes, windows):
        p = np.array([_arr(row) for row in window["p_conflict_max"]])
        image = ax.imshow(np.ma.masked_less(p, lo), origin="lower", extent=(s0, s1, d0, d1), aspect="auto",
                          cmap="magma_r", norm=LogNorm(vmin=lo, vmax=1.0), interpolation="nearest")
        fig.colorbar(image, ax=ax, label="conflict probability [-]", pad=0.01)
        for d, style in ((-w / 2, "-"), (w / 2, "--"), (1.5 * w, "-")):
            ax.axhline(d, color="0.3", lw=1, ls=style)
        for name, data in paths.items():
            ax.plot(_arr(data["s_m"]), _arr(data["d_m"]), **_policy(name, report))
        ax.text(s1 - 2, -w / 2 + 0.15, "ego lane", ha="right", va="bottom", fontsize=9, color="0.2")
        ax.text(s1 - 2, w / 2 + 0.15, "overtaking (oncoming) lane", ha="right", va="bottom", fontsize=9,
                color="0.2")
        ax.set_title(f"largest conflict probability over t in [{window['t_start_s']:g}, {window['t_end_s']:g}] s "
                     f"({window['label']}); white: below {lo:g}, high risk from {road['tau_p']:g}", fontsize=9)
        ax.set_ylabel("lateral offset d [m] (left +)")
        ax.set_ylim(d0, d1)
        ax.legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("progress along the ego lane s [m]")
    return (f"Road and RAU grid ({road['ds_m']:g} m x {road['dd_m']:g} m cells) with the risk cells "
            "and the three policies' paths")


def _fig_overtaking_paths(fig: Figure, report: Mapping[str, Any]) -> str:
    paths = report["figures"]["paths"]
    ax_s, ax_d = fig.subplots(1, 2)
    for name, data in paths.items():
        t = _arr(data["time_s"])
        kw = _policy(name, report)
        ax_s.plot(t, _arr(data["s_m"]), **kw)
        ax_d.plot(t, _arr(data["d_m"]), **kw)
    ax_s.set_ylabel("progress s [m]")
    ax_d.set_ylabel("lateral offset d [m] (left +)")
    for ax in (ax_s, ax_d):
        ax.set_xlabel("time t [s]")
        ax.grid(alpha=0.3)
    ax_s.legend(fontsize=9)
    return "Paths of the three policies: progress and lateral offset over time"


def _fig_overtaking_probability(fig: Figure, report: Mapping[str, Any]) -> str:
    data = report["figures"]["collision_probability"]
    ax_lin, ax_log = fig.subplots(1, 2)
    start, end = _arr(data["interval_start_s"]), _arr(data["interval_end_s"])
    edges = np.append(start, end[-1])
    floor = 1e-6
    for name, run in data["policies"].items():
        p = _arr(run["p_collision_sum"])
        ax_lin.stairs(p, edges, baseline=None, **_policy(name, report))
        ax_log.stairs(np.maximum(p, floor), edges, baseline=None, **_policy(name, report))
    for ax in (ax_lin, ax_log):
        ax.axhline(data["tau_p"], color="0.2", ls="--", lw=1, label=f"τ_p = {data['tau_p']:g}")
        ax.set_xlabel("time t [s]")
        ax.set_ylabel("collision probability per interval [-]")
        ax.grid(alpha=0.3)
    ax_log.set_yscale("log")
    ax_log.set_ylim(floor, 1.0)
    ax_lin.set_title("linear scale", fontsize=10)
    ax_log.set_title(f"log scale (values below {floor:g} drawn at {floor:g})", fontsize=10)
    ax_lin.legend(fontsize=9)
    return ("Collision probability over time (summed over " + ", ".join(data["participants"])
            + "): planner against always and never overtake")


def _fig_overtaking_events(fig: Figure, report: Mapping[str, Any]) -> str:
    events = report["figures"]["events"]
    fig.set_size_inches(11, 5.4)
    ax, ax_p = fig.subplots(2, 1, sharex=True, height_ratios=(1, 1.3))
    t = [e["time_s"] for e in events]
    ax.step(t, [e["lane"] for e in events], where="post", color="0.4", lw=1, label="target lane after update")
    for label, (marker, colour, size, text) in _EVENT_STYLE.items():
        sel = [e for e in events if e["label"] == label]
        if sel:
            ax.plot([e["time_s"] for e in sel], [e["lane"] for e in sel], ls="none", marker=marker, color=colour,
                    ms=size + 2 if label == "env" else size, label=text)
    ax.set_yticks([0, 1], ["0: ego lane", "1: overtaking lane"])
    ax.set_ylim(-0.5, 1.5)
    ax.set_ylabel("lane")
    ax.grid(axis="x", alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    checked = [(e["time_s"], e["check"]["p_conflict"]) for e in events if e.get("check")]
    rejected = [(e["time_s"], e["rejected"]["p_conflict"]) for e in events if e.get("rejected")]
    if checked:
        tc, pc = np.array(checked, dtype=float).T
        ax_p.plot(tc, pc, "o-", color="tab:blue", ms=4, lw=1, label="checked manoeuvre taken")
    if rejected:
        tr, pr = np.array(rejected, dtype=float).T
        ax_p.plot(tr, pr, "X", color="tab:red", ms=9, label="rejected manoeuvre (rpl)")
    tau = report["figures"]["collision_probability"]["tau_p"]
    ax_p.axhline(tau, color="0.2", ls="--", lw=1, label=f"τ_p = {tau:g}")
    ax_p.set_xlabel("time t [s]")
    ax_p.set_ylabel("largest conflict on the manoeuvre [-]")
    ax_p.grid(alpha=0.3)
    ax_p.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    return "Event timeline of the planner (one decision per environment update) and its feasibility checks"


def _fig_overtaking_timings(fig: Figure, report: Mapping[str, Any]) -> str:
    ax = fig.add_subplot()
    _bars(ax, {"overtaking": report["timings"]["modules"]}, "wall-clock time [s]")
    return "Computation time per module (RAU, planner, baselines, evaluation, whole run)"


_Maker = Callable[[Figure, Mapping[str, Any]], str]
_HIGHWAY_FIGURES: tuple[tuple[str, _Maker], ...] = (
    ("road", _fig_highway_road), ("paths", _fig_highway_paths), ("averse_vs_neutral", _fig_highway_compare),
    ("tracking", _fig_highway_tracking), ("collision_probability", _fig_highway_probability), ("events", _fig_highway_events),
    ("timings", _fig_highway_timings))
_OVERTAKING_FIGURES: tuple[tuple[str, _Maker], ...] = (
    ("road", _fig_overtaking_road), ("paths", _fig_overtaking_paths),
    ("collision_probability", _fig_overtaking_probability), ("events", _fig_overtaking_events),
    ("timings", _fig_overtaking_timings))
