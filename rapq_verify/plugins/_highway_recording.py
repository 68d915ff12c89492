"""Example 1's part of a recording (:func:`highway_recording`); the entities are listed in
:mod:`rapq_verify.recording`'s documentation ("Entities, Example 1").

Everything is read from the result: the road (``result.scenario``: grid, vehicles' and the
ego's bodies, goal rows), and per run its samples, plans, risk assessments
(:class:`~rapq_verify.pipeline.RauRecord`) and FCU records; nothing is recomputed.
"""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..errors import ConfigError
from ..highway import HighwayScenario
from ..pipeline import HighwayRun, RauRecord
from ..recording import (_EGO_COLOUR, _LEVEL, _MODE_COLOURS, _PLAN_COLOUR, _TRACKED_COLOUR, _TRAFFIC_COLOUR,
                         _TUBE_COLOUR, _WITNESS_COLOUR, RecordingParts, _annotation_context, _grid_transforms,
                         _growing_strips, _images, _indexes, _p_colours, _scalars, _text_log, run_path)
from .highway import HighwayResult

__all__ = ["highway_recording", "highway_blueprint"]


def highway_recording(result: HighwayResult, _scenario_file: object = None) -> RecordingParts:
    """Example 1's part of :func:`~rapq_verify.recording.write_recording`: the runs on their road.

    Parameters
    ----------
    result : HighwayResult
        The runs and the road they were made on (``result.scenario``).
    _scenario_file : object
        Unused (the road is the result's).
    """
    scenario = result.scenario
    lines: list[str] = []
    for mode, runs in result.variants.items():
        lines += [f"## {mode}", "", f"- seeds: {', '.join(str(r.seed) for r in runs.runs)}",
                  f"- collisions: {sum(r.collided for r in runs.runs)} of {len(runs.runs)}",
                  f"- settings: `{runs.runs[0].settings}`", ""]
    return RecordingParts(highway_blueprint(result, scenario), tuple(lines),
                          lambda rec: _log_highway(rec, result, scenario))





def _log_highway(rec: rr.RecordingStream, result: HighwayResult, scenario: HighwayScenario) -> None:
    rec.log("/", _annotation_context(), static=True)
    grid = scenario.grid
    xs = [r.x_m for runs in result.variants.values() for r in runs.runs]
    x_lo = min(float(x.min()) for x in xs) - 10.0
    x_hi = max(float(x.max()) for x in xs) + grid.cols * grid.cell_length_m
    centres = sorted(grid.centre_m(r, 0)[1] for r in scenario.goal_rows)
    lines = [(a + b) / 2 for a, b in pairwise(centres)]
    edges = (grid.y_min_m, grid.y_min_m + grid.rows * grid.cell_width_m)
    rec.log("/road/lane_lines", rr.LineStrips2D([[[x_lo, y], [x_hi, y]] for y in lines], colors=[(150, 150, 150)],
                                                radii=0.1, draw_order=5.0), static=True)
    rec.log("/road/edges", rr.LineStrips2D([[[x_lo, y], [x_hi, y]] for y in edges], colors=[(20, 20, 20)],
                                           radii=0.2, draw_order=5.0), static=True)
    for mode, runs in result.variants.items():
        idx = [rr.TimeColumn("sim_time", duration=runs.time_s),
               rr.TimeColumn("step", sequence=np.rint(runs.time_s / runs.runs[0].settings.dt_s).astype(np.int64))]
        for name, values in (("y_mean_m", runs.y_mean_m), ("y_q10_m", runs.y_q10_m), ("y_q90_m", runs.y_q90_m)):
            _scalars(rec, f"/bands/{mode}/{name}", idx, values, f"{mode} {name}", _MODE_COLOURS[mode])
        for run in runs.runs:
            _log_highway_run(rec, run_path(mode, run.seed), run, scenario)


def _rau_at(run: HighwayRun, time_s: float) -> RauRecord:
    """The risk assessment in force at ``time_s`` (the last one made then), as the run recorded it."""
    found = [r for r in run.rau if abs(r.time_s - time_s) < run.settings.dt_s / 2]
    if not found:
        raise ConfigError("run.rau", f"no risk assessment at t = {time_s:g} s of run seed {run.seed}",
                          "a run of run_highway (it records every assessment)")
    return found[-1]


