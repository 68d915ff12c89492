"""The highway-env part of a recording (:func:`highway_env_recording`).

Entities, per episode ``/episodes/seed_N`` (road frame: ``x`` along the road, ``y`` to the
left; time ``sim_time`` is the env's time, ``step`` the decision):

* ``ego``: the ego's box at every decision; ``path``: its path so far;
* ``vehicles``: the other vehicles observed at every decision (boxes);
* ``flags``: the monitor's flags (a text log with the witness) and ``flag_boxes``: the
  offending high-risk box of each flag, at its decision;
* ``series/speed_mps`` and ``series/lane``: the ego's speed and lane.

``/road/lanes`` holds the lane centres of the first episode's lanes over its extent.
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..highway_env import Episode, HighwayEnvResult
from ..recording import (_EGO_COLOUR, _TRAFFIC_COLOUR, _WITNESS_COLOUR, RecordingParts, _growing_strips, _indexes,
                         _scalars, _text_log)

__all__ = ["highway_env_recording"]

_EGO_SIZE_M = (5.0, 2.0)          # highway-env's Vehicle.LENGTH, Vehicle.WIDTH


def highway_env_recording(result: HighwayEnvResult, _scenario_file: object = None) -> RecordingParts:
    """The highway-env part of :func:`~rapq_verify.recording.write_recording`.

    Parameters
    ----------
    result : HighwayEnvResult
    _scenario_file : object
        Unused (everything is the result's).
    """
    cfg = result.config
    lines = (f"- {cfg.policy} (alpha {cfg.alpha:g}) in {cfg.env_id}, {cfg.lanes_count} lanes, "
             f"{cfg.vehicles_count} vehicles, density {cfg.vehicles_density:g}",
             *(f"- seed {e.seed}: {f'crash at {e.crash_time_s:.1f} s' if e.crash_time_s is not None else 'no crash'}, "
               f"{len(e.flags)} flags, high-risk exposure {e.exposure_s:.1f} s" for e in result.episodes), "")
    return RecordingParts(_blueprint(result), lines, lambda rec: _log(rec, result))


def _log(rec: rr.RecordingStream, result: HighwayEnvResult) -> None:
    dt = 1.0 / result.config.policy_frequency_hz
    for e in result.episodes:
        _log_episode(rec, e, dt)


def _log_episode(rec: rr.RecordingStream, e: Episode, dt: float) -> None:
    base = f"/episodes/seed_{e.seed}"
    tr = e.trace
    t = np.asarray(tr["t_s"], dtype=float)
    idx = _indexes(t, dt)
    xy = np.column_stack([np.asarray(tr["x_m"], dtype=float), np.asarray(tr["y_m"], dtype=float)])
    rec.log(f"{base}/ego", rr.Boxes2D.from_fields(half_sizes=[[_EGO_SIZE_M[0] / 2, _EGO_SIZE_M[1] / 2]],
                                                  colors=[_EGO_COLOUR], labels=[f"ego, seed {e.seed}"],
                                                  draw_order=50.0), static=True)
    rec.send_columns(f"{base}/ego", idx, rr.Boxes2D.columns(centers=xy))
    _growing_strips(rec, f"{base}/path", t, xy, 1, dt, _EGO_COLOUR)
    vehicles = tr.get("vehicles") or [[] for _ in t]
    counts = [len(v) for v in vehicles]
    flat = np.array([row for step in vehicles for row in step], dtype=float).reshape(-1, 5)
    rec.log(f"{base}/vehicles", rr.Boxes2D.from_fields(colors=[_TRAFFIC_COLOUR], draw_order=40.0), static=True)
    rec.send_columns(f"{base}/vehicles", idx, rr.Boxes2D.columns(
        centers=flat[:, :2], half_sizes=flat[:, 3:5] / 2).partition(counts))
    _scalars(rec, f"{base}/series/speed_mps", idx, np.asarray(tr["speed_mps"], dtype=float),
             f"seed {e.seed} speed [m/s]", _EGO_COLOUR)
    _scalars(rec, f"{base}/series/lane", idx, np.asarray(tr["lane"], dtype=float), f"seed {e.seed} lane",
             _EGO_COLOUR)
    entries = [(f.time_s, "WARN", f"flag: the intended motion meets a high-risk box (p = {f.p_collision:.3g}) at "
                                  f"t = {f.witness_time_s:.2f} s, ego at ({f.ego_xy_m[0]:.1f}, {f.ego_xy_m[1]:.1f}) m; "
                                  f"box x [{f.box_m[0]:.1f}, {f.box_m[1]:.1f}] y [{f.box_m[2]:.1f}, {f.box_m[3]:.1f}] m")
               for f in e.flags]
    if e.crashed and e.crash_time_s is not None:
        entries.append((e.crash_time_s, "ERROR", f"crash (highway-env's collision check) at {e.crash_time_s:.1f} s"))
    _text_log(rec, f"{base}/flags", entries, dt)
    if e.flags:
        boxes = np.array([f.box_m for f in e.flags], dtype=float)
        rec.log(f"{base}/flag_boxes", rr.Boxes2D.from_fields(colors=[_WITNESS_COLOUR], draw_order=45.0), static=True)
        rec.send_columns(f"{base}/flag_boxes", _indexes(np.array([f.time_s for f in e.flags]), dt),
                         rr.Boxes2D.columns(centers=(boxes[:, [0, 2]] + boxes[:, [1, 3]]) / 2,
                                            half_sizes=(boxes[:, [1, 3]] - boxes[:, [0, 2]]) / 2))


def _blueprint(result: HighwayEnvResult) -> rrb.Blueprint:
    seeds = [e.seed for e in result.episodes]
    road = rrb.Spatial2DView(name="road (x, y) [m]", origin="/", contents=["/episodes/**"])
    speed = rrb.TimeSeriesView(name="ego speed [m/s]", contents=[f"/episodes/seed_{s}/series/speed_mps" for s in seeds])
    return rrb.Blueprint(
        rrb.Vertical(road, rrb.Horizontal(speed, rrb.TextLogView(name="monitor flags", origin="/episodes")),
                     rrb.TextDocumentView(name="scenario", origin="/scenario"), row_shares=[3, 2, 1]),
        collapse_panels=False)
