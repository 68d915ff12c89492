"""Rerun recordings (``.rrd``) of Example 1 and Example 2 runs, for replay in the Rerun viewer.

:func:`write_recording` consumes result objects only (it never runs the pipeline) and
writes one file atomically. Long series go through Rerun's columnar ``send_columns``.

Timelines
---------
``sim_time``
    Simulation time [s] (a duration).
``step``
    Integration step index: ``round(t / dt_s)`` of Example 1's ``HighwaySettings.dt_s``,
    ``round(t / control_dt_s)`` of Example 2's ``OvertakingConfig.control_dt_s``.

Entities, Example 1 (:class:`~rapq_verify.kinds.HighwayResult`)
----------------------------------------------------------------
``/road/lane_lines``, ``/road/edges``
    Static line strips: the boundaries between the lanes and the road edges.
``/runs/{mode}/seed_{N}/...`` for every run of each mode:

``ego``, ``ego/heading``, ``traffic``
    The ego's body (``EGO_LENGTH_M`` x ``EGO_WIDTH_M``, axis-aligned) with an arrow of
    one body length along its heading, and the actual vehicles, as boxes at every
    integration step (centres; sizes, colours and labels are static).
``tracked``
    The executed (LQR-tracked) path from the start, one strip per environment period.
``plan/waypoints``, ``plan/path``
    At each plan time: the plan's centre line at every column from the ego on (the
    reference handed to the tracker, sampled) as points and as a strip.
``grid/safety``
    At each plan time: the safety map of the local MDP the planner solved (as recorded
    in its :class:`~rapq_verify.pipeline.PlanRecord`), as a segmentation image of safety-state codes
    (:attr:`~rapq_verify.safety.SafetyState.code`; the root annotation context names and
    colours them) placed on the ego-centred grid by the entity's transform.
``grid/occupancy``, ``grid/occupancy/p``
    At each plan time: the RAU's occupancy probability of every cell of the grid's
    space-time diagonal (cell ``(row, c)`` during interval ``c``: the probabilities the
    plan's safety states are read from), as an RGBA image (red, opacity growing with
    ``p``, transparent at or below ``p_negligible``) and as the exact single-channel
    ``float32`` image ``(rows, cols)``.
``occupancy_now``
    At each environment update: the RAU's occupancy probability of the cells during the
    current interval (where the traffic is now, with its uncertainty), as an RGBA image.
``rh``
    At each environment update: the boxes of the high-risk set :math:`R_h` that are valid
    during the next environment period (colour by collision probability).
``fcu/witness_cells``, ``fcu/witness_ego``
    At each FCU check: the :math:`R_h` box and the ego position of every witness (nominal
    footprint, reach tube) of an infeasible check; empty when the check was feasible.
``fcu/reach_tube``
    At each FCU check: the boxes of the tracked vehicle's reach tube over the FCU horizon
    that the check compared with :math:`R_h` (body hull over the tube's states).
``series/y_m``, ``series/yaw_rad``, ``series/speed_mps``
    The ego's lateral position, heading and speed at every step.
``series/p_violation``, ``series/p_violation_tube``
    The FCU's largest collision probability of an overlap with :math:`R_h` per check.
``events``
    Text log: the automaton's transitions (``env`` as DEBUG, ``pl`` as INFO, ``rpl`` as
    WARN) with their causes, every infeasible FCU check with its witness (WARN), the
    plans (solver, status, how the path ends) and a collision (ERROR).

``/bands/{mode}/y_mean_m``, ``y_q10_m``, ``y_q90_m`` hold the runs' mean lateral position
and its [10 %, 90 %] band.

The state of the traffic at an instant is read back from the run: the positions from
``traffic_x_m``/``traffic_y_m`` and each vehicle's speed from the forward difference of
its positions (exact: the pipeline moves the traffic at constant speed between
environment updates). The last sample has no forward difference, so no map, occupancy or
:math:`R_h` is recorded there. Each full :math:`R_h` rebuilt (at plan times and at
infeasible FCU checks) is checked against the box count the FCU recorded; a mismatch (the
runs were made with another scenario than ``highway``) raises
:class:`~rapq_verify.errors.ConfigError`. The reach tube is not recorded (the FCU keeps
its verdicts, not the tube; rebuilding it needs each plan's tracking reference).

Entities, Example 2 (:class:`~rapq_verify.overtaking.OvertakingResult`)
-----------------------------------------------------------------------
Coordinates are the ego lane's ``(s, d)``: progress and lateral offset (left positive).

``/road/lane_lines``, ``/road/edges``
    The line between the ego lane and the overtaking lane, and the road's edges.
``/runs/{policy}/ego``, ``/runs/{policy}/path``
    The ego's body at every control step and its path so far (``policy`` in
    ``planner``, ``always_overtake``, ``never_overtake``).
``/runs/{policy}/series/s_m``, ``d_m``, ``speed_mps``
    Progress, lateral offset and speed at every control step.
``/runs/{policy}/series/p_collision_sum``, ``series/p_collision/{participant}``
    Collision probability per evaluation interval (logged at the interval's start),
    summed over the participants and per participant.
``/runs/planner/events``, ``/runs/planner/check``, ``/runs/planner/rejected``
    The planner's updates (``env``/``pl``/``rpl``) with causes and feasibility-check
    witnesses, and at each update the worst instant ``(s, d)`` of the check of the
    manoeuvre taken and of a rejected one as points (none when there is none).

Both examples log ``/scenario`` (a static Markdown document: the scenario, its file, the
settings and seeds) and a default blueprint (:func:`highway_blueprint`,
:func:`overtaking_blueprint`). The 2D views show ``y`` (``d``) upwards as in the paper's
figures: ``/road`` and ``/runs`` carry a static transform that mirrors ``y``.
"""