def _log_highway_run(rec: rr.RecordingStream, base: str, run: HighwayRun, scenario: HighwayScenario) -> None:
    settings = run.settings
    dt = settings.dt_s
    n_veh = run.traffic_x_m.shape[1]
    if n_veh != len(scenario.vehicles):
        raise ConfigError("highway.vehicles", len(scenario.vehicles),
                          f"the {n_veh} vehicles of run seed {run.seed} (the scenario the runs were made with)")
    sizes = np.array([[v.length_m, v.width_m] for v in scenario.vehicles], dtype=float).reshape(-1, 2)
    if run.vehicle_size_m is not None and not np.array_equal(sizes, run.vehicle_size_m):
        raise ConfigError("highway.vehicles", sizes.tolist(), f"the bodies {run.vehicle_size_m.tolist()} [m] of "
                                                              f"run seed {run.seed} (the scenario the runs were made with)")
    grid = scenario.grid
    if any(r.occupancy_now.shape != (grid.rows, grid.cols) for r in run.rau):
        raise ConfigError("highway.grid", f"{grid.rows} x {grid.cols}",
                          f"the grid of run seed {run.seed} (the scenario the runs were made with)")
    t = run.time_s
    idx = _indexes(t, dt)
    xy = np.column_stack([run.x_m, run.y_m])
    # bodies
    rec.log(f"{base}/ego", rr.Boxes2D.from_fields(half_sizes=[[scenario.ego_length_m / 2, scenario.ego_width_m / 2]],
                                                  colors=[_EGO_COLOUR], labels=["ego"], draw_order=50.0), static=True)
    rec.send_columns(f"{base}/ego", idx, rr.Boxes2D.columns(centers=xy))
    rec.log(f"{base}/ego/heading", rr.Arrows2D.from_fields(colors=[_EGO_COLOUR], radii=0.12, draw_order=51.0),
            static=True)
    rec.send_columns(f"{base}/ego/heading", idx, rr.Arrows2D.columns(
        origins=xy, vectors=scenario.ego_length_m * np.column_stack([np.cos(run.yaw_rad), np.sin(run.yaw_rad)])))
    rec.log(f"{base}/traffic", rr.Boxes2D.from_fields(
        half_sizes=sizes / 2, colors=[_TRAFFIC_COLOUR],
        labels=[f"vehicle {k + 1}" for k in range(n_veh)], draw_order=40.0), static=True)
    rec.send_columns(f"{base}/traffic", idx, rr.Boxes2D.columns(
        centers=np.stack([run.traffic_x_m, run.traffic_y_m], axis=-1).reshape(-1, 2)).partition(np.full(t.size, n_veh)))
    _growing_strips(rec, f"{base}/tracked", t, xy, round(settings.tau_env_s / dt), dt, _TRACKED_COLOUR)
    for name, values, unit in (("y_m", run.y_m, "lateral position [m]"), ("yaw_rad", run.yaw_rad, "heading [rad]"),
                               ("speed_mps", run.speed_mps, "speed [m/s]")):
        _scalars(rec, f"{base}/series/{name}", idx, values, f"{base[6:]} {unit}", _EGO_COLOUR)
    entries: list[tuple[float, str, str]] = [(e_t, _LEVEL.get(label, "INFO"), f"{label}: {cause}")
                                            for e_t, label, cause in run.events]
    _log_plans(rec, base, run, scenario, entries)
    _log_rau_and_fcu(rec, base, run, scenario, entries)
    if run.collided:
        assert run.first_collision_s is not None    # a run that collided records when it first did
        entries.append((run.first_collision_s, "ERROR", f"collision with an actual vehicle at t = {run.first_collision_s:.2f} s"))
    _text_log(rec, f"{base}/events", entries, dt)


def _log_plans(rec: rr.RecordingStream, base: str, run: HighwayRun, scenario: HighwayScenario,
               entries: list[tuple[float, str, str]]) -> None:
    if not run.plans:
        return
    dt = run.settings.dt_s
    times = np.array([p.time_s for p in run.plans])
    idx = _indexes(times, dt)
    points = []
    mapped, safety, diag, x_min = [], [], [], []
    for plan in run.plans:
        points.append(np.asarray(plan.waypoints_m, dtype=float).reshape(-1, 2))
        q = plan.result
        entries.append((plan.time_s, "INFO", (f"plan: {len(plan.cells)} cells from {plan.cells[0]} to "
                                              f"{plan.cells[-1]}, ends '{plan.end}'; {q.solver} {q.status}, "
                                              f"alpha = {q.alpha:g}, {plan.solve_s * 1e3:.1f} ms")))
        rau = _rau_at(run, plan.time_s)           # the preview the plan was made from
        mapped.append(plan.time_s)
        safety.append(np.asarray(plan.safety_map).astype(np.uint8))      # the map the planner solved
        diag.append(rau.occupancy_diagonal.astype(np.float32))
        x_min.append(rau.x_min_m)
    if mapped:
        m_idx = _indexes(np.array(mapped), dt)
        for entity in ("grid/safety", "grid/occupancy"):
            _grid_transforms(rec, f"{base}/{entity}", m_idx, np.array(x_min), scenario.grid)
        _images(rec, f"{base}/grid/safety", m_idx, rr.SegmentationImage, safety, None, opacity=0.6, draw_order=10.0)
        p_negligible = run.settings.thresholds.p_negligible
        _images(rec, f"{base}/grid/occupancy", m_idx, rr.Image, [_p_colours(d, p_negligible) for d in diag], "RGBA",
                draw_order=12.0)
        _images(rec, f"{base}/grid/occupancy/p", m_idx, rr.Image, diag, "L", draw_order=11.0)
    rec.log(f"{base}/plan/waypoints", rr.Points2D.from_fields(colors=[_PLAN_COLOUR], radii=0.4, draw_order=35.0),
            static=True)
    rec.send_columns(f"{base}/plan/waypoints", idx, rr.Points2D.columns(positions=np.vstack(points)).partition(
        [len(p) for p in points]))
    rec.log(f"{base}/plan/path", rr.LineStrips2D.from_fields(colors=[_PLAN_COLOUR], radii=0.12, draw_order=34.0),
            static=True)
    rec.send_columns(f"{base}/plan/path", idx, rr.LineStrips2D.columns(strips=points))


