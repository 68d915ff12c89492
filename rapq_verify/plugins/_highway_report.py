"""Example 1's part of the report: its data (:func:`highway_report`) and its figures (:func:`highway_figures`).

The figures: the space-time grid of the local MDP at t = 0 with the plans and every
witness; planned and tracked paths with the [10 %, 90 %] band over the runs at each
longitudinal position; risk averse against risk neutral over time; progress and speed over
time; the distance of the car from its reference; the FCU's collision probability over
time; the event timeline with the witnesses; the computation time per module, stacked so
that it adds up to the whole run. Every witness is read from the runs' records
(``figures.witnesses``): its collision, its road departure and its first infeasible FCU
check, each with the ego's pose and footprint (the road's ``ego_length_m`` x
``ego_width_m``) and the other vehicles at that time; the HTML shows, under the verdict's
witness, the first infeasible check *of the same run*. The verdict
(:func:`~rapq_verify.plugins.highway.judge_highway`) carries its statistical
qualification: per variant the runs, the collisions and the 95 % Wilson score interval of
the collision rate, so that a "verified" over 10 runs says the rate is below about 0.28,
no more; campaigns make tighter claims.
"""

from __future__ import annotations

import json
from typing import Any, Callable, Mapping

import numpy as np
from matplotlib.artist import Artist
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from .. import palette
from ..errors import ConfigError
from ..report import (_arr, _box, _colour, _draw_road, _draw_witnesses, _name, _qualification,
                      _stacked, _timeline, _variant_label, _verdict_entry, _witness_list)
from ..safety import SafetyState
from .highway import HighwayResult, judge_highway

__all__ = ["highway_report", "highway_figures", "HIGHWAY_FIGURES"]


def highway_report(scenario_file: Any, result: HighwayResult, kind: str = "highway",
                   judge: Callable[[HighwayResult], Any] = judge_highway) -> dict:
    """Example 1's part of :func:`~rapq_verify.report.build_report`, read from the result alone.

    Parameters
    ----------
    scenario_file : ScenarioFile or None
        Names the report (its ``name``).
    result : HighwayResult
        The runs and their road (``result.scenario``: grid, traffic, the ego's body).
    kind : str
        The report's ``kind`` (a kind built on this one passes its own).
    judge : callable
        The verdict of ``result``.
    """
    variants = dict(result.variants)
    scenario = result.scenario
    source = "scenario_file" if scenario_file is not None else "result"
    grid = scenario.grid
    first = next(iter(variants.values())).runs[0]
    if not first.plans:
        raise ConfigError("results", f"run seed {first.seed} without a plan", "runs of run_highway (a plan at t = 0)")
    zmap = first.plans[0].safety_map          # the map the planner solved at t = 0 (the same for every seed)
    road: dict[str, Any] = {
        "source": source,
        "grid": {"rows": grid.rows, "cols": grid.cols, "cell_width_m": grid.cell_width_m,
                 "cell_length_m": grid.cell_length_m, "x_min_m": grid.x_min_m, "y_min_m": grid.y_min_m},
        "safety": [[SafetyState.from_code(c).value for c in row] for row in zmap],
        "vehicles": [{"x_m": v.x_m, "y_m": v.y_m, "speed_mps": v.speed_mps, "length_m": v.length_m,
                      "width_m": v.width_m} for v in scenario.vehicles],
        "ego": {"x_m": scenario.ego_x_m, "y_m": scenario.ego_y_m, "speed_mps": scenario.ego_speed_mps,
                "length_m": scenario.ego_length_m, "width_m": scenario.ego_width_m},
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
                 for w in _run_witnesses(name, r, road["vehicles"], road["ego"])]
    timings_all = {"per_run": timings,
                   "mean_per_run": {name: {key: float(np.mean([r.timings_s[key] for r in runs.runs]))
                                           for key in runs.runs[0].timings_s} for name, runs in variants.items()}}
    return {
        "kind": kind,
        "name": _name(scenario_file, kind),
        "verdict": _verdict_entry(judge(result), _qualification(result.distinct())),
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


def _run_witnesses(variant: str, run: Any, road_vehicles: list[dict], body: Mapping[str, float]) -> list[dict]:
    """Every witness of one run, read from its record: its collision, its road departure, its first
    infeasible FCU check; each with the ego's footprint and the other vehicles at that time."""
    sizes = (np.asarray(run.vehicle_size_m, dtype=float) if run.vehicle_size_m is not None
             else np.array([[v["length_m"], v["width_m"]] for v in road_vehicles], dtype=float).reshape(-1, 2))

    def at(t: float) -> int:
        return int(np.argmin(np.abs(run.time_s - t)))

    def ego(k: int) -> dict:
        return {"time_s": run.time_s[k], "x_m": run.x_m[k], "y_m": run.y_m[k], "yaw_rad": run.yaw_rad[k],
                "speed_mps": run.speed_mps[k], "length_m": body["length_m"], "width_m": body["width_m"]}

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
    for i, (x, y) in enumerate(zip(xs, ys, strict=True)):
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
    for ax, (name, data) in zip(axes, paths.items(), strict=True):
        colour = _colour(report, name)
        ax.axhspan(y_lo, y_hi, color="0.95", zorder=0)
        for y in road["lane_centres_m"]:
            ax.axhline(y, color="0.6", lw=0.8, ls=":")
        for v in road["vehicles"]:
            _box(ax, v["x_m"], v["y_m"], v["length_m"], v["width_m"], fill=False, ec="black", lw=1.2)
        traffic = data["traffic"]
        for j, (tx, ty) in enumerate(zip(traffic["x_m"], traffic["y_m"], strict=True)):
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
    for ax, (name, data) in zip(axes, prob.items(), strict=True):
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
    handles: dict[str, Artist] = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    fig.legend(list(handles.values()), list(handles), loc="outside lower center", ncol=min(4, len(handles)),
               fontsize=8)
    return ("FCU: collision probability of the tracked plan with R_h over time",
            "Each dot is one feasibility check: the largest probability that the tracked plan's footprint meets "
            "R_h over its horizon; above the threshold the check is infeasible and the car replans, so a high "
            "value is a warning the automaton acted on, not a collision (collisions: vertical lines).")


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


_Maker = Callable[[Figure, Mapping[str, Any]], "tuple[str, str] | None"]
HIGHWAY_FIGURES: tuple[tuple[str, _Maker], ...] = (
    ("road", _fig_highway_road), ("paths", _fig_highway_paths), ("averse_vs_neutral", _fig_highway_compare),
    ("progress", _fig_highway_progress), ("tracking", _fig_highway_tracking),
    ("collision_probability", _fig_highway_probability), ("events", _fig_highway_events),
    ("timings", _fig_highway_timings))


def highway_figures() -> tuple[tuple[str, _Maker], ...]:
    """Example 1's figures: ``(name, maker)`` pairs, each drawn from ``report.json`` alone."""
    return HIGHWAY_FIGURES