from __future__ import annotations

import errno
import os
import subprocess
import uuid
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path
from types import MappingProxyType

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun.error_utils import RerunWarning

import hybrid

from . import palette
from ._atomic import free_bytes, install_file
from .errors import ConfigError
from .highway import HighwayScenario, paper_highway
from .kinds import HighwayResult, kind_of
from .mdp import GridSpec
from .overtaking import LANE_WIDTH_M, POLICIES, OvertakingResult
from .pipeline import HighwayRun, RauRecord
from .safety import SafetyState
from .scenario_files import ScenarioFile

__all__ = ["verify_rrd", "RRD_FOOTER_MAGIC", "EGO_LENGTH_M", "EGO_WIDTH_M", "SAFETY_COLOURS", "RecordingParts", "highway_blueprint",
           "highway_recording", "overtaking_blueprint", "overtaking_recording", "run_path", "write_recording"]

EGO_LENGTH_M = hybrid.EGO_LENGTH_M
"""Ego body length [m] (the pipeline's default, :func:`~rapq_verify.pipeline.run_highway`)."""
EGO_WIDTH_M = hybrid.EGO_WIDTH_M
"""Ego body width [m] (the pipeline's default)."""

_ALPHA = {SafetyState.UN: 200, SafetyState.SA: 90, SafetyState.HR: 180, SafetyState.LR: 150, SafetyState.TG: 170,
          SafetyState.CP: 200}
SAFETY_COLOURS: Mapping[SafetyState, tuple[int, int, int, int]] = MappingProxyType({
    s: palette.rgba(palette.SAFETY[s.value], _ALPHA[s]) for s in SafetyState})
"""RGBA colour of each safety state in ``grid/safety`` (:mod:`rapq_verify.palette`, as in the reports)."""

_EGO_COLOUR = palette.rgba(palette.EGO)
_TRAFFIC_COLOUR = palette.rgba(palette.TRAFFIC)
_PLAN_COLOUR = palette.rgba(palette.PLAN)
_TRACKED_COLOUR = palette.rgba(palette.EGO)
_WITNESS_COLOUR = palette.rgba(palette.FCU_WITNESS)
_TUBE_COLOUR = palette.rgba(palette.MODULE["rau"], 160)
_POLICY_COLOURS = {name: palette.rgba(colour) for name, colour in palette.POLICY.items()}
_MODE_COLOURS = {name: palette.rgba(colour) for name, colour in palette.VARIANT.items()}
_LEVEL = {"env": "DEBUG", "pl": "INFO", "rpl": "WARN"}
_MIRROR_Y = rr.Transform3D(scale=[1.0, -1.0, 1.0])