def _log_rau_and_fcu(rec: rr.RecordingStream, base: str, run: HighwayRun, scenario: HighwayScenario,
                     entries: list[tuple[float, str, str]]) -> None:
    settings = run.settings
    dt = settings.dt_s
    thresholds = settings.thresholds
    in_force = {round(r.time_s / dt): r for r in run.rau}               # the last assessment of each instant
    env_times = [r.time_s for _k, r in sorted(in_force.items())]
    occupancy, x_min, rh_centres, rh_half, rh_p, rh_counts = [], [], [], [], [], []
    for time_s in env_times:
        rau = _rau_at(run, time_s)
        risk = rau.risk
        occupancy.append(_p_colours(rau.occupancy_now, thresholds.p_negligible))
        x_min.append(rau.x_min_m)
        now = (risk.t_start_s < time_s + settings.tau_env_s) & (risk.t_end_s > time_s)
        rh_centres.append(np.column_stack([(risk.x_min_m + risk.x_max_m)[now] / 2, (risk.y_min_m + risk.y_max_m)[now] / 2]))
        rh_half.append(np.column_stack([(risk.x_max_m - risk.x_min_m)[now] / 2, (risk.y_max_m - risk.y_min_m)[now] / 2]))
        rh_p.append(risk.p_collision[now])
        rh_counts.append(int(now.sum()))
    if env_times:
        idx = _indexes(np.array(env_times), dt)
        _grid_transforms(rec, f"{base}/occupancy_now", idx, np.array(x_min), scenario.grid)
        _images(rec, f"{base}/occupancy_now", idx, rr.Image, occupancy, "RGBA", draw_order=15.0)
        rec.log(f"{base}/rh", rr.Boxes2D.from_fields(radii=0.1, draw_order=20.0), static=True)
        rec.send_columns(f"{base}/rh", idx, rr.Boxes2D.columns(
            centers=np.vstack(rh_centres), half_sizes=np.vstack(rh_half),
            colors=_p_colours(np.concatenate(rh_p), -1.0)).partition(rh_counts))
    if not run.fcu:
        return
    times = np.array([f.time_s for f in run.fcu])
    idx = _indexes(times, dt)
    _scalars(rec, f"{base}/series/p_violation", idx, [f.nominal.p_violation for f in run.fcu],
             f"{base[6:]} FCU p (footprint)", _WITNESS_COLOUR)
    tube_checks = [f.tube for f in run.fcu if f.tube is not None]
    if len(tube_checks) == len(run.fcu):        # every check has its reach tube
        _scalars(rec, f"{base}/series/p_violation_tube", idx, [check.p_violation for check in tube_checks],
                 f"{base[6:]} FCU p (reach tube)", (120, 0, 80, 255))
    cells, halves, egos, labels, counts = [], [], [], [], []
    for f in run.fcu:
        n = 0
        rh = None if f.feasible else _rau_at(run, f.time_s).risk
        for which, res in (("footprint", f.nominal), ("reach tube", f.tube)):
            if res is None or res.witness is None:
                continue
            w = res.witness
            if rh is not None:
                b = w.box_index
                cells.append(((rh.x_min_m[b] + rh.x_max_m[b]) / 2, (rh.y_min_m[b] + rh.y_max_m[b]) / 2))
                halves.append(((rh.x_max_m[b] - rh.x_min_m[b]) / 2, (rh.y_max_m[b] - rh.y_min_m[b]) / 2))
                egos.append(w.ego_xy_m)
                labels.append(f"{which}: p = {w.p_collision:.3f} at t = {w.time_s:.2f} s")
                n += 1
            entries.append((f.time_s, "WARN", (f"FCU infeasible ({which}, plan of t = {f.plan_created_s:.2f} s): "
                                               f"meets R_h at t = {w.time_s:.2f} s in cell {w.cell} with "
                                               f"p = {w.p_collision:.3f} > {res.p_threshold:g}, ego at "
                                               f"({w.ego_xy_m[0]:.2f}, {w.ego_xy_m[1]:.2f}) m; "
                                               f"{res.n_overlaps} overlaps")))
        counts.append(n)
    empty = np.zeros((0, 2))
    rec.log(f"{base}/fcu/witness_cells", rr.Boxes2D.from_fields(colors=[_WITNESS_COLOUR], radii=0.25, draw_order=45.0),
            static=True)
    rec.send_columns(f"{base}/fcu/witness_cells", idx, rr.Boxes2D.columns(
        centers=np.array(cells) if cells else empty, half_sizes=np.array(halves) if halves else empty,
        labels=labels).partition(counts))
    rec.log(f"{base}/fcu/witness_ego", rr.Points2D.from_fields(colors=[_WITNESS_COLOUR], radii=0.6, draw_order=46.0),
            static=True)
    rec.send_columns(f"{base}/fcu/witness_ego", idx, rr.Points2D.columns(
        positions=np.array(egos) if egos else empty, labels=labels).partition(counts))
    tubes = [f.tube_footprints for f in run.fcu]
    if any(t is not None for t in tubes):
        rec.log(f"{base}/fcu/reach_tube", rr.Boxes2D.from_fields(colors=[_TUBE_COLOUR], radii=0.05, draw_order=30.0),
                static=True)
        rec.send_columns(f"{base}/fcu/reach_tube", idx, rr.Boxes2D.columns(
            centers=np.vstack([np.column_stack([t.x_m, t.y_m]) for t in tubes if t is not None]),
            half_sizes=np.vstack([np.column_stack([t.length_m, t.width_m]) / 2 for t in tubes if t is not None]),
        ).partition([0 if t is None else len(t) for t in tubes]))


