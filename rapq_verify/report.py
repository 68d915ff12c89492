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
verdict. The verdict carries its statistical qualification: per variant the runs, the
collisions and the 95 % Wilson score interval of the collision rate (:func:`wilson_interval`),
so that a "verified" over 10 runs says the rate is below about 0.28, no more; campaigns make
tighter claims.

Every run's witnesses are read from its record (never recomputed) into
``figures.witnesses``: its collision, its road departure and its first infeasible FCU
check, each with the ego's pose and footprint and the other vehicles (positions and sizes)
at that time; the HTML shows, under the verdict's witness, the first infeasible check *of
the same run*.

Example 2 (:class:`~rapq_verify.overtaking.OvertakingResult`): *violated* when the planner's summed
collision probability (Althoff et al. 2009) exceeds the RAU's high-risk threshold
``tau_p`` in some evaluation interval; the witness is the first such interval with the
ego's state at its start; or when one of its experiments against realised traffic collides.
Its statistical qualification counts the experiments (their seeds under ``seeds``; none
without experiments, when nothing is sampled). Its certificates are those of the plan made
at each environment update of the run against the prediction alone.

Path independence
-----------------
The scenario is recorded by its name and the SHA-256 digest of its resolved content
(``scenario``), never by the path it was read from: the same run from another directory or
checkout writes the same ``report.json`` outside ``"timings"``.

Figures
-------
Drawn from the report dict only (:func:`draw_figures`), with matplotlib's object-oriented
API on the Agg canvas (no pyplot state), in the colours of :mod:`rapq_verify.palette`; each
has a title and one caption sentence. Example 1: the space-time grid of the local MDP at
t = 0 with the plans and every witness; planned and tracked paths with the [10 %, 90 %] band
over the runs at each longitudinal position; risk averse against risk neutral over time;
progress and speed over time; the distance of the car from its reference; the FCU's
collision probability over time; the event timeline with the witnesses; the computation
time per module, stacked so that it adds up to the whole run. Example 2: the road and its
grid of conflict probabilities with the three policies' paths, progress, lateral offset and
speed over time, collision probability per interval (planner, always overtake, never
overtake), the planner's event timeline, the computation time per module.
"""

from __future__ import annotations

import base64
import dataclasses
import hashlib
import html
import io
import json
import math
import os
import platform
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import BoundaryNorm, ListedColormap, LogNorm
from matplotlib.figure import Figure
from matplotlib.patches import Patch, Polygon

import hybrid

from ._atomic import write_texts
from ._provenance import versions
from ._json import SIGNIFICANT_DIGITS, plain as _plain, canonical_json as report_json
from .errors import ConfigError
from .highway import HighwayScenario, paper_highway
from .overtaking import LANE_WIDTH_M, OvertakingResult
from .kinds import HighwayResult, kind_of
from . import palette
from .safety import SafetyState
from .scenario_files import ScenarioFile
from .verdict import judge_highway, judge_overtaking

__all__ = ["SCHEMA_VERSION", "SIGNIFICANT_DIGITS", "PACKAGES", "CONFIDENCE", "build_report", "write_report",
           "load_report", "render_html", "draw_figures", "report_json", "wilson_interval"]

SCHEMA_VERSION = 1
PACKAGES = ("rapq-verify", "numpy", "scipy", "cvxpy", "clarabel", "control", "python-fcl", "rerun-sdk", "matplotlib")

CONFIDENCE = 0.95
"""Confidence level of the report's Wilson intervals."""

JSON_NAME = "report.json"
HTML_NAME = "report.html"

_EGO_LENGTH_M, _EGO_WIDTH_M = hybrid.EGO_LENGTH_M, hybrid.EGO_WIDTH_M   # run_highway's defaults
_POLICY_LABEL = {"always_overtake": "always overtake", "never_overtake": "never overtake"}
# the planner often drives exactly as never-overtake: drawn dashed over a wide, light line
_POLICY_STYLE = {"planner": dict(color=palette.POLICY["planner"], lw=1.8, ls="--", zorder=4),
                 "always_overtake": dict(color=palette.POLICY["always_overtake"], lw=2.0, ls="-", zorder=3),
                 "never_overtake": dict(color=palette.POLICY["never_overtake"], lw=4.5, ls="-", alpha=0.55,
                                        zorder=2)}
_EVENT_STYLE = {"env": ("|", 6, "env: environment update"), "pl": ("^", 8, "pl: plan"),
                "rpl": ("X", 9, "rpl: replan (FCU infeasible)")}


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
    recorded = _scenario_record(scenario_file)
    report["config"] = {"scenario_file": recorded, "resolved": report["config"]}
    report["scenario"] = {"name": report["name"],
                          "digest": hashlib.sha256(report_json({"scenario": recorded}).encode()).hexdigest()}
    return json.loads(report_json(report))


def _scenario_record(scenario_file: Any) -> Any:
    """The scenario as data, without where it was read from (a path differs between checkouts).

    A :class:`~rapq_verify.scenario_files.ScenarioFile`'s ``source`` (the path as typed, or
    the install path of a shipped scenario) is left out: the scenario is known by its
    name and by the digest of this record (its resolved content), so the same run from
    another directory or checkout writes the same bytes.
    """
    recorded = _plain(scenario_file)
    if isinstance(scenario_file, ScenarioFile) and isinstance(recorded, dict):
        recorded.pop("source", None)
    return recorded