def run_path(mode: str, seed: int) -> str:
    """Entity path of one Example 1 run: ``/runs/{mode}/seed_{seed}``."""
    return f"/runs/{mode}/seed_{int(seed)}"


def write_recording(path: str | os.PathLike, scenario_file: str | os.PathLike | None,
                    results: object, *, highway: HighwayScenario | None = None) -> None:
    """Write a Rerun recording of Example 1 or Example 2 results to ``path``, atomically.

    The recording goes to a temporary file in ``path``'s directory, which is read back and
    checked (:func:`verify_rrd`: its footer, and ``rerun rrd verify``) and then replaces
    ``path`` (:func:`os.replace`); on any exception, a failed check included, the
    temporary file is removed and ``path`` is left as it was. See the module docstring for the layout.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.rrd`` file to write; its directory must exist.
    scenario_file : ScenarioFile, str, os.PathLike or None
        The scenario the results come from: a loaded
        :class:`~rapq_verify.scenario_files.ScenarioFile` (recorded by its ``name``, its
        ``highway`` the default of ``highway``) or a file path (recorded by its stem); the
        file's text is embedded in ``/scenario`` when it is a readable file. ``None``: the
        scenario is named ``"highway"`` or ``"overtaking"`` after the results.
    results : HighwayResult or OvertakingResult
        A scenario's result; its kind (:func:`rapq_verify.kinds.kind_of`) gives the
        layout, the scenario document's lines and the entities (:class:`RecordingParts`).
    highway : HighwayScenario or None
        Example 1's scenario (grid, vehicle bodies, goal and edge rows) the runs were made
        with; ``None``: the ``ScenarioFile``'s, else :func:`~rapq_verify.highway.paper_highway`.

    Raises
    ------
    ConfigError
        ``results`` is not a scenario's result, ``path`` is a directory or its directory is missing,
        the runs do not match ``highway``, or the environment variable ``RERUN=off``
        disables Rerun.
    """
    kind = kind_of(results)
    target = Path(os.fspath(path))
    if target.is_dir():
        raise ConfigError("path", str(target), "a file path, not a directory")
    if not target.parent.is_dir():
        raise ConfigError("path", str(target), "a path in an existing directory")
    parts = kind.recording(results, scenario_file, highway)
    if isinstance(scenario_file, ScenarioFile):
        name = scenario_file.name
    else:
        name = Path(os.fspath(scenario_file)).stem if scenario_file is not None else kind.name
    tmp = target.parent / f".{target.name}.{uuid.uuid4().hex}.tmp"
    rec = rr.RecordingStream("rapq-verify", recording_id=f"{name}-{uuid.uuid4().hex[:12]}")
    if not rec.is_enabled():
        raise ConfigError("RERUN", os.environ.get("RERUN"), "Rerun logging enabled (unset RERUN=off) to write a recording")
    try:
        with warnings.catch_warnings():
            # rerun reports bad data as a warning and drops it: an error here instead
            warnings.simplefilter("error", RerunWarning)
            rec.save(tmp, default_blueprint=parts.blueprint)
            rec.send_recording_name(name)
            rec.log("/scenario", rr.TextDocument(_scenario_text(name, scenario_file, kind.title, parts.description),
                                                 media_type="text/markdown"), static=True)
            rec.log("/road", _MIRROR_Y, static=True)
            rec.log("/runs", _MIRROR_Y, static=True)
            parts.log(rec)
            try:
                rec.flush()
                rec.disconnect()
            except RuntimeError as err:          # the file sink failed (its thread stopped on a write error)
                raise _sink_error(err, target) from None
        verify_rrd(tmp, target)
        install_file(target, tmp)
    except BaseException:
        rec.disconnect()
        tmp.unlink(missing_ok=True)
        raise


