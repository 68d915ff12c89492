"""The ``lane_closure`` plug-in: a closed lane segment ahead on Example 1's 3-lane highway
(``scenarios/lane_closure.toml``).

A stretch of one lane (``[closure]``: the lane's centre ``lane_y_m``, where the stretch
starts, ``start_x_m``, its ``length_m`` and the barrier's ``width_m``) is closed by a
static barrier. The risk assessment sees the barrier as it sees a parked vehicle, so the
cells it covers become high risk (``hr``) in the planner's local MDP and boxes of
:math:`R_h` for the FCU; the planner has to merge out of the closed lane before the
barrier, through the same hybrid-automaton loop as Example 1 (RAU, planner, LQR-tracked
vehicle, FCU with FCL, replan).

Its file is a highway file (every table of :mod:`rapq_verify.plugins.highway`) plus the
``[closure]`` table; its result is a :class:`LaneClosureResult`: Example 1's
:class:`~rapq_verify.plugins.highway.HighwayResult` on the road with the barrier, the
closure, and per run the *merge distance* (computed once by the run): how far before the
barrier's start the ego's front was when its body left the closed lane for good
(negative: it had not left it when it reached the barrier). The verdict is Example 1's on
that road: a run whose footprint meets the barrier (or a vehicle), or leaves the road,
violates the property.

This module is the whole plug-in (with :mod:`rapq_verify.plugins._lane_closure_report`
for its one extra figure); nothing else in the package names it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Callable, Mapping

import numpy as np

from ..errors import ConfigError
from ..highway import HighwayScenario, Vehicle
from ..kinds import ScenarioKind, lazy, register_kind
from ..limits import highway_estimate
from ..pipeline import HighwayRun, footprint_contacts
from ..scenario_files import POSITION_M, WIDTH_M, FileReader, plain_table
from ..verdict import Judgement
from .. import schemas
from .highway import KIND as HIGHWAY_KIND
from .highway import (HIGHWAY_CAMPAIGN, HIGHWAY_RANGES, HIGHWAY_TABLES, HighwayConfig, HighwayResult, campaign_run,
                      check_highway, highway_file_key, highway_record, highway_summary, highway_tables, judge_highway,
                      parse_highway, run_variants, share_program, variant_steps)

_highway_recording = lazy("rapq_verify.plugins._highway_recording", "highway_recording")

__all__ = ["LaneClosure", "LaneClosureConfig", "LaneClosureResult", "KIND", "merge_distance_m"]


@dataclass(frozen=True, slots=True)
class LaneClosure:
    """A closed stretch of one lane: a static barrier ``length_m`` x ``width_m`` [m].

    Parameters
    ----------
    lane_y_m : float
        Lateral centre of the closed lane (and of the barrier) [m].
    start_x_m : float
        Where the barrier starts along the road [m].
    length_m : float
        Length of the closed stretch [m], > 0.
    width_m : float
        Width of the barrier [m], > 0 (the closed lane is 6 m wide on the shipped road).
    """

    lane_y_m: float
    start_x_m: float
    length_m: float
    width_m: float

    def __post_init__(self) -> None:
        for name in ("length_m", "width_m"):
            if not getattr(self, name) > 0:
                raise ConfigError(name, getattr(self, name), "a size > 0 m")

    @property
    def end_x_m(self) -> float:
        """Where the closed stretch ends [m]."""
        return self.start_x_m + self.length_m

    def barrier(self) -> Vehicle:
        """The barrier as the pipeline's road user: a static body centred on the stretch."""
        return Vehicle(self.start_x_m + self.length_m / 2, self.lane_y_m, 0.0, self.length_m, self.width_m)