def wilson_interval(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Wilson score interval of the binomial proportion ``k / n`` (``(0, 1)`` for ``n = 0``).

    The closed form (Wilson 1927, no continuity correction):
    :math:`(\\hat p + z^2/2n \\pm z\\sqrt{\\hat p(1-\\hat p)/n + z^2/4n^2}) / (1 + z^2/n)`
    with :math:`z` the two-sided normal quantile of ``confidence``.
    """
    if not (isinstance(n, (int, np.integer)) and isinstance(k, (int, np.integer)) and 0 <= k <= n):
        raise ConfigError("k, n", (k, n), "integers with 0 <= k <= n")
    if not 0.0 < confidence < 1.0:
        raise ConfigError("confidence", confidence, "a probability in (0, 1)")
    if n == 0:
        return (0.0, 1.0)
    z = float(_normal_quantile(0.5 + confidence / 2.0))
    p, z2 = k / n, z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2.0 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n)) / denom
    low = 0.0 if k == 0 else max(0.0, centre - half)
    high = 1.0 if k == n else min(1.0, centre + half)
    return (low, high)


def _normal_quantile(q: float) -> float:
    from scipy.special import ndtri           # scipy.special is light; scipy.stats is not
    return float(ndtri(q))


def _qualification(variants: Mapping[str, Any], confidence: float = CONFIDENCE) -> dict:
    """How far the runs of each variant bound its collision rate: runs, collisions, Wilson interval."""
    rows = {}
    for name, runs in variants.items():
        n, k = len(runs.runs), int(runs.collisions)
        low, high = wilson_interval(k, n, confidence)
        rows[name] = {"runs": n, "collisions": k, "wilson_low": low, "wilson_high": high}
    return {"confidence": confidence, "method": "Wilson score interval of the collision rate per run",
            "variants": rows}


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
        "ego": {"x_m": scenario.ego_x_m, "y_m": scenario.ego_y_m, "speed_mps": scenario.ego_speed_mps,
                "length_m": _EGO_LENGTH_M, "width_m": _EGO_WIDTH_M},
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
            "runs": [{"seed": r.seed, "x_m": r.x_m, "y_m": r.y_m, "speed_mps": r.speed_mps,
                      "plan_deviation_m": r.plan_deviation_m,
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
                                     "relative": cert.relative, "entry_relative": cert.entry_relative,
                                     "n_unresolved": cert.n_unresolved, "rounding": cert.rounding,
                                     "form": cert.form, "lower_bound": cert.lower_bound, "iterations": res.iterations,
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
    witnesses = [w for name, runs in variants.items() for r in runs.runs
                 for w in _run_witnesses(name, r, road["vehicles"])]
    timings_all = {"per_run": timings,
                   "mean_per_run": {name: {key: float(np.mean([r.timings_s[key] for r in runs.runs]))
                                           for key in runs.runs[0].timings_s} for name, runs in variants.items()}}
    return {
        "kind": "highway",
        "name": _name(scenario_file, "highway"),
        "verdict": _verdict_entry(judge_highway(result), _qualification(result.distinct())),
        "summary": summary,
        "figures": {"road": road, "paths": paths, "collision_probability": probability, "events": events,
                    "witnesses": witnesses},
        "certificates": certificates,
        "controllers": [{k: v for k, v in c.items() if k != "key"} for c in controllers],
        "config": {"settings": {name: runs.runs[0].settings for name, runs in variants.items()},
                   "road_scenario": scenario, "road_scenario_source": source},
        "seeds": {name: [r.seed for r in runs.runs] for name, runs in variants.items()},
        "timings": timings_all,
    }


def _verdict_entry(judgement: Any, qualification: dict) -> dict:
    """The report's ``verdict``: the judgement's entry, its one-line summary and its statistical qualification."""
    return {**judgement.report_entry(), "summary": judgement.summary, "qualification": qualification}


def _run_witnesses(variant: str, run: Any, road_vehicles: list[dict]) -> list[dict]:
    """Every witness of one run, read from its record: its collision, its road departure, its first
    infeasible FCU check; each with the ego's footprint and the other vehicles at that time."""
    sizes = (np.asarray(run.vehicle_size_m, dtype=float) if run.vehicle_size_m is not None
             else np.array([[v["length_m"], v["width_m"]] for v in road_vehicles], dtype=float).reshape(-1, 2))

    def at(t: float) -> int:
        return int(np.argmin(np.abs(run.time_s - t)))

    def ego(k: int) -> dict:
        return {"time_s": run.time_s[k], "x_m": run.x_m[k], "y_m": run.y_m[k], "yaw_rad": run.yaw_rad[k],
                "speed_mps": run.speed_mps[k], "length_m": _EGO_LENGTH_M, "width_m": _EGO_WIDTH_M}

    def vehicles(k: int) -> list[dict]:
        vx, vy = run.traffic_x_m[k], run.traffic_y_m[k]
        return [{"index": j, "x_m": vx[j], "y_m": vy[j],
                 "length_m": sizes[j, 0] if j < len(sizes) else None,
                 "width_m": sizes[j, 1] if j < len(sizes) else None} for j in range(vx.size)]

    out = []
    base = {"variant": variant, "seed": run.seed}
    if run.collided:
        t = float(run.time_s[0]) if run.first_collision_s is None else run.first_collision_s
        k = at(t)
        out.append({**base, "type": "collision", "time_s": t, "ego": ego(k), "vehicles": vehicles(k),
                    "min_clearance_m": run.min_clearance_m})
    if run.first_off_road_s is not None:
        k = at(run.first_off_road_s)
        out.append({**base, "type": "road departure", "time_s": run.first_off_road_s, "ego": ego(k),
                    "vehicles": vehicles(k)})
    rec = run.first_infeasible()
    if rec is not None:
        bad = rec.nominal if not rec.nominal.feasible else rec.tube
        k = at(rec.time_s)
        entry = {**base, "type": "first infeasible FCU check", "time_s": rec.time_s,
                 "plan_created_s": rec.plan_created_s,
                 "checked": "tracked footprint" if bad is rec.nominal else "reach tube",
                 "p_violation": bad.p_violation, "p_threshold": bad.p_threshold, "ego": ego(k),
                 "vehicles": vehicles(k), "conflict": None}
        w = bad.witness
        if w is not None:
            inside = bool(run.time_s[0] <= w.time_s <= run.time_s[-1])
            entry["conflict"] = {"time_s": w.time_s, "cell": list(w.cell), "p_collision": w.p_collision,
                                 "ego_xy_m": list(w.ego_xy_m),
                                 "vehicles": vehicles(at(w.time_s)) if inside else None}
        out.append(entry)
    return out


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
    experiments = [{"seed": e.seed, "hypotheses": list(e.traffic.hypotheses), "collision_s": e.collision_s,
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
        "kind": "overtaking",
        "name": _name(scenario_file, "overtaking"),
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


LABELS: Mapping[str, str] = {
    # summary
    "alpha": "risk factor α", "runs": "runs", "collisions": "runs with a collision",
    "min_clearance_m": "smallest clearance to a vehicle [m]",
    "lateral_spread_m": "mean width of the [10 %, 90 %] lateral band [m]", "replans": "replans (rpl)",
    "plans": "plans (pl and rpl)", "plans_infeasible_when_made": "plans infeasible when made (FCU Δ = +)",
    "plans_clear_of_high_risk": "plans clear of high risk (shielded)",
    "plan_deviation_median_m": "median distance of the car from its plan [m]",
    "plan_deviation_max_m": "largest distance of the car from its plan [m]",
    "max_p_collision": "largest collision probability per interval [-]", "progress_m": "progress along the lane [m]",
    # witnesses
    "type": "witness", "variant": "variant", "seed": "seed", "time_s": "time t [s]", "x_m": "x [m]",
    "y_m": "y [m]", "s_m": "progress s [m]", "d_m": "lateral offset d [m]", "yaw_rad": "heading [rad]",
    "speed_mps": "speed [m/s]", "length_m": "length [m]", "width_m": "width [m]",
    "nearest_vehicle": "nearest vehicle (index)", "p_violation": "collision probability with R_h [-]",
    "p_threshold": "threshold p_th [-]", "n_overlaps": "footprint-box overlaps", "n_risk_boxes": "boxes in R_h",
    "plan_created_s": "plan made at t [s]", "checked": "what the FCU checked", "footprint_index": "footprint sample",
    "box_index": "box of R_h", "cell": "grid cell (row, column)", "p_collision": "collision probability [-]",
    "ego_xy_m": "planned ego position (x, y) [m]", "interval": "evaluation interval",
    "interval_start_s": "interval start [s]", "interval_end_s": "interval end [s]",
    "p_collision_sum": "summed collision probability [-]", "policy": "policy",
    # certificates
    "solver": "solver", "status": "status", "residual": "Bellman residual ‖TQ − Q‖∞",
    "bound": "bound on ‖Q − Q*‖∞", "relative": "bound / ‖Q‖∞", "form": "problem form",
    "entry_relative": "largest bound / |Q(s, a)| (resolved entries)", "n_unresolved": "entries |Q| ≤ bound",
    "rounding": "operator rounding δ",
    "lower_bound": "lower bound", "iterations": "iterations", "model": "transition model",
    "plan_end": "plan ends at", "fallback_reason": "fallback reason",
    # controller
    "source": "success probabilities", "lane_change_columns": "lane change over (columns)",
    "p_straight_success": "P(straight succeeds)", "p_straight_interval": "95 % interval (straight)",
    "p_turn_success": "P(lane change succeeds)", "p_turn_interval": "95 % interval (lane change)",
    "p_turn_short": "P(lane change ends early)", "runs_per_action": "closed-loop runs per action",
    "yaw_accel_noise": "yaw acceleration noise", "max_deviation_m": "largest deviation [m]",
    # events and timings
    "label": "transition", "lane": "target lane", "rau": "RAU", "plan": "planner", "fcu": "FCU",
    "total": "whole run", "planner_total": "planner's closed loop", "baselines": "baseline policies",
    "evaluate": "evaluation", "other": "rest of the run (simulation, bookkeeping)",
    "planner_other": "rest of the planner's loop (ego motion, checks)",
}
"""Human labels of the report's keys (the raw key is kept as the cell's ``title``)."""


def _label(key: str) -> str:
    return LABELS.get(key, key.replace("_", " "))


def _table(rows: list[Mapping[str, Any]], columns: list[str]) -> str:
    head = "".join(f"<th title='{_esc(c)}'>{_esc(_label(c))}</th>" for c in columns)
    body = "".join("<tr>" + "".join(f"<td>{_esc(_fmt(r.get(c, '')))}</td>" for c in columns) + "</tr>"
                   for r in rows)
    return f"<div class='scroll'><table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>"


_FIRST = ("type", "variant", "policy", "seed", "time_s", "plan_created_s", "checked")


def _kv(data: Mapping[str, Any]) -> str:
    """A two-column table of ``data``'s plain values: what, which run and when first, then the rest."""
    ordered = sorted(data.items(), key=lambda kv: _FIRST.index(kv[0]) if kv[0] in _FIRST else len(_FIRST))
    rows = "".join(f"<tr><th title='{_esc(k)}'>{_esc(_label(k))}</th><td>{_esc(_fmt(v))}</td></tr>"
                   for k, v in ordered
                   if not isinstance(v, (dict, list))
                   or isinstance(v, list) and len(v) <= 4 and not any(isinstance(x, (dict, list)) for x in v))
    return f"<div class='scroll'><table class='kv'>{rows}</table></div>"


_CSS = """
*{box-sizing:border-box}
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;max-width:1180px;margin:2em auto;padding:0 1em;
color:#222;line-height:1.4;overflow-wrap:anywhere}
h1{margin-bottom:.2em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
.verdict{padding:.8em 1.2em;border-radius:6px;font-size:1.2em;margin:1em 0}.verdict p{font-size:.8em;margin:.4em 0 0}
.verified{background:#e3f4e1;border:2px solid #009E73}.violated,.failed{background:#fbe3e3;border:2px solid #D55E00}
.scroll{max-width:100%;overflow-x:auto}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em}th,td{border:1px solid #ccc;padding:.2em .6em;
text-align:left;vertical-align:top;overflow-wrap:normal}thead th{background:#f0f0f0}table.kv th{background:#f7f7f7}
figure{margin:1.4em 0}figure img{max-width:100%;height:auto;border:1px solid #ddd}
figcaption{font-size:.9em;color:#444;max-width:70em}figcaption .axes{color:#777}
dl.glossary{display:grid;grid-template-columns:max-content 1fr;gap:.2em 1em;font-size:.92em}
dl.glossary dt{font-weight:bold}dl.glossary dd{margin:0}
pre{background:#f7f7f7;padding:.8em;overflow-x:auto;font-size:.8em;white-space:pre-wrap}details{margin:.6em 0}
code{background:#f3f3f3;padding:0 .2em}
"""

_GLOSSARY: tuple[tuple[str, str], ...] = (
    ("RAU", "risk assessment unit: predicts the other road users with Markov chains (Althoff et al. 2009) and "
            "gives every grid cell a safety state and the high-risk set R_h."),
    ("R_h", "the high-risk set: space-time boxes where another road user is predicted with probability above "
            "the RAU's high-risk threshold τ_p."),
    ("planner", "the risk-averse preview-based Q planner: solves the local MDP of the road ahead (value "
                "iteration on the entropic-risk Bellman equation) and returns a plan, with a certificate bounding "
                "its distance to the exact fixed point."),
    ("α", "the planner's risk factor: α = 0 is risk neutral (expected cost), α > 0 risk averse."),
    ("FCU", "feasibility check unit: checks the tracked plan (and its reach tube) against R_h over its horizon; "
            "Δ = + (infeasible) when the largest overlap probability exceeds p_th, Δ = − otherwise."),
    ("Δ", "the FCU's flag: + triggers a replan (rpl); it is not a collision, the car follows the new plan."),
    ("env / pl / rpl", "the hybrid automaton's transitions: environment update (a new prediction), plan, "
                       "replan after an infeasible FCU check."),
    ("safety states", "un unsafe (off the road, a vehicle's body), sa safe, hr high risk, lr low risk, "
                      "tg target (goal cells), cp current position of the ego."),
    ("space-time grid", "the local MDP's columns are reached one after another at the ego's speed: column c is a "
                        "stretch of road and the time c·Δt ahead at which the ego gets there."),
    ("plan ends at", "why the planned path stops: goal (a tg cell), unsafe (an un cell), exit (leaves the grid "
                     "ahead), terminal (another absorbing state) or horizon (the step limit)."),
    ("certificate", "an upper bound on ‖Q − Q*‖∞ from the Bellman residual, computed independently of the solver."),
    ("witness", "where and when the property fails (a collision, a road departure) or an FCU check is infeasible: "
                "drawn on the figures with the ego's footprint, the other vehicles at that time and the time."),
    ("Wilson interval", "the 95 % Wilson score interval of the collision rate per run from k collisions in n runs: "
                        "0 of 10 runs bounds the rate only below about 0.28."),
)


def _glossary(kind: str) -> str:
    skip = {"overtaking": {"safety states", "space-time grid", "env / pl / rpl"}}.get(kind, set())
    items = "".join(f"<dt>{_esc(t)}</dt><dd>{_esc(d)}</dd>" for t, d in _GLOSSARY if t not in skip)
    return f"<h2>Glossary</h2><dl class='glossary'>{items}</dl>"


def _qualification_html(verdict: Mapping[str, Any]) -> str:
    q = verdict.get("qualification") or {}
    rows = q.get("variants")
    if not isinstance(rows, Mapping):
        return f"<p>{_esc(q.get('method', ''))}.</p>" if q.get("method") else ""
    conf = q.get("confidence", CONFIDENCE)
    conf_text = f"{conf:.0%}" if isinstance(conf, (int, float)) else str(conf)
    parts = []
    for name, r in rows.items():
        parts.append(f"risk {_esc(name)}: {_esc(r.get('collisions'))} of {_esc(r.get('runs'))} runs collided, "
                     f"collision rate in [{_esc(_fmt(r.get('wilson_low')))}, {_esc(_fmt(r.get('wilson_high')))}]")
    return (f"<p>Statistical qualification ({_esc(conf_text)} Wilson score interval of the collision rate per "
            f"run): {'; '.join(parts)}. These runs bound the rate no tighter than this; for a tighter claim run "
            "a campaign over many seeds (<code>rapq-verify campaign</code>).</p>")


def _witness_html(report: Mapping[str, Any]) -> str:
    verdict = report["verdict"]
    witness = verdict.get("witness")
    witnesses = [w for w in report["figures"].get("witnesses", []) if isinstance(w, Mapping)]
    out = []
    if witness is not None:
        out.append("<h2>Witness of the violation</h2>" + _kv(witness))
        for key in ("ego", "p_collision"):
            if isinstance(witness.get(key), dict):
                out.append(f"<p>{_esc(_label(key))}:</p>" + _kv(witness[key]))
        if witness.get("vehicles"):
            out.append("<p>Other vehicles at that time:</p>" + _table(witness["vehicles"], ["index", "x_m", "y_m"]))
        same = [w for w in witnesses if w.get("type") == "first infeasible FCU check"
                and w.get("variant") == witness.get("variant") and w.get("seed") == witness.get("seed")]
        if same:
            out.append(f"<h3>First infeasible FCU check of the same run (risk {_esc(witness.get('variant'))}, "
                       f"seed {_esc(witness.get('seed'))})</h3>" + _fcu_html(same[0]))
        elif witness.get("variant") is not None and report["kind"] == "highway":
            out.append("<p>The FCU found no check of this run infeasible.</p>")
    first = verdict.get("first_infeasible")
    if first is not None and not (witness is not None and first.get("variant") == witness.get("variant")
                                  and first.get("seed") == witness.get("seed")):
        out.append(f"<h2>Earliest infeasible FCU check over all runs (risk {_esc(first.get('variant'))}, seed "
                   f"{_esc(first.get('seed'))})</h2><p>An infeasible check (Δ = +) is not a violation: the plan's "
                   "tracked footprint meets R_h with a probability above p_th, so the hybrid automaton replans "
                   "(rpl) and the car follows the new plan. A probability near 1 at t = 0 means the first plan runs "
                   "into a predicted vehicle later in its horizon (the conflict time below).</p>" + _kv(first))
        if isinstance(first.get("witness"), dict):
            out.append("<p>Where the plan meets R_h:</p>" + _kv(first["witness"]))
    if witnesses:
        rows = [{"variant": w.get("variant"), "seed": w.get("seed"), "type": w.get("type"), "time_s": w.get("time_s"),
                 "x_m": (w.get("ego") or {}).get("x_m"), "y_m": (w.get("ego") or {}).get("y_m"),
                 "speed_mps": (w.get("ego") or {}).get("speed_mps"),
                 "p_violation": w.get("p_violation", "")} for w in witnesses]
        out.append(f"<details><summary>All {len(rows)} witnesses (drawn on the figures)</summary>"
                   + _table(rows, ["variant", "seed", "type", "time_s", "x_m", "y_m", "speed_mps", "p_violation"])
                   + "</details>")
    return "".join(out)


def _fcu_html(w: Mapping[str, Any]) -> str:
    text = _kv({k: v for k, v in w.items() if k not in ("variant", "seed", "ego", "vehicles", "conflict")})
    conflict = w.get("conflict")
    if isinstance(conflict, Mapping):
        text += "<p>Where the plan meets R_h:</p>" + _kv(conflict)
    return text


def _summary_html(summary: Mapping[str, Mapping[str, Any]]) -> str:
    """The summary, one row per quantity (human label) and one column per variant or policy."""
    names = list(summary)
    keys = []
    for row in summary.values():
        keys += [k for k in row if k not in keys]
    head = "<th></th>" + "".join(f"<th>{_esc(n)}</th>" for n in names)
    body = "".join(f"<tr><th title='{_esc(k)}'>{_esc(_label(k))}</th>"
                   + "".join(f"<td>{_esc(_fmt(summary[n].get(k, '')))}</td>" for n in names) + "</tr>"
                   for k in keys)
    return f"<div class='scroll'><table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>"


def render_html(report: Mapping[str, Any]) -> str:
    """The self-contained HTML report drawn from the report dict alone.

    Parameters
    ----------
    report : dict
        As returned by :func:`build_report` or :func:`load_report`.

    Returns
    -------
    str
        One HTML document: the verdict with its statistical qualification and its witness
        at the top, a glossary, the summary, every figure of :func:`draw_figures` as an
        embedded PNG image (``data:`` URI) with its title, one caption sentence and its
        axes, the certificates table, the events, the timings, seeds, package versions and
        the resolved configuration. No external resource; every string of the report is
        HTML-escaped.
    """
    kind, verdict = report["kind"], report["verdict"]
    status = str(verdict["status"])
    scenario = report.get("scenario") or {}
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
             "<meta name='viewport' content='width=device-width, initial-scale=1'>"
             f"<title>rapq-verify report: {_esc(report['name'])}</title><style>{_CSS}</style></head><body>",
             f"<h1>Verification report: {_esc(report['name'])}</h1>",
             f"<p>Scenario kind <b>{_esc(kind)}</b> &middot; scenario digest "
             f"<code>{_esc(str(scenario.get('digest', ''))[:16])}</code> &middot; rapq-verify "
             f"{_esc(report['packages'].get('rapq-verify'))} &middot; schema {_esc(report['schema_version'])}</p>",
             f"<div class='verdict {_esc(status)}'>Verdict: <b>{_esc(status.upper())}</b> &mdash; "
             f"{_esc(verdict.get('summary', ''))}<p>Property: {_esc(verdict['property'])}</p>"
             f"{_qualification_html(verdict)}</div>"]
    parts.append(_witness_html(report))
    parts.append(_glossary(kind))
    parts.append("<h2>Summary</h2>" + _summary_html(report["summary"]))
    parts.append("<h2>Figures</h2>")
    for key, title, fig, caption, axes in draw_figures(report):
        parts.append(f"<figure id='fig-{_esc(key)}'><img alt='{_esc(title)}. {_esc(caption)}' "
                     f"src='data:image/png;base64,{_png(fig)}'><figcaption><b>{_esc(title)}.</b> {_esc(caption)} "
                     f"<span class='axes'>({_esc(axes)})</span></figcaption></figure>")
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
                     "(residual ‖TQ − Q‖∞, bound on ‖Q − Q*‖∞ including the operator's rounding δ, bound "
                     "relative to ‖Q‖∞, and per entry: the largest bound / |Q(s, a)| over the entries the bound "
                     "resolves, and how many it does not, |Q| ≤ bound).</p>")
        columns = [c for c in ("variant", "seed", "time_s", "solver", "status", "residual", "bound", "relative",
                               "entry_relative", "n_unresolved", "form", "lower_bound", "iterations", "model", "plan_end", "fallback_reason")
                   if any(row.get(c) is not None for row in certs)]
        parts.append(f"<details><summary>{len(certs)} certificates</summary>{_table(certs, columns)}</details>")
    else:
        parts.append("<p>No plan was made in these results.</p>")
    parts.append("<h2>Events</h2>")
    parts.append(_events_html(report))
    parts.append("<h2>Computation time</h2><p>Wall-clock seconds; not reproducible, kept apart from the "
                 "rest of report.json under &quot;timings&quot;.</p>")
    parts.append(f"<details><summary>timings</summary><pre>"
                 f"{_esc(json.dumps(_timings_brief(report), indent=1, ensure_ascii=False))}</pre></details>")
    parts.append("<h2>Configuration, seeds, versions</h2>")
    parts.append("<p>Seeds: " + _esc(json.dumps(report["seeds"], sort_keys=True, ensure_ascii=False)) + "</p>")
    status = {m.get("participant"): m for m in (report.get("timings") or {}).get("reach_matrices") or []
              if isinstance(m, Mapping)}
    matrices = [{**m, **{k: v for k, v in status.get(m.get("participant"), {}).items() if k != "participant"}}
                for m in report.get("reach_matrices") or [] if isinstance(m, Mapping)]
    if matrices:
        parts.append("<p>The Markov chains' transition matrices, per participant: built, loaded from the cache "
                     "(verified against both digests) or rebuilt, with the SHA-256 of their inputs and content.</p>")
        parts.append(_table(matrices, ["participant", "status", "input_digest", "content_digest", "rejected"]))
    parts.append(_kv({**report["packages"], "python": report["python"]}))
    parts.append("<details><summary>fully resolved configuration</summary><pre>"
                 f"{_esc(json.dumps(report['config'], sort_keys=True, indent=1, ensure_ascii=False))}</pre></details>")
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

def draw_figures(report: Mapping[str, Any]) -> list[tuple[str, str, Figure, str, str]]:
    """Every figure of the report, drawn from its dict on matplotlib's Agg canvas (no pyplot state).

    Returns
    -------
    list of (key, title, Figure, caption, axes)
        ``caption`` is one sentence saying what the figure shows and how to read it;
        ``axes`` names the axis labels (with units) of every panel, ``"axes: x / y; ..."``.
    """
    makers = _HIGHWAY_FIGURES if report["kind"] == "highway" else _OVERTAKING_FIGURES
    out = []
    for key, maker in makers:
        fig = Figure(figsize=(11, 4.2), layout="constrained")
        made = maker(fig, report)
        if made is None:                  # nothing to draw (e.g. Example 2 without experiments)
            continue
        title, caption = made
        fig.suptitle(title, fontsize=13)
        axes = "; ".join(f"{ax.get_xlabel()} / {ax.get_ylabel()}" for ax in fig.axes
                         if ax.get_xlabel() and ax.get_ylabel())
        out.append((key, title, fig, caption, f"axes: {axes}"))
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
    return f"risk {name} (α = {alpha:g})"


def _colour(report: Mapping[str, Any], name: str) -> str:
    names = list(report["figures"]["paths"])
    return palette.variant_colour(names.index(name) if name in names else 0, name)


def _box(ax: Any, x: float, y: float, length: float, width: float, yaw: float = 0.0, **kw: Any) -> None:
    """A vehicle's footprint: a ``length`` x ``width`` rectangle centred at ``(x, y)``, turned by ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = length / 2.0, width / 2.0
    corners = np.array([[-dx, -dy], [dx, -dy], [dx, dy], [-dx, dy]]) @ np.array([[c, s], [-s, c]]) + [x, y]
    ax.add_patch(Polygon(corners, closed=True, **kw))


def _witness_list(report: Mapping[str, Any], variant: str | None = None) -> list[Mapping[str, Any]]:
    return [w for w in report["figures"].get("witnesses", [])
            if isinstance(w, Mapping) and (variant is None or w.get("variant") == variant)]


def _is_main(report: Mapping[str, Any], w: Mapping[str, Any]) -> bool:
    """``w`` is the verdict's witness, or the first infeasible FCU check of the verdict's run."""
    main = report["verdict"].get("witness") or report["verdict"].get("first_infeasible") or {}
    return w.get("variant") == main.get("variant") and w.get("seed") == main.get("seed")


def _draw_witnesses(ax: Any, report: Mapping[str, Any], variant: str | None, label_all: bool = False) -> None:
    """Every witness of ``variant`` (all for ``None``): the ego's footprint at its time, the other vehicles
    at that time (dotted), and the time; the verdict's run is labelled."""
    seen: set[str] = set()
    for w in _witness_list(report, variant):
        ego = w.get("ego") or {}
        collision = w.get("type") in ("collision", "road departure")
        colour = palette.WITNESS if collision else palette.FCU_WITNESS
        kind = "collision" if w.get("type") == "collision" else str(w.get("type"))
        legend = (f"{kind}: ego footprint and vehicles at that time" if collision else
                  f"{kind}: ego footprint when checked")
        _box(ax, ego["x_m"], ego["y_m"], ego["length_m"], ego["width_m"], ego.get("yaw_rad", 0.0),
             fc=colour if collision else "none", ec=colour, lw=1.6, alpha=0.75, zorder=8,
             label=legend if legend not in seen else None)
        seen.add(legend)
        main = _is_main(report, w)
        conflict = w.get("conflict")
        # the verdict's run: its traffic too, at the collision, or where the checked plan meets R_h
        traffic = (conflict.get("vehicles") if isinstance(conflict, Mapping) else w.get("vehicles")) or []
        for v in traffic if main else []:
            if v.get("length_m") is not None:
                _box(ax, v["x_m"], v["y_m"], v["length_m"], v["width_m"], fc="none", ec=colour, lw=1.0, ls=":",
                     zorder=7)
        if isinstance(conflict, Mapping) and conflict.get("ego_xy_m"):
            cx, cy = conflict["ego_xy_m"]
            _box(ax, cx, cy, ego["length_m"], ego["width_m"], fc="none", ec=colour, lw=1.0, ls="--", zorder=8)
            ax.plot([cx], [cy], marker="*", ms=11, color=colour, mec="white", zorder=9, ls="none",
                    label="FCU: the planned ego where the plan meets R_h" if "conflict" not in seen else None)
            seen.add("conflict")
        if label_all or main:
            when = f"t = {w['time_s']:.2f} s"
            if isinstance(conflict, Mapping):
                when += f" (meets R_h at {conflict['time_s']:.2f} s)"
            ax.annotate(f"{kind}, {w.get('variant')} seed {w.get('seed')}, {when}", (ego["x_m"], ego["y_m"]),
                        xytext=(6, 10 if collision else -14), textcoords="offset points", fontsize=8,
                        color=colour, zorder=10, annotation_clip=True, clip_on=True,
                        bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.8))