#: A complete ``.rrd`` file ends with its footer: this magic and a 4-byte version.
RRD_FOOTER_MAGIC = b"RRF2FOOT"
_FOOTER_TAIL = len(RRD_FOOTER_MAGIC) + 4
#: How long ``rerun rrd verify`` may take.
VERIFY_TIMEOUT_S = 120.0


def verify_rrd(path: str | os.PathLike, named_as: str | os.PathLike | None = None) -> None:
    """Check that the recording at ``path`` is complete and loads: its footer is there and
    ``rerun rrd verify`` (the CLI of the installed Rerun) accepts it.

    Rerun's file sink logs a write error (a full disk) and carries on, leaving a truncated
    file; this is how such a file is caught before it is installed.

    Raises
    ------
    OSError
        The file is truncated, or Rerun cannot load it (``ENOSPC``-like faults show here);
        the error names ``named_as`` (default ``path``).
    """
    path = Path(os.fspath(path))
    shown = os.fspath(named_as if named_as is not None else path)
    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            fh.seek(max(size - _FOOTER_TAIL, 0))
            tail = fh.read()
    except OSError as err:
        raise OSError(err.errno, f"the recording could not be read back ({err.strerror or err})", shown) from None
    if tail[:len(RRD_FOOTER_MAGIC)] != RRD_FOOTER_MAGIC or len(tail) != _FOOTER_TAIL:
        raise OSError(errno.EIO, f"the recording was not written completely ({size} bytes, no RRD footer; "
                                 "is the disk full?)", shown)
    binary = _rerun_binary()
    if binary is None:
        return
    try:
        done = subprocess.run([binary, "rrd", "verify", os.fspath(path)], capture_output=True, text=True,
                              timeout=VERIFY_TIMEOUT_S, env={**os.environ, "RERUN_ANALYTICS": "0"})
    except (OSError, subprocess.TimeoutExpired) as err:
        raise OSError(errno.EIO, f"'rerun rrd verify' could not check the recording ({err})", shown) from None
    if done.returncode != 0:
        lines = [line.strip() for line in (done.stderr + done.stdout).splitlines() if line.strip()]
        why = next((line for line in lines if path.name in line), lines[-1] if lines else "rejected")
        raise OSError(errno.EIO, f"'rerun rrd verify' rejects the recording ({why})", shown)


def _sink_error(err: RuntimeError, target: Path) -> OSError:
    """The OSError of a failed Rerun file sink: ``ENOSPC`` when the disk is (nearly) full, else ``EIO``."""
    free = free_bytes(target.parent)
    full = free is not None and free < _FULL_BYTES
    code = errno.ENOSPC if full else errno.EIO
    reason = os.strerror(code) + f" (Rerun's file sink: {' '.join(str(err).split())[:120]})"
    return OSError(code, reason, str(target))


#: Less free space than this after a failed sink counts as a full disk.
_FULL_BYTES = 4 * 1024 ** 2


def _rerun_binary() -> str | None:
    """The ``rerun`` executable shipped with the installed rerun-sdk, if there is one."""
    try:
        import rerun_cli
    except ImportError:  # pragma: no cover - rerun-sdk ships it
        return None
    binary = Path(rerun_cli.__file__).parent / "rerun"
    return str(binary) if binary.is_file() and os.access(binary, os.X_OK) else None


@dataclass(frozen=True, slots=True)
class RecordingParts:
    """A kind's part of a recording (:attr:`rapq_verify.kinds.ScenarioKind.recording`).

    ``blueprint`` is the default layout, ``description`` the Markdown lines of the scenario
    document after the file's text, ``log(rec)`` logs every entity.
    """

    blueprint: rrb.Blueprint
    description: tuple[str, ...]
    log: Callable[[rr.RecordingStream], None]