@dataclass(frozen=True, slots=True)
class LaneClosureConfig:
    """A lane closure scenario: Example 1's road and run settings, and the closure.

    Parameters
    ----------
    highway : HighwayConfig
        The road without the barrier (its ``[[vehicles]]`` are the traffic) and the run
        settings, whose ``alpha`` is the scenario's.
    closure : LaneClosure
    """

    highway: HighwayConfig
    closure: LaneClosure

    @property
    def alpha(self) -> float:
        """The planner's risk factor (``highway.settings.alpha``)."""
        return self.highway.alpha

    def road(self) -> HighwayScenario:
        """The road the runs drive: the traffic and, last, the barrier."""
        scenario = self.highway.scenario
        return dataclasses.replace(scenario, vehicles=scenario.vehicles + (self.closure.barrier(),))


def merge_distance_m(run: HighwayRun, closure: LaneClosure, ego_length_m: float, ego_width_m: float) -> float:
    """How far before the barrier the ego's front was when its body left the closed lane for good [m].

    The body (``ego_length_m`` x ``ego_width_m``, turned by its yaw) overlaps the closed lane
    laterally when its lateral extent meets the band ``lane_y_m +- width_m / 2``. From the
    first sample after which it never does again while any of it is beside the closed
    stretch, the distance is ``start_x_m`` minus the ego's front at that sample; negative
    when it left the lane only beside the barrier (it met it), and ``-length_m`` when it never did.

    Parameters
    ----------
    run : HighwayRun
    closure : LaneClosure
    ego_length_m, ego_width_m : float
        The ego's body [m].
    """
    yaw = run.yaw_rad
    half_lateral = ego_width_m / 2 * np.abs(np.cos(yaw)) + ego_length_m / 2 * np.abs(np.sin(yaw))
    half_along = ego_length_m / 2 * np.abs(np.cos(yaw)) + ego_width_m / 2 * np.abs(np.sin(yaw))
    clear = np.abs(run.y_m - closure.lane_y_m) >= closure.width_m / 2 + half_lateral
    before_end = run.x_m - half_along < closure.end_x_m
    relevant = clear[before_end]
    if relevant.size == 0:
        return float(closure.start_x_m - (run.x_m[0] + half_along[0]))
    stays = np.flip(np.logical_and.accumulate(np.flip(relevant)))
    if not stays.any():
        return -closure.length_m
    k = int(np.argmax(stays))
    return float(closure.start_x_m - (run.x_m[before_end][k] + half_along[before_end][k]))


@dataclass(frozen=True, slots=True)
class LaneClosureResult:
    """The runs of a lane closure scenario, the closure and each run's merge distance.

    Parameters
    ----------
    highway : HighwayResult
        The runs, on the road with the barrier (its last vehicle).
    closure : LaneClosure
    merge_distance_m : Mapping of str to tuple of float
        Per variant, per run: :func:`merge_distance_m` [m].
    barrier_contact_s : Mapping of str to tuple of (float or None)
        Per variant, per run: the first time [s] the ego's footprint met the barrier (exact
        geometry, :func:`~rapq_verify.pipeline.footprint_contacts`), None if it never did.
    """

    highway: HighwayResult
    closure: LaneClosure
    merge_distance_m: Mapping[str, tuple[float, ...]]
    barrier_contact_s: Mapping[str, tuple[float | None, ...]]

    def __post_init__(self) -> None:
        if not isinstance(self.highway, HighwayResult):
            raise ConfigError("highway", type(self.highway).__name__, "a HighwayResult")
        for name in ("merge_distance_m", "barrier_contact_s"):
            values = {v: tuple(getattr(self, name)[v]) for v in self.highway.variants}
            for variant, runs in self.highway.variants.items():
                if len(values[variant]) != len(runs.runs):
                    raise ConfigError(name, values[variant], f"one value per run of {variant!r}")
            object.__setattr__(self, name, MappingProxyType(values))

    @classmethod
    def of(cls, highway: HighwayResult, closure: LaneClosure) -> "LaneClosureResult":
        """The result of ``highway``'s runs past ``closure``, their merge distances computed here once.

        Parameters
        ----------
        highway : HighwayResult
        closure : LaneClosure
        """
        body = (highway.scenario.ego_length_m, highway.scenario.ego_width_m)
        barrier = (closure.barrier(),)

        def contact(run: HighwayRun) -> float | None:     # the barrier is the road's last vehicle
            return footprint_contacts(run.time_s, run.x_m, run.y_m, run.yaw_rad, run.traffic_x_m[:, -1:],
                                      run.traffic_y_m[:, -1:], barrier, *body)[1]

        return cls(highway, closure,
                   {name: tuple(merge_distance_m(r, closure, *body) for r in runs.runs)
                    for name, runs in highway.variants.items()},
                   {name: tuple(contact(r) for r in runs.runs) for name, runs in highway.variants.items()})