def _draw_road(ax: Any, road: Mapping[str, Any], alpha_cells: float = 1.0) -> None:
    g = road["grid"]
    codes = {s.value: i for i, s in enumerate(SafetyState)}
    z = np.array([[codes[s] for s in row] for row in road["safety"]])
    cmap = ListedColormap([palette.SAFETY[s.value] for s in SafetyState])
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
        _box(ax, v["x_m"], v["y_m"], v["length_m"], v["width_m"], fill=False, ec="black", lw=1.5)
    e = road["ego"]
    _box(ax, e["x_m"], e["y_m"], e["length_m"], e["width_m"], fc=palette.EGO, ec="black", lw=1.0, alpha=0.85)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)


def _fig_highway_road(fig: Figure, report: Mapping[str, Any]) -> tuple[str, str]:
    road = report["figures"]["road"]
    fig.set_size_inches(11, 4.8)
    ax = fig.add_subplot()
    _draw_road(ax, road)
    for name, points in road["plans"].items():
        p = np.array(points, dtype=float)
        alpha = report["figures"]["paths"][name]["alpha"]
        ax.plot(p[:, 0], p[:, 1], "o-", color=_colour(report, name), lw=1.5, ms=3,
                label=f"plan at t = 0 s, {_variant_label(name, alpha)}")
    _draw_witnesses(ax, report, None)
    handles, _ = ax.get_legend_handles_labels()
    handles += [Patch(fc=palette.SAFETY[s.value], ec="0.5", label=palette.SAFETY_LABEL[s.value]) for s in SafetyState]
    handles += [Patch(fill=False, ec="black", label="vehicle at t = 0 s")]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    g = road["grid"]
    speed = road["ego"].get("speed_mps")
    dt = g["cell_length_m"] / speed if isinstance(speed, (int, float)) and speed > 0 else None
    ax.set_xlabel("longitudinal position x [m] = space-time: column c is reached c·Δt after t = 0"
                  + (f" (Δt = {dt:.2f} s)" if dt else ""))
    ax.set_ylabel("lateral position y [m]")
    title = f"Local MDP at t = 0 s: {g['rows']} x {g['cols']} space-time grid with the cells' safety states"
    caption = ("The columns are space-time: a cell shows the risk of the place the ego reaches at that column's "
               "time at its current speed, not where the vehicles are now (black boxes: the vehicles at t = 0 s); "
               "the lines are the plans made at t = 0 s, and every witness is drawn at its place with its time "
               f"(road from {road['source']}).")
    return title, caption