def highway_recording(result: HighwayResult, scenario_file: object,
                      highway: HighwayScenario | None) -> RecordingParts:
    """Example 1's part of :func:`write_recording` (``highway``: the runs' scenario, else the file's or the paper's)."""
    if highway is None and isinstance(scenario_file, ScenarioFile) and scenario_file.highway is not None:
        highway = scenario_file.highway
    scenario = paper_highway() if highway is None else highway
    if not isinstance(scenario, HighwayScenario):
        raise ConfigError("highway", scenario, "a HighwayScenario")
    lines: list[str] = []
    for mode, runs in result.variants.items():
        lines += [f"## {mode}", "", f"- seeds: {', '.join(str(r.seed) for r in runs.runs)}",
                  f"- collisions: {sum(r.collided for r in runs.runs)} of {len(runs.runs)}",
                  f"- settings: `{runs.runs[0].settings}`", ""]
    return RecordingParts(highway_blueprint(result, scenario), tuple(lines),
                          lambda rec: _log_highway(rec, result, scenario))


def overtaking_recording(result: OvertakingResult, _scenario_file: object, _highway: object) -> RecordingParts:
    """Example 2's part of :func:`write_recording`."""
    lines = (f"- participants: {', '.join(result.participants)}",
             *(f"- {p}: largest collision probability per interval {result.runs[p].max_p_collision:.3g}, "
               f"progress {result.runs[p].progress_m:.1f} m" for p in result.runs),
             f"- config: `{result.config}`", "")
    return RecordingParts(overtaking_blueprint(result), lines, lambda rec: _log_overtaking(rec, result))


def _scenario_text(name: str, scenario_file: str | os.PathLike | None, title: str,
                   description: tuple[str, ...]) -> str:
    lines = [f"# Scenario `{name}` ({title})", ""]
    if scenario_file is not None:
        file = Path(os.fspath(scenario_file))
        lines += [f"Scenario file: `{file}`", ""]
        if file.is_file():
            lines += ["```toml", file.read_text(encoding="utf-8").rstrip(), "```", ""]
    return "\n".join(lines + list(description))


def _indexes(time_s: np.ndarray, dt_s: float) -> list[rr.TimeColumn]:
    t = np.asarray(time_s, dtype=float)
    return [rr.TimeColumn("sim_time", duration=t),
            rr.TimeColumn("step", sequence=np.rint(t / dt_s).astype(np.int64))]


def _annotation_context() -> rr.AnnotationContext:
    return rr.AnnotationContext([rr.ClassDescription(info=rr.AnnotationInfo(id=s.code, label=s.value,
                                                                            color=SAFETY_COLOURS[s]))
                                 for s in SafetyState])


def _scalars(rec: rr.RecordingStream, entity: str, indexes: list[rr.TimeColumn], values: np.ndarray,
             name: str, colour: tuple[int, int, int, int]) -> None:
    rec.log(entity, rr.SeriesLines(names=name, colors=[colour]), static=True)
    rec.send_columns(entity, indexes, rr.Scalars.columns(scalars=np.asarray(values, dtype=float)))


def _text_log(rec: rr.RecordingStream, entity: str, entries: list[tuple[float, str, str]], dt_s: float) -> None:
    if not entries:
        return
    entries = sorted(entries, key=lambda e: e[0])
    rec.send_columns(entity, _indexes(np.array([e[0] for e in entries]), dt_s),
                     rr.TextLog.columns(text=[e[2] for e in entries], level=[e[1] for e in entries]))


def _growing_strips(rec: rr.RecordingStream, entity: str, time_s: np.ndarray, xy: np.ndarray, every: int,
                    dt_s: float, colour: tuple[int, int, int, int]) -> None:
    """The path from the start up to every ``every``-th sample (and the last), one strip per row."""
    ends = np.unique(np.append(np.arange(0, time_s.size, max(1, every)), time_s.size - 1))
    rec.log(entity, rr.LineStrips2D.from_fields(colors=[colour], radii=0.15, draw_order=30.0), static=True)
    rec.send_columns(entity, _indexes(time_s[ends], dt_s),
                     rr.LineStrips2D.columns(strips=[xy[: i + 1] for i in ends]))


