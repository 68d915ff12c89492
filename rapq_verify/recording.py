"""Rerun recordings (``.rrd``) of scenario runs, for replay in the Rerun viewer.

:func:`write_recording` consumes result objects only (it never runs the pipeline) and
writes one file atomically. Long series go through Rerun's columnar ``send_columns``.
What is logged is the scenario kind's (:attr:`rapq_verify.kinds.ScenarioKind.recording`,
a :class:`RecordingParts`); the layouts of the shipped kinds follow (their parts live in
:mod:`rapq_verify.plugins._highway_recording` and :mod:`rapq_verify.plugins._overtaking_recording`).

Timelines
---------
``sim_time``
    Simulation time [s] (a duration).
``step``
    Integration step index: ``round(t / dt_s)`` of Example 1's ``HighwaySettings.dt_s``,
    ``round(t / control_dt_s)`` of Example 2's ``OvertakingConfig.control_dt_s``.

Entities, Example 1 (:class:`~rapq_verify.plugins.highway.HighwayResult`)
----------------------------------------------------------------
``/road/lane_lines``, ``/road/edges``
    Static line strips: the boundaries between the lanes and the road edges.
``/runs/{mode}/seed_{N}/...`` for every run of each mode:

``ego``, ``ego/heading``, ``traffic``
    The ego's body (the road's ``ego_length_m`` x ``ego_width_m``, axis-aligned) with an arrow of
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
from pathlib import Path
from types import MappingProxyType
from typing import Literal

import numpy as np
import rerun as rr
from numpy.typing import ArrayLike
import rerun.blueprint as rrb
from rerun.error_utils import RerunWarning

from . import palette
from ._atomic import free_bytes, install_file
from .errors import ConfigError
from .kinds import kind_of
from .mdp import GridSpec
from .safety import SafetyState
from .scenario_files import ScenarioFile

__all__ = ["verify_rrd", "RRD_FOOTER_MAGIC", "SAFETY_COLOURS", "RecordingParts", "run_path", "write_recording"]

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


def write_recording(path: str | os.PathLike, scenario_file: str | os.PathLike | None, results: object) -> None:
    """Write a Rerun recording of a scenario's results to ``path``, atomically.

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
        :class:`~rapq_verify.scenario_files.ScenarioFile` (recorded by its ``name``) or a
        file path (recorded by its stem); the file's text is embedded in ``/scenario`` when
        it is a readable file. ``None``: the scenario is named after the results' kind.
    results : object
        A scenario's result; its kind (:func:`rapq_verify.kinds.kind_of`) gives the
        layout, the scenario document's lines and the entities (:class:`RecordingParts`),
        all read from the result (e.g. Example 1's road from ``result.scenario``).

    Raises
    ------
    ConfigError
        ``results`` is not a scenario's result, ``path`` is a directory or its directory is missing,
        the runs do not match the road they carry, or the environment variable ``RERUN=off``
        disables Rerun.
    """
    kind = kind_of(results)
    target = Path(os.fspath(path))
    if target.is_dir():
        raise ConfigError("path", str(target), "a file path, not a directory")
    if not target.parent.is_dir():
        raise ConfigError("path", str(target), "a path in an existing directory")
    parts = kind.recording(results, scenario_file)
    if isinstance(scenario_file, ScenarioFile):
        name = scenario_file.name
    else:
        name = Path(os.fspath(scenario_file)).stem if scenario_file is not None else kind.name
    tmp = target.parent / f".{target.name}.{uuid.uuid4().hex}.tmp"
    rec = rr.RecordingStream("rapq-verify", recording_id=f"{name}-{uuid.uuid4().hex[:12]}")
    if not rr.is_enabled(rec):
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
        import rerun_cli  # type: ignore[import-untyped]  # no py.typed in rerun-sdk's CLI; only __file__ is read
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


def _scalars(rec: rr.RecordingStream, entity: str, indexes: list[rr.TimeColumn], values: ArrayLike,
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
            archetype: type[rr.Image | rr.SegmentationImage], images: list[np.ndarray],
            color_model: Literal["L", "RGB", "RGBA"] | None,
            opacity: float | None = None, draw_order: float | None = None) -> None:
    """One image per time: raw buffers and one format (columns), opacity and draw order static."""
    h, w = images[0].shape[:2]
    datatype: Literal["U8", "F32"] = "U8" if images[0].dtype == np.uint8 else "F32"
    fmt = rr.components.ImageFormat(w, h, color_model=color_model, channel_datatype=datatype)
    rec.log(entity, archetype.from_fields(opacity=opacity, draw_order=draw_order), static=True)
    rec.send_columns(entity, indexes, archetype.columns(buffer=[np.ascontiguousarray(i).tobytes() for i in images],
                                                        format=[fmt] * len(images)))