def highway_blueprint(result: HighwayResult, scenario: HighwayScenario | None = None) -> rrb.Blueprint:
    """Default layout of an Example 1 recording.

    Left: tabs of 2D road views, one per run (road, safety map, current occupancy, R_h,
    plans, vehicles, witnesses; not the plan-time occupancy images), then a view of every
    run's ego, traffic and tracked path; below, tabs of the lateral
    position of every run with the bands, and the FCU's collision probability per check.
    Right: the events of every run and the scenario document. The 2D views open on the
    first grid length of the road (``scenario``'s grid; ``None``: the result's).

    Parameters
    ----------
    result : HighwayResult
    scenario : HighwayScenario, optional
        The road whose grid frames the views (default ``result.scenario``).
    """
    runs = [(mode, r) for mode, variant in result.variants.items() for r in variant.runs]
    grid = (result.scenario if scenario is None else scenario).grid
    bounds = rrb.VisualBounds2D(x_range=[-10.0, grid.cols * grid.cell_length_m + 10.0],
                                y_range=[grid.y_min_m - 30.0, grid.y_min_m + grid.rows * grid.cell_width_m + 30.0])
    # the plan-time occupancy images stay out of the run views (they would cover the safety map);
    # the entity tree shows them
    per_run = [rrb.Spatial2DView(name=f"{mode} seed {r.seed}", origin="/", visual_bounds=bounds,
                                 contents=["/road/**", f"{run_path(mode, r.seed)}/**",
                                           f"- {run_path(mode, r.seed)}/grid/occupancy/**"])
               for mode, r in runs]
    overview = rrb.Spatial2DView(name="all runs", origin="/", visual_bounds=bounds,
                                 contents=["/road/**"] + [f"{run_path(m, r.seed)}/{e}" for m, r in runs
                                                          for e in ("ego", "traffic", "tracked")])
    lateral = rrb.TimeSeriesView(name="lateral position y [m]",
                                 contents=[f"{run_path(m, r.seed)}/series/y_m" for m, r in runs] + ["/bands/**"])
    p_fcu = rrb.TimeSeriesView(name="FCU collision probability with R_h", axis_y=rrb.ScalarAxis(range=(0.0, 1.0)),
                               contents=[f"{run_path(m, r.seed)}/series/p_violation" for m, r in runs]
                               + [f"{run_path(m, r.seed)}/series/p_violation_tube" for m, r in runs])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Tabs(*per_run, overview), rrb.Tabs(lateral, p_fcu), row_shares=[3, 2]),
            rrb.Vertical(rrb.TextLogView(name="events", origin="/runs"),
                         rrb.TextDocumentView(name="scenario", origin="/scenario"), row_shares=[3, 1]),
            column_shares=[3, 1]),
        collapse_panels=False)