def _p_colours(p: np.ndarray, p_transparent: float) -> np.ndarray:
    """Red with opacity growing with the probability ``p``, transparent at or below ``p_transparent`` (RGBA)."""
    p = np.asarray(p, dtype=float)
    rgba = np.empty(p.shape + (4,), dtype=np.uint8)
    rgba[..., 0], rgba[..., 1], rgba[..., 2] = 215, 25, 25
    rgba[..., 3] = np.where(p > p_transparent, np.rint(40 + 215 * np.clip(p, 0.0, 1.0)), 0).astype(np.uint8)
    return rgba


def _grid_transforms(rec: rr.RecordingStream, entity: str, indexes: list[rr.TimeColumn], x_min_m: np.ndarray,
                     grid: GridSpec) -> None:
    """Place pixel ``(row, col)`` of the entity's images on cell ``(row, col)`` of the ego-centred grid."""
    n = x_min_m.size
    rec.send_columns(entity, indexes, rr.Transform3D.columns(
        translation=np.column_stack([x_min_m, np.full(n, grid.y_min_m), np.zeros(n)]),
        scale=np.tile([grid.cell_length_m, grid.cell_width_m, 1.0], (n, 1))))


def _images(rec: rr.RecordingStream, entity: str, indexes: list[rr.TimeColumn],
            archetype: type[rr.Image | rr.SegmentationImage], images: list[np.ndarray], color_model: str | None,
            opacity: float | None = None, draw_order: float | None = None) -> None:
    """One image per time: raw buffers and one format (columns), opacity and draw order static."""
    h, w = images[0].shape[:2]
    datatype = "U8" if images[0].dtype == np.uint8 else "F32"
    fmt = rr.components.ImageFormat(w, h, color_model=color_model, channel_datatype=datatype)
    rec.log(entity, archetype.from_fields(opacity=opacity, draw_order=draw_order), static=True)
    rec.send_columns(entity, indexes, archetype.columns(buffer=[np.ascontiguousarray(i).tobytes() for i in images],
                                                        format=[fmt] * len(images)))


# ---------------------------------------------------------------------------------------------------- Example 1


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
    rec.log(f"{base}/ego", rr.Boxes2D.from_fields(half_sizes=[[EGO_LENGTH_M / 2, EGO_WIDTH_M / 2]], colors=[_EGO_COLOUR],
                                                  labels=["ego"], draw_order=50.0), static=True)
    rec.send_columns(f"{base}/ego", idx, rr.Boxes2D.columns(centers=xy))
    rec.log(f"{base}/ego/heading", rr.Arrows2D.from_fields(colors=[_EGO_COLOUR], radii=0.12, draw_order=51.0),
            static=True)
    rec.send_columns(f"{base}/ego/heading", idx, rr.Arrows2D.columns(
        origins=xy, vectors=EGO_LENGTH_M * np.column_stack([np.cos(run.yaw_rad), np.sin(run.yaw_rad)])))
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
    if all(f.tube is not None for f in run.fcu):
        _scalars(rec, f"{base}/series/p_violation_tube", idx, [f.tube.p_violation for f in run.fcu],
                 f"{base[6:]} FCU p (reach tube)", (120, 0, 80, 255))
    cells, halves, egos, labels, counts = [], [], [], [], []
    for f in run.fcu:
        n = 0
        risk = None if f.feasible else _rau_at(run, f.time_s).risk
        for which, res in (("footprint", f.nominal), ("reach tube", f.tube)):
            if res is None or res.witness is None:
                continue
            w = res.witness
            if risk is not None:
                b = w.box_index
                cells.append(((risk.x_min_m[b] + risk.x_max_m[b]) / 2, (risk.y_min_m[b] + risk.y_max_m[b]) / 2))
                halves.append(((risk.x_max_m[b] - risk.x_min_m[b]) / 2, (risk.y_max_m[b] - risk.y_min_m[b]) / 2))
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
    first grid length of the road (``scenario``'s grid; ``None``: the paper's).
    """
    runs = [(mode, r) for mode, variant in result.variants.items() for r in variant.runs]
    grid = (paper_highway() if scenario is None else scenario).grid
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


# ---------------------------------------------------------------------------------------------------- Example 2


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