# --- the file ---------------------------------------------------------------------------------

def _parse(r: FileReader, data: Mapping[str, Any], alpha: float) -> LaneClosureConfig:
    highway = parse_highway(r, data, alpha)
    closure = r.dataclass(LaneClosure, data["closure"], "closure")
    road = highway.scenario
    grid = road.grid
    low, high = grid.y_min_m, grid.y_min_m + grid.rows * grid.cell_width_m
    if not (low <= closure.lane_y_m - closure.width_m / 2 and closure.lane_y_m + closure.width_m / 2 <= high):
        r.fail("closure.lane_y_m", closure.lane_y_m,
               f"a barrier of width {closure.width_m:g} m on the road [{low:g}, {high:g}] m")
    front = road.ego_x_m + road.ego_length_m / 2
    if not closure.start_x_m > front:
        r.fail("closure.start_x_m", closure.start_x_m, f"a closure ahead of the ego's front (x > {front:g} m)")
    return LaneClosureConfig(highway, closure)


_RANGES = {**HIGHWAY_RANGES, "closure.lane_y_m": POSITION_M, "closure.start_x_m": POSITION_M,
           "closure.length_m": (1.0, 1000.0), "closure.width_m": WIDTH_M}


def _file_key(field_name: str) -> str:
    if field_name in {f.name for f in dataclasses.fields(LaneClosure)}:
        return f"closure.{field_name}"
    return highway_file_key(field_name)


# --- run, verdict, report, campaign ------------------------------------------------------------

PROPERTY = ("no run's ego footprint meets the barrier of the closed lane or an actual vehicle's footprint (exact "
            "geometry) or leaves the road, every plan certified")


def _run(sf: Any, on_step: Callable[[str], None], on_done: Callable[[], None]) -> LaneClosureResult:
    config = sf.config
    result = run_variants(config.road(), config.highway.settings, sf.runs, sf.seed, on_step, on_done)
    return LaneClosureResult.of(result, config.closure)


def _judge(result: LaneClosureResult) -> Judgement:
    judgement = judge_highway(result.highway, PROPERTY)
    witness = judgement.witness
    if witness is not None and witness["type"] == "collision":
        runs = result.highway.variants[witness["variant"]].runs
        i = next(i for i, r in enumerate(runs) if r.seed == witness["seed"])
        contact = result.barrier_contact_s[witness["variant"]][i]
        witness = {**witness, "with": "the barrier" if contact is not None and contact <= witness["time_s"]
                   else "a vehicle"}
    merge = {name: min(d) for name, d in result.merge_distance_m.items()}
    return dataclasses.replace(judgement, witness=witness,
                               extra={**judgement.extra, "smallest_merge_distance_m": merge})


def _summary(sf: Any, result: LaneClosureResult) -> list[str]:
    lines = highway_summary(sf, result.highway)
    for name in result.highway.distinct():         # alpha = 0: the one set of runs once
        distances = result.merge_distance_m[name]
        lines.append(f"risk {name}: left the closed lane {min(distances):.1f}-{max(distances):.1f} m before the "
                     f"barrier at x = {result.closure.start_x_m:g} m")
    return lines


