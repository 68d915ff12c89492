"""Example 2's part of a recording (:func:`overtaking_recording`); the entities are listed in
:mod:`rapq_verify.recording`'s documentation ("Entities, Example 2").
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..overtaking import LANE_WIDTH_M, POLICIES, OvertakingResult
from ..recording import (_EGO_COLOUR, _LEVEL, _PLAN_COLOUR, _POLICY_COLOURS, _WITNESS_COLOUR, RecordingParts,
                         _growing_strips, _indexes, _scalars, _text_log)

__all__ = ["overtaking_recording", "overtaking_blueprint"]


def overtaking_recording(result: OvertakingResult, _scenario_file: object = None) -> RecordingParts:
    """Example 2's part of :func:`~rapq_verify.recording.write_recording`.

    Parameters
    ----------
    result : OvertakingResult
    _scenario_file : object
        Unused (everything is the result's).
    """
    lines = (f"- participants: {', '.join(result.participants)}",
             *(f"- {p}: largest collision probability per interval {result.runs[p].max_p_collision:.3g}, "
               f"progress {result.runs[p].progress_m:.1f} m" for p in result.runs),
             f"- config: `{result.config}`", "")
    return RecordingParts(overtaking_blueprint(result), lines, lambda rec: _log_overtaking(rec, result))





def _log_overtaking(rec: rr.RecordingStream, result: OvertakingResult) -> None:
    cfg = result.config
    dt = cfg.control_dt_s
    s_hi = max(200.0, max(float(r.s_m.max()) for r in result.runs.values()) + 20.0)
    edges = (-LANE_WIDTH_M / 2, 1.5 * LANE_WIDTH_M)
    rec.log("/road/lane_lines", rr.LineStrips2D([[[0.0, LANE_WIDTH_M / 2], [s_hi, LANE_WIDTH_M / 2]]],
                                                colors=[(150, 150, 150)], radii=0.05, draw_order=5.0), static=True)
    rec.log("/road/edges", rr.LineStrips2D([[[0.0, d], [s_hi, d]] for d in edges], colors=[(20, 20, 20)],
                                           radii=0.08, draw_order=5.0), static=True)
    starts = result.interval_start_s
    p_idx = _indexes(starts, dt)
    for policy, run in result.runs.items():
        base = f"/runs/{policy}"
        colour = _POLICY_COLOURS.get(policy, _EGO_COLOUR)
        idx = _indexes(run.times_s, dt)
        sd = np.column_stack([run.s_m, run.d_m])
        rec.log(f"{base}/ego", rr.Boxes2D.from_fields(half_sizes=[[cfg.ego_length_m / 2, cfg.ego_width_m / 2]],
                                                      colors=[colour], labels=[policy], draw_order=50.0), static=True)
        rec.send_columns(f"{base}/ego", idx, rr.Boxes2D.columns(centers=sd))
        _growing_strips(rec, f"{base}/path", run.times_s, sd, round(cfg.tau_env_s / dt), dt, colour)
        for name, values, unit in (("s_m", run.s_m, "s [m]"), ("d_m", run.d_m, "d [m]"),
                                   ("speed_mps", run.speed_mps, "speed [m/s]")):
            _scalars(rec, f"{base}/series/{name}", idx, values, f"{policy} {unit}", colour)
        _scalars(rec, f"{base}/series/p_collision_sum", p_idx, run.p_collision_sum, f"{policy} P(collision)", colour)
        for k, participant in enumerate(result.participants):
            _scalars(rec, f"{base}/series/p_collision/{participant}", p_idx, run.p_collision[k],
                     f"{policy} P(collision with {participant})", colour)
    entries = []
    for e in result.events:
        text = f"{e.kind}: {e.cause} (lane {e.lane}"
        text += f", plan ends '{e.plan_end}', expected cost {e.expected_cost:.4g})" if e.plan_end is not None else ")"
        if e.check is not None:
            c = e.check
            text += (f"; check of lane {c.lane}: largest conflict p = {c.p_conflict:.3g} at t = {c.time_s:.2f} s, "
                     f"s = {c.s_m:.1f} m, d = {c.d_m:.2f} m")
        if e.rejected is not None:
            r = e.rejected
            text += (f"; rejected lane {r.lane}: conflict p = {r.p_conflict:.3g} at t = {r.time_s:.2f} s, "
                     f"s = {r.s_m:.1f} m, d = {r.d_m:.2f} m")
        entries.append((e.time_s, _LEVEL.get(e.kind, "INFO"), text))
    _text_log(rec, "/runs/planner/events", entries, dt)
    if not result.events:
        return
    e_idx = _indexes(np.array([e.time_s for e in result.events]), dt)
    for entity, colour in (("check", _PLAN_COLOUR), ("rejected", _WITNESS_COLOUR)):
        found = [w for w in (getattr(e, entity) for e in result.events) if w is not None]
        rec.log(f"/runs/planner/{entity}", rr.Points2D.from_fields(colors=[colour], radii=0.5, draw_order=45.0),
                static=True)
        rec.send_columns(f"/runs/planner/{entity}", e_idx, rr.Points2D.columns(
            positions=np.array([(w.s_m, w.d_m) for w in found]).reshape(-1, 2),
            labels=[f"lane {w.lane}: p = {w.p_conflict:.3g} at t = {w.time_s:.2f} s" for w in found],
        ).partition([int(getattr(e, entity) is not None) for e in result.events]))


def overtaking_blueprint(result: OvertakingResult) -> rrb.Blueprint:
    """Default layout of an Example 2 recording.

    Top: the road in ``(s, d)`` with every policy's ego and path. Middle: collision
    probability per interval and lateral offset of every policy. Bottom: the planner's
    updates.
    """
    policies = [p for p in POLICIES if p in result.runs]
    road = rrb.Spatial2DView(name="road (s, d) [m]", origin="/", contents=["/road/**", "/runs/**"],
                             visual_bounds=rrb.VisualBounds2D(x_range=[-5.0, 205.0], y_range=[-20.0, 25.0]))
    p_col = rrb.TimeSeriesView(name="collision probability per interval",
                               contents=[f"/runs/{p}/series/p_collision_sum" for p in policies])
    lateral = rrb.TimeSeriesView(name="lateral offset d [m]", contents=[f"/runs/{p}/series/d_m" for p in policies])
    return rrb.Blueprint(
        rrb.Vertical(road, rrb.Horizontal(p_col, lateral),
                     rrb.Horizontal(rrb.TextLogView(name="planner events", origin="/runs/planner/events"),
                                    rrb.TextDocumentView(name="scenario", origin="/scenario"), column_shares=[3, 1]),
                     row_shares=[2, 2, 1]),
        collapse_panels=False)