def _quantiles_over_x(runs: list[Mapping[str, Any]], n: int = 400) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                             np.ndarray]:
    """The [10 %, 90 %] band and the median of the runs' lateral position at each longitudinal position x.

    Each run's ``y`` is read at a common ``x`` grid (its ``x`` made non-decreasing); at an ``x``
    only the runs that reached it count, so the band ends where the paths end.
    """
    xs = [np.maximum.accumulate(_arr(r["x_m"])) for r in runs]
    ys = [_arr(r["y_m"]) for r in runs]
    lo, hi = min(float(np.nanmin(x)) for x in xs), max(float(np.nanmax(x)) for x in xs)
    grid = np.linspace(lo, hi, n)
    table = np.full((len(runs), n), np.nan)
    for i, (x, y) in enumerate(zip(xs, ys)):
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.sum() >= 2:
            inside = (grid >= x[ok][0]) & (grid <= x[ok][-1])
            table[i, inside] = np.interp(grid[inside], x[ok], y[ok])
    counted = np.isfinite(table).any(axis=0)
    q = np.full((3, n), np.nan)
    if counted.any():
        q[:, counted] = np.nanquantile(table[:, counted], [0.1, 0.5, 0.9], axis=0)
    return grid, q[0], q[1], q[2]


def _fig_highway_paths(fig: Figure, report: Mapping[str, Any]) -> tuple[str, str]:
    paths, road = report["figures"]["paths"], report["figures"]["road"]
    axes = fig.subplots(len(paths), 1, sharex=True, squeeze=False)[:, 0]
    fig.set_size_inches(11, 2.6 + 2.6 * len(paths))
    g = road["grid"]
    y_lo, y_hi = g["y_min_m"], g["y_min_m"] + g["rows"] * g["cell_width_m"]
    x_max = max(float(np.nanmax(_arr(run["x_m"]))) for data in paths.values() for run in data["runs"])
    x_min = min(float(np.nanmin(_arr(run["x_m"]))) for data in paths.values() for run in data["runs"])
    for ax, (name, data) in zip(axes, paths.items()):
        colour = _colour(report, name)
        ax.axhspan(y_lo, y_hi, color="0.95", zorder=0)
        for y in road["lane_centres_m"]:
            ax.axhline(y, color="0.6", lw=0.8, ls=":")
        for v in road["vehicles"]:
            _box(ax, v["x_m"], v["y_m"], v["length_m"], v["width_m"], fill=False, ec="black", lw=1.2)
        traffic = data["traffic"]
        for j, (tx, ty) in enumerate(zip(traffic["x_m"], traffic["y_m"])):
            ax.plot(_arr(tx), _arr(ty), color=palette.TRAFFIC, lw=4, alpha=0.3, solid_capstyle="butt",
                    label=f"other vehicles: at t = 0 s (box) and their track (seed {traffic['seed']})"
                    if j == 0 else None)
        left = 0
        for j, run in enumerate(data["runs"]):
            y = _arr(run["y_m"])
            left += bool(np.any((y < y_lo - 3) | (y > y_hi + 3)))
            ax.plot(_arr(run["x_m"]), y, color=colour, lw=0.6, alpha=0.5,
                    label="tracked path, each run" if j == 0 else None)
        first = data["runs"][0]
        for k, plan in enumerate(first["plans"]):
            p = np.array(plan["waypoints_m"], dtype=float)
            if p.size:
                ax.plot(p[:, 0], p[:, 1], ls="--", marker=".", ms=4, lw=0.8, color=palette.PLAN, alpha=0.7,
                        label=f"planned waypoints, every plan of seed {first['seed']}" if k == 0 else None)
        x, q10, q50, q90 = _quantiles_over_x(data["runs"])
        ax.fill_between(x, q10, q90, color=colour, alpha=0.3, lw=0, label="[10 %, 90 %] band at each x")
        ax.plot(x, q50, color=colour, lw=2, label="median tracked path")
        _draw_witnesses(ax, report, name)
        title = f"{_variant_label(name, data['alpha'])}: {len(data['runs'])} runs"
        if left:
            title += f"; {left} leave the drawn road ±3 m (clipped)"
        ax.set_title(title, fontsize=10)
        ax.set_ylabel("lateral position y [m]")
        ax.set_xlim(x_min - 5, x_max + 5)
        ax.set_ylim(y_lo - 3, y_hi + 3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    axes[-1].set_xlabel("longitudinal position x [m]")
    return ("Planned and tracked paths with the [10 %, 90 %] band over the runs",
            "Each thin line is one run's tracked path, the band holds 80 % of the runs that reached each "
            "longitudinal position x, and every witness is drawn at its place: the ego's footprint (filled: a "
            "collision or road departure, with the other vehicles at that time dotted; open: an infeasible FCU "
            "check, with a star and a dashed footprint where its plan meets R_h and the vehicles at that later "
            "time dotted).")


def _fig_highway_compare(fig: Figure, report: Mapping[str, Any]) -> tuple[str, str]:
    paths = report["figures"]["paths"]
    ax = fig.add_subplot()
    for name, data in paths.items():
        colour = _colour(report, name)
        t = _arr(data["time_s"])
        label = _variant_label(name, data["alpha"])
        ax.plot(t, _arr(data["y_mean_m"]), color=colour, lw=2,
                label=f"{label}: mean (band width {data['lateral_spread_m']:.2f} m)")
        ax.plot(t, _arr(data["y_q10_m"]), color=colour, lw=1, ls="--", label=f"{label}: 10 % and 90 %")
        ax.plot(t, _arr(data["y_q90_m"]), color=colour, lw=1, ls="--")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("lateral position y [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=9, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return ("Risk averse against risk neutral: lateral position over time",
            "The mean lateral position of each variant's runs with its 10 % and 90 % quantiles (dashed) at each "
            "time: a narrower band means the runs agree more.")


def _fig_highway_progress(fig: Figure, report: Mapping[str, Any]) -> tuple[str, str]:
    paths = report["figures"]["paths"]
    ax_x, ax_v = fig.subplots(1, 2)
    ends = []
    for name, data in paths.items():
        colour = _colour(report, name)
        t = _arr(data["time_s"])
        xs = np.vstack([_arr(r["x_m"]) for r in data["runs"]])
        vs = np.vstack([_arr(r.get("speed_mps", [np.nan] * t.size)) for r in data["runs"]])
        for j in range(xs.shape[0]):
            ax_x.plot(t, xs[j], color=colour, lw=0.6, alpha=0.4)
            ax_v.plot(t, vs[j], color=colour, lw=0.6, alpha=0.4)
        label = _variant_label(name, data["alpha"])
        ax_x.plot(t, np.nanmedian(xs, axis=0), color=colour, lw=2, label=f"{label}: median (thin: each run)")
        ax_v.plot(t, np.nanmedian(vs, axis=0), color=colour, lw=2, label=f"{label}: median (thin: each run)")
        ends.append(xs[:, -1] - xs[:, 0])
        for w in _witness_list(report, name):
            marker = "X" if w.get("type") in ("collision", "road departure") else "D"
            colour_w = palette.WITNESS if marker == "X" else palette.FCU_WITNESS
            ax_x.plot([w["time_s"]], [w["ego"]["x_m"]], marker=marker, color=colour_w, ms=7, ls="none", zorder=5)
            ax_v.plot([w["time_s"]], [w["ego"]["speed_mps"]], marker=marker, color=colour_w, ms=7, ls="none",
                      zorder=5)
    ax_x.plot([], [], "X", color=palette.WITNESS, label="collision or road departure (witness)")
    ax_x.plot([], [], "D", color=palette.FCU_WITNESS, label="first infeasible FCU check (witness)")
    ax_x.set_ylabel("longitudinal position x [m]")
    ax_v.set_ylabel("speed [m/s]")
    for ax in (ax_x, ax_v):
        ax.set_xlabel("time t [s]")
        ax.grid(alpha=0.3)
    ax_x.legend(fontsize=8, loc="upper left")
    d = np.concatenate(ends) if ends else np.array([np.nan])
    return ("Progress and speed over time",
            f"How far and how fast each run drove: the runs cover {np.nanmin(d):.0f} to {np.nanmax(d):.0f} m; "
            "a run that slows down or stops behind traffic shows as a flat progress line and a speed drop.")


def _fig_highway_tracking(fig: Figure, report: Mapping[str, Any]) -> tuple[str, str]:
    paths = report["figures"]["paths"]
    ax = fig.subplots()
    for name, data in paths.items():
        colour = _colour(report, name)
        t = _arr(data["time_s"])
        dev = np.vstack([_arr(run["plan_deviation_m"]) for run in data["runs"]])
        q50, q90 = np.quantile(dev, [0.5, 0.9], axis=0)
        median = float(np.median(dev))
        ax.plot(t, q50, color=colour, lw=1.8,
                label=f"{_variant_label(name, data['alpha'])}: median over the runs (overall {median:.3f} m)")
        ax.plot(t, q90, color=colour, lw=1, ls="--", label=f"{_variant_label(name, data['alpha'])}: 90 % quantile")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("|Y − Y_p| of the tracked car [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return ("Distance of the tracked car from its reference",
            "How closely the LQR-tracked car follows the reference it is given (the plan the FCU checks, or the "
            "safety manoeuvre): the FCU's verdicts hold for the car only as far as this distance is small.")


def _fig_highway_probability(fig: Figure, report: Mapping[str, Any]) -> tuple[str, str]:
    prob = report["figures"]["collision_probability"]
    axes = fig.subplots(1, len(prob), sharey=True, squeeze=False)[0]
    for ax, (name, data) in zip(axes, prob.items()):
        colour = _colour(report, name)
        for j, run in enumerate(data["runs"]):
            t = _arr(run["time_s"])
            p = np.fmax(_arr(run["p_nominal"]), _arr(run["p_tube"]))
            ax.plot(t, p, "o", color=colour, ms=3.5, alpha=0.6, clip_on=False,
                    label="FCU check, each run" if j == 0 else None)
            bad = ~np.array(run["feasible"], dtype=bool)
            ax.plot(t[bad], p[bad], "x", color=palette.THRESHOLD, ms=7, mew=1.6, clip_on=False,
                    label="infeasible (Δ = +): replan" if j == 0 else None)
        first_c = True
        for w in _witness_list(report, name):
            if w.get("type") == "collision":
                ax.axvline(w["time_s"], color=palette.WITNESS, lw=1.5,
                           label="collision (witness), its time" if first_c else None)
                first_c = False
        ax.axhline(data["p_threshold"], color=palette.THRESHOLD, ls="--", lw=1,
                   label=f"threshold p_th = {data['p_threshold']:g}")
        alpha = report["figures"]["paths"][name]["alpha"]
        ax.set_title(_variant_label(name, alpha), fontsize=10)
        ax.set_xlabel("time t [s]")
        ax.set_ylabel("collision probability with R_h [-]")
        ax.set_ylim(-0.03, 1.06)
        ax.grid(alpha=0.3)
    handles, labels = {}, []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    fig.legend(list(handles.values()), list(handles), loc="outside lower center", ncol=min(4, len(handles)),
               fontsize=8)
    return ("FCU: collision probability of the tracked plan with R_h over time",
            "Each dot is one feasibility check: the largest probability that the tracked plan's footprint meets "
            "R_h over its horizon; above the threshold the check is infeasible and the car replans, so a high "
            "value is a warning the automaton acted on, not a collision (collisions: vertical lines).")


def _timeline(ax: Any, rows: list[tuple[str, list[Mapping[str, Any]]]]) -> None:
    for label, (marker, size, text) in _EVENT_STYLE.items():
        first = True
        for y, (_, events) in enumerate(rows):
            t = [e["time_s"] for e in events if e["label"] == label]
            if t:
                ax.plot(t, [y] * len(t), ls="none", marker=marker, color=palette.EVENT[label], ms=size,
                        label=text if first else None)
                first = False
    ax.set_yticks(range(len(rows)), [name for name, _ in rows], fontsize=8)
    ax.set_ylim(-0.7, len(rows) - 0.3)
    ax.invert_yaxis()
    ax.grid(axis="x", alpha=0.3)
    ax.set_xlabel("time t [s]")


def _fig_highway_events(fig: Figure, report: Mapping[str, Any]) -> tuple[str, str]:
    keys = [(name, r["seed"]) for name, runs in report["figures"]["events"].items() for r in runs]
    rows = [(f"{name}, seed {r['seed']}", r["events"]) for name, runs in report["figures"]["events"].items()
            for r in runs]
    fig.set_size_inches(11, 1.8 + 0.28 * len(rows))
    ax = fig.add_subplot()
    _timeline(ax, rows)
    first = {"fcu": True}
    for w in _witness_list(report):
        key = (w.get("variant"), w.get("seed"))
        if key not in keys:
            continue
        y = keys.index(key)
        if w.get("type") in ("collision", "road departure"):
            kind = str(w["type"])
            ax.plot([w["time_s"]], [y], marker="*" if kind == "collision" else "P", color=palette.WITNESS, ms=14,
                    mec="black", mew=0.5, ls="none", zorder=5,
                    label=f"{kind} (witness)" if first.get(kind, True) else None)
            first[kind] = False
        else:
            ax.plot([w["time_s"]], [y], marker="D", mfc="none", mec=palette.FCU_WITNESS, ms=11, mew=1.6, ls="none",
                    zorder=5, label="first infeasible FCU check (witness)" if first["fcu"] else None)
            first["fcu"] = False
    ax.set_ylabel("run (variant, seed)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    return ("Event timeline of the hybrid automaton",
            "One row per run: environment updates (env), plans (pl) and replans after an infeasible FCU check "
            "(rpl), with each run's witnesses at their times (star: collision; cross: road departure; diamond: "
            "first infeasible FCU check).")


def _stacked(ax: Any, groups: Mapping[str, Mapping[str, float]], segments: tuple[str, ...], xlabel: str) -> None:
    """One horizontal bar per group, its segments stacked so that the bar's length is the group's ``total``."""
    names = list(groups)
    for i, name in enumerate(names):
        left = 0.0
        for seg in segments:
            v = max(0.0, float(groups[name].get(seg, 0.0)))
            ax.barh(i, v, left=left, color=palette.MODULE.get(seg, "0.6"), ec="white", lw=0.5,
                    label=_label(seg) if i == 0 else None)
            if v > 0.08 * max(float(g.get("total", 0.0)) for g in groups.values()):
                ax.text(left + v / 2, i, f"{v * 1e3:.0f} ms", ha="center", va="center", fontsize=8)
            left += v
        ax.text(left, i, f"  whole run {float(groups[name].get('total', left)) * 1e3:.0f} ms", va="center",
                fontsize=8)
    ax.set_yticks(range(len(names)), names)
    ax.invert_yaxis()
    ax.set_xlabel(xlabel)
    ax.set_ylabel("module")
    ax.margins(x=0.2)
    ax.grid(axis="x", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))