def _report(sf: Any, result: LaneClosureResult) -> dict:
    from ._highway_report import highway_report

    report = highway_report(sf, result.highway, KIND.name, lambda _runs: _judge(result))
    closure = result.closure
    report["figures"]["closure"] = {
        "lane_y_m": closure.lane_y_m, "start_x_m": closure.start_x_m, "length_m": closure.length_m,
        "width_m": closure.width_m, "merge_distance_m": {name: list(d) for name, d in result.merge_distance_m.items()}}
    for name, distances in result.merge_distance_m.items():
        report["summary"][name]["smallest_merge_distance_m"] = min(distances)
    report["config"]["closure"] = closure
    return report


def _figures() -> tuple:
    from ._highway_report import highway_figures
    from ._lane_closure_report import closure_figure

    return (*highway_figures()[:1], ("closure", closure_figure), *highway_figures()[1:])


def _check_report(doc: Any) -> None:
    schemas.check_grid_figures(doc)
    doc.need("figures.closure", lambda v: isinstance(v, dict) and isinstance(v.get("merge_distance_m"), dict),
             "the closure and its merge distances (an object)")


def _campaign_run(sf: Any, seed: int, _shared: Any) -> tuple[LaneClosureResult, dict]:
    config = sf.config
    highway, extra = campaign_run(config.road(), config.highway.settings, seed)
    return LaneClosureResult.of(highway, config.closure), extra


def _record(result: LaneClosureResult) -> tuple[dict[str, Any], dict[str, float]]:
    fields, timings = highway_record(result.highway)
    (distances,) = result.merge_distance_m.values()
    return {**fields, "merge_distance_m": distances[0]}, timings


def _check_record(record: Mapping[str, Any]) -> str | None:
    problem = schemas.highway_record_problem(record)
    if problem is None:
        problem = schemas.fields_problem(record, {"merge_distance_m": lambda v: isinstance(v, (int, float))
                                                  and not isinstance(v, bool) and math.isfinite(v)})
    return problem


def _to_mapping(config: LaneClosureConfig) -> dict[str, Any]:
    return {**highway_tables(config.highway), "closure": plain_table(config.closure)}


KIND = register_kind(ScenarioKind(
    name="lane_closure", title="A closed lane ahead on the 3-lane highway", config_type=LaneClosureConfig,
    result_type=LaneClosureResult, tables=(*HIGHWAY_TABLES, "closure"), parse=_parse, to_mapping=_to_mapping,
    with_alpha=lambda config, alpha: dataclasses.replace(config, highway=config.highway.with_alpha(alpha)),
    file_key=_file_key, ranges=_RANGES, estimate=highway_estimate, steps=variant_steps, run=_run, judge=_judge,
    summary=_summary, report=_report, figures=_figures,
    recording=lambda result, sf: _highway_recording(result.highway, sf),
    check_report=_check_report,
    campaign=dataclasses.replace(
        HIGHWAY_CAMPAIGN, run=_campaign_run, record=_record,
        outcomes=(*HIGHWAY_CAMPAIGN.outcomes[:-2], "merge_distance_m", *HIGHWAY_CAMPAIGN.outcomes[-2:]),
        metrics=(*HIGHWAY_CAMPAIGN.metrics, "merge_distance_m"), property=PROPERTY,
        share=lambda sf: share_program(sf.config.road(), sf.config.highway.settings),
        check_record=_check_record,
        margin=("merge_distance_m", "distance before the barrier at which the ego had left the closed lane [m]",
                "How far before the closed stretch each run's ego had left the closed lane for good (below 0: "
                "it was still in the lane beside the barrier), over the runs of each variant.", True),
        columns=(("median merge distance [m]", "merge_distance_m"), *HIGHWAY_CAMPAIGN.columns)),
    run_time_s=lambda sf: 2.0 * sf.runs * sf.config.highway.settings.horizon_s,
    check=lambda r, config: check_highway(r, config.highway),
    html=HIGHWAY_KIND.html))