def _fig_highway_timings(fig: Figure, report: Mapping[str, Any]) -> tuple[str, str]:
    fig.set_size_inches(11, 1.8 + 0.5 * len(report["timings"]["mean_per_run"]))
    ax = fig.add_subplot()
    groups = {}
    for name, mean in report["timings"]["mean_per_run"].items():
        modules = {k: float(mean.get(k, 0.0)) for k in ("rau", "plan", "fcu")}
        total = float(mean.get("total", sum(modules.values())))
        groups[f"risk {name}"] = {**modules, "other": total - sum(modules.values()), "total": total}
    _stacked(ax, groups, ("rau", "plan", "fcu", "other"), "wall-clock time per run, mean over the runs [s]")
    per_run = report["timings"].get("per_run", {})
    firsts = [runs[0]["total"] for runs in per_run.values() if runs and isinstance(runs[0].get("total"), float)]
    note = (f" The first run of the process ({firsts[0]:.2f} s) includes one-off set-up (imports, the controller "
            "model, caches) and is part of the mean.") if firsts else ""
    return ("Computation time per run and module",
            "Each bar is one variant's mean run, split into the risk assessment (RAU), planning, the feasibility "
            "checks (FCU) and the rest of the run (simulation, bookkeeping), so the segments add up to the whole "
            "run; wall-clock times are not reproducible." + note)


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
    for ax, window in zip(axes, windows):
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
_HIGHWAY_FIGURES: tuple[tuple[str, _Maker], ...] = (
    ("road", _fig_highway_road), ("paths", _fig_highway_paths), ("averse_vs_neutral", _fig_highway_compare),
    ("progress", _fig_highway_progress), ("tracking", _fig_highway_tracking),
    ("collision_probability", _fig_highway_probability), ("events", _fig_highway_events),
    ("timings", _fig_highway_timings))
_OVERTAKING_FIGURES: tuple[tuple[str, _Maker], ...] = (
    ("road", _fig_overtaking_road), ("paths", _fig_overtaking_paths), ("experiments", _fig_overtaking_experiments),
    ("collision_probability", _fig_overtaking_probability), ("events", _fig_overtaking_events),
    ("timings", _fig_overtaking_timings))
