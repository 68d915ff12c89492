"""The ``highway`` plug-in: the paper's Example 1, a 3-lane highway (``scenarios/highway.toml``).

Its config is a :class:`HighwayConfig` (the road, :class:`~rapq_verify.highway.HighwayScenario`,
and the run settings, :class:`~rapq_verify.pipeline.HighwaySettings`, which hold the planner's
``alpha``); its file has the tables ``[grid]``, ``[ego]`` (initial state and body),
``[[vehicles]]``, ``[mdp]``, ``[controller]``, ``[rewards]``, ``[thresholds]`` and
``[settings]``. A run is :func:`~rapq_verify.pipeline.run_many` at the file's alpha and, for
comparison, at alpha = 0; the result is a :class:`HighwayResult`, judged by
:func:`judge_highway`. Its report figures and recording live in
:mod:`rapq_verify.plugins._highway_report` and :mod:`rapq_verify.plugins._highway_recording`.

The parts of this module (:func:`parse_highway`, :func:`highway_record`, ...) are what
:mod:`rapq_verify.plugins.lane_closure` builds on.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Callable, Mapping

import numpy as np

from ..errors import ConfigError
from ..highway import HighwayScenario, Vehicle, paper_highway
from ..kinds import CampaignPart, ScenarioKind, lazy, register_kind
from ..limits import highway_estimate
from ..mdp import ControllerModel, GridSpec
from ..pipeline import HighwayRun, HighwayRuns, HighwaySettings, plan_mdp, run_many
from ..rau import RiskThresholds
from ..rewards import RewardModel
from ..scenario_files import (LENGTH_M, PLANNER_RANGES, POSITION_M, PROB, SPEED_MPS, WIDTH_M, DURATION_S,
                              FileReader, plain_table)
from ..verdict import Judgement, n_noun
from .. import schemas

__all__ = ["HighwayConfig", "HighwayResult", "KIND", "judge_highway", "parse_highway", "highway_tables",
           "highway_file_key", "highway_record", "HIGHWAY_RANGES", "HIGHWAY_TABLES", "HIGHWAY_CAMPAIGN"]


@dataclass(frozen=True, slots=True)
class HighwayConfig:
    """Example 1's config: the road and the run settings.

    Parameters
    ----------
    scenario : HighwayScenario
        The road, the ego's initial state and body, the traffic and the local MDP's model.
    settings : HighwaySettings
        The run: horizon, periods, FCU, noise, solver and the planner's risk factor
        ``settings.alpha`` (the one place of the scenario's alpha).
    """

    scenario: HighwayScenario
    settings: HighwaySettings

    def __post_init__(self) -> None:
        if not isinstance(self.scenario, HighwayScenario):
            raise ConfigError("scenario", type(self.scenario).__name__, "a HighwayScenario")
        if not isinstance(self.settings, HighwaySettings):
            raise ConfigError("settings", type(self.settings).__name__, "HighwaySettings")

    @property
    def alpha(self) -> float:
        """The planner's risk factor (``settings.alpha``)."""
        return self.settings.alpha

    def with_alpha(self, alpha: float) -> "HighwayConfig":
        """The config with the risk factor ``alpha`` (>= 0)."""
        return dataclasses.replace(self, settings=dataclasses.replace(self.settings, alpha=alpha))


@dataclass(frozen=True, slots=True)
class HighwayResult:
    """Example 1's results: the runs of each planner variant, named by its risk attitude, and the road.

    Parameters
    ----------
    variants : Mapping of str to HighwayRuns
        ``"averse"`` (the scenario's alpha) and ``"neutral"`` (alpha = 0); a campaign's
        run has one of them. At alpha = 0 both names may hold the same runs (they are
        judged and drawn once).
    scenario : HighwayScenario, optional
        The road the runs were made on (its grid, traffic and the ego's body are what the
        report and the recording draw); default: the one the runs record
        (:attr:`~rapq_verify.pipeline.HighwayRun.scenario`), else
        :func:`~rapq_verify.highway.paper_highway`.
    """

    variants: Mapping[str, HighwayRuns]
    scenario: HighwayScenario = None  # type: ignore[assignment]  # resolved in __post_init__

    def __post_init__(self) -> None:
        variants = dict(self.variants) if isinstance(self.variants, Mapping) else None
        if not variants or not all(isinstance(k, str) and isinstance(v, HighwayRuns) for k, v in variants.items()):
            raise ConfigError("variants", self.variants, "a non-empty mapping of variant names to HighwayRuns")
        object.__setattr__(self, "variants", MappingProxyType(variants))
        if self.scenario is None:
            recorded = [r.scenario for runs in variants.values() for r in runs.runs if r.scenario is not None]
            object.__setattr__(self, "scenario", recorded[0] if recorded else paper_highway())
        if not isinstance(self.scenario, HighwayScenario):
            raise ConfigError("scenario", type(self.scenario).__name__, "the HighwayScenario of the runs")

    @classmethod
    def of(cls, averse: HighwayRuns, neutral: HighwayRuns | None = None,
           scenario: HighwayScenario | None = None) -> "HighwayResult":
        """The two variants of a scenario run (``neutral`` defaults to ``averse``: alpha = 0).

        Parameters
        ----------
        averse, neutral : HighwayRuns
            The runs at the scenario's alpha and at alpha = 0.
        scenario : HighwayScenario, optional
            The road of the runs (default :func:`~rapq_verify.highway.paper_highway`).
        """
        variants = {"averse": averse, "neutral": averse if neutral is None else neutral}
        return cls(variants) if scenario is None else cls(variants, scenario)

    def distinct(self) -> dict[str, HighwayRuns]:
        """The variants with each runs object once (the first name it has)."""
        out: dict[str, HighwayRuns] = {}
        for name, runs in self.variants.items():
            if not any(runs is seen for seen in out.values()):
                out[name] = runs
        return out


# --- the file ---------------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class _Ego:
    """The ``[ego]`` table: initial state and body."""

    x_m: float
    y_m: float
    speed_mps: float
    length_m: float
    width_m: float

    def __post_init__(self) -> None:
        if not self.speed_mps > 0:
            raise ConfigError("ego.speed_mps", self.speed_mps, "a forward speed > 0 m/s (the grid's time base)")


@dataclass(frozen=True, slots=True)
class _Mdp:
    """The ``[mdp]`` table (the local MDP's remaining parameters)."""

    gamma: float
    goal_rows: tuple[int, ...]
    edge_rows: tuple[int, ...]


HIGHWAY_TABLES = ("grid", "ego", "vehicles", "mdp", "controller", "rewards", "thresholds", "settings")
#: The physical range of every number of a highway file's tables.
HIGHWAY_RANGES: dict[str, tuple[float, float]] = {
    **PLANNER_RANGES,
    "grid.rows": (1, 1000), "grid.cols": (1, 10_000), "grid.cell_width_m": LENGTH_M,
    "grid.cell_length_m": LENGTH_M, "grid.y_min_m": POSITION_M, "grid.x_min_m": POSITION_M,
    "ego.x_m": POSITION_M, "ego.y_m": POSITION_M, "ego.speed_mps": (0.0, 100.0), "ego.length_m": LENGTH_M,
    "ego.width_m": WIDTH_M,
    "vehicles[].x_m": POSITION_M, "vehicles[].y_m": POSITION_M, "vehicles[].speed_mps": SPEED_MPS,
    "vehicles[].length_m": LENGTH_M, "vehicles[].width_m": WIDTH_M,
    "mdp.gamma": (0.0, 1.0), "mdp.goal_rows[]": (0, 999), "mdp.edge_rows[]": (0, 999),
    "settings.horizon_s": DURATION_S, "settings.tau_env_s": (0.01, 60.0), "settings.n_plan": (1, 10_000),
    "settings.tau_safe_s": (0.01, 60.0), "settings.dt_s": (1.0e-4, 1.0), "settings.fcu_dt_s": (1.0e-3, 10.0),
    "settings.fcu_horizon_s": (0.01, 600.0), "settings.p_threshold": PROB, "settings.tube_initial_m": (0.0, 100.0),
    "settings.tube_disturbance[]": (0.0, 100.0), "settings.speed_walk_mps": (0.0, 100.0),
    "settings.lateral_noise": (0.0, 10.0), "settings.accel_fraction": (0.0, 10.0),
    "settings.success_runs": (1, 1_000_000), "settings.strips_per_row": (1, 100), "settings.n_samples": (1, 1_000_000),
}
_SCENARIO_KEYS = {"gamma": "mdp.gamma", "point": "ego", "cell": "ego", "ego_x_m": "ego.x_m", "ego_y_m": "ego.y_m",
                  "ego_speed_mps": "ego.speed_mps", "ego_length_m": "ego.length_m", "ego_width_m": "ego.width_m",
                  "goal_rows": "mdp.goal_rows", "edge_rows": "mdp.edge_rows"}
_SETTINGS_FIELDS = frozenset(f.name for f in dataclasses.fields(HighwaySettings))


def highway_file_key(field_name: str) -> str:
    """The dotted key of a highway file that a config error's ``field_name`` comes from.

    Parameters
    ----------
    field_name : str
        The :class:`~rapq_verify.errors.ConfigError`'s field (``"gamma"``, ``"horizon_s"``).
    """
    if field_name.split(".")[0] in _SETTINGS_FIELDS:
        return f"settings.{field_name}"
    return _SCENARIO_KEYS.get(field_name, field_name)


def parse_highway(r: FileReader, data: Mapping[str, Any], alpha: float) -> HighwayConfig:
    """Example 1's config from the tables of a parsed file (see the module docstring).

    Parameters
    ----------
    r : FileReader
        Names the file and the key in every error.
    data : Mapping
        The parsed TOML document.
    alpha : float
        The file's risk factor (>= 0).
    """
    grid = r.dataclass(GridSpec, data["grid"], "grid")
    ego = r.dataclass(_Ego, data["ego"], "ego")
    vehicles = r.value(tuple[Vehicle, ...], data["vehicles"], "vehicles")   # [] (no traffic) is allowed
    mdp = r.dataclass(_Mdp, data["mdp"], "mdp")
    for name in ("goal_rows", "edge_rows"):
        rows = getattr(mdp, name)
        if not rows or any(not 0 <= row < grid.rows for row in rows):
            r.fail(f"mdp.{name}", list(rows), f"one or more rows in [0, {grid.rows}) (grid.rows = {grid.rows})")
    controller = r.dataclass(ControllerModel, data["controller"], "controller")
    rewards = r.dataclass(RewardModel, data["rewards"], "rewards")
    thresholds = r.dataclass(RiskThresholds, data["thresholds"], "thresholds")
    settings = r.dataclass(HighwaySettings, data["settings"], "settings",
                           fixed={"alpha": ("alpha", alpha), "thresholds": ("thresholds", thresholds)})
    scenario = r.attempt(lambda f: _SCENARIO_KEYS.get(f, f), HighwayScenario, grid=grid, ego_x_m=ego.x_m,
                         ego_y_m=ego.y_m, ego_speed_mps=ego.speed_mps, ego_length_m=ego.length_m,
                         ego_width_m=ego.width_m, vehicles=vehicles, rewards=rewards, gamma=mdp.gamma,
                         controller=controller, goal_rows=mdp.goal_rows, edge_rows=mdp.edge_rows)
    return HighwayConfig(scenario, settings)


def check_highway(r: FileReader, config: HighwayConfig) -> None:
    """The local MDP at t = 0 checks what the dataclasses leave open (gamma, the ego on the road)."""
    r.attempt(lambda f: _SCENARIO_KEYS.get(f, f), config.scenario.mdp, config.settings.thresholds)


def highway_tables(config: HighwayConfig) -> dict[str, Any]:
    """The tables of Example 1's file (without alpha), as :func:`parse_highway` reads them.

    Parameters
    ----------
    config : HighwayConfig
    """
    hw = config.scenario
    return {"grid": plain_table(hw.grid),
            "ego": plain_table(_Ego(hw.ego_x_m, hw.ego_y_m, hw.ego_speed_mps, hw.ego_length_m, hw.ego_width_m)),
            "vehicles": [plain_table(v) for v in hw.vehicles],
            "mdp": plain_table(_Mdp(hw.gamma, hw.goal_rows, hw.edge_rows)),
            "controller": plain_table(hw.controller), "rewards": plain_table(hw.rewards),
            "thresholds": plain_table(config.settings.thresholds),
            "settings": plain_table(config.settings, exclude=("alpha", "thresholds"))}


# --- the run ----------------------------------------------------------------------------------

def run_variants(scenario: HighwayScenario, settings: HighwaySettings, n: int, seed: int,
                 on_step: Callable[[str], None], on_done: Callable[[], None]) -> HighwayResult:
    """``n`` runs at ``settings.alpha`` and, unless it is 0, ``n`` more risk neutral.

    Parameters
    ----------
    scenario : HighwayScenario
    settings : HighwaySettings
    n : int
        Runs per variant.
    seed : int
        First seed.
    on_step, on_done : callable
        Progress: before each variant (with its label), after each run.
    """
    on_step(f"risk averse, alpha = {settings.alpha:g}: {n_noun(n, 'run')}")
    averse = run_many(n, seed, settings, scenario, progress=on_done)
    if settings.alpha == 0.0:
        return HighwayResult.of(averse, scenario=scenario)
    on_step(f"risk neutral, alpha = 0: {n_noun(n, 'run')}")
    neutral = run_many(n, seed, dataclasses.replace(settings, alpha=0.0), scenario, progress=on_done)
    return HighwayResult.of(averse, neutral, scenario)


def _run(sf: Any, on_step: Callable[[str], None], on_done: Callable[[], None]) -> HighwayResult:
    return run_variants(sf.config.scenario, sf.config.settings, sf.runs, sf.seed, on_step, on_done)


def variant_steps(sf: Any) -> int:
    """The progress steps of a two-variant run (one per run and variant)."""
    return sf.runs * (2 if sf.alpha != 0.0 else 1)


def highway_summary(_sf: Any, result: HighwayResult) -> list[str]:
    """One line per variant: collisions, clearance, spread, plans, certificates."""
    lines = []
    for runs in result.distinct().values():          # alpha = 0: the one set of runs once
        alpha = runs.runs[0].settings.alpha
        key = "neutral" if alpha == 0 else "averse"
        plans = [p for r in runs.runs for p in r.plans]
        worst = max((p.result.certificate.relative for p in plans), default=0.0)
        clearance = min(r.min_clearance_m for r in runs.runs)
        replans = sum(len(r.replan_times_s()) for r in runs.runs)
        lines.append(f"risk {key} (alpha {alpha:g}): {runs.collisions}/{len(runs.runs)} runs collide, "
                     f"smallest clearance {clearance:.2f} m, lateral spread {runs.lateral_spread_m:.3f} m, "
                     f"{n_noun(len(plans), 'plan')} ({n_noun(replans, 'replan')}), "
                     f"largest relative certificate {worst:.1e}")
    return lines


# --- the verdict ------------------------------------------------------------------------------

HIGHWAY_PROPERTY = ("no run's ego footprint meets an actual vehicle's footprint (exact geometry) or leaves the road, "
                    "every plan certified")


def _ego_at(run: HighwayRun, k: int) -> dict[str, float]:
    """The ego's pose and speed at sample ``k`` of a highway run, for a witness."""
    return {"x_m": run.x_m[k], "y_m": run.y_m[k], "yaw_rad": run.yaw_rad[k], "speed_mps": run.speed_mps[k]}


def judge_highway(result: HighwayResult, prop: str = HIGHWAY_PROPERTY) -> Judgement:
    """Example 1: collisions, then road departures, then certificates; the first FCU infeasibility as an extra.

    *Violated* when the ego's footprint met an actual vehicle's (exact geometry) or left the
    road in any run of any variant, the witness being the earliest; otherwise *failed* when
    a plan carries no finite certificate (never a verdict without one), else *verified*.

    Parameters
    ----------
    result : HighwayResult
    prop : str
        The property's text in the judgement.
    """
    variants = result.distinct()              # alpha = 0: "averse" and "neutral" may be the same runs
    order = {name: i for i, name in enumerate(variants)}
    first = _first_infeasible(variants, order)
    collided = [(r.first_collision_s, order[name], name, r) for name, runs in variants.items()
                for r in runs.runs if r.collided]
    if collided:
        t, _, name, run = min(collided, key=lambda c: (c[0] if c[0] is not None else math.inf, c[1], c[3].seed))
        t = float(run.time_s[0]) if t is None else t
        k = int(np.argmin(np.abs(run.time_s - t)))
        vx, vy = run.traffic_x_m[k], run.traffic_y_m[k]
        nearest = int(np.argmin(np.hypot(vx - run.x_m[k], vy - run.y_m[k]))) if vx.size else None
        witness = {"type": "collision", "variant": name, "seed": run.seed, "time_s": t,
                   "ego": _ego_at(run, k),
                   "vehicles": [{"index": j, "x_m": vx[j], "y_m": vy[j]} for j in range(vx.size)],
                   "nearest_vehicle": nearest, "min_clearance_m": run.min_clearance_m}
        summary = (f"violated: collision at t = {t:.2f} s in the risk {name} run with seed {run.seed} "
                   f"({n_noun(len(collided), 'colliding run')})")
        return Judgement("violated", summary, prop, witness, {"first_infeasible": first})
    departed = [(r.first_off_road_s, order[name], name, r) for name, runs in variants.items() for r in runs.runs
                if r.first_off_road_s is not None]
    if departed:
        t, _, name, run = min(departed, key=lambda c: (c[0], c[1], c[3].seed))
        k = int(np.argmin(np.abs(run.time_s - t)))
        witness = {"type": "road departure", "variant": name, "seed": run.seed, "time_s": t,
                   "ego": _ego_at(run, k)}
        summary = (f"violated: the ego leaves the road at t = {t:.2f} s in the risk {name} run with seed {run.seed} "
                   f"({n_noun(len(departed), 'run')} off the road)")
        return Judgement("violated", summary, prop, witness, {"first_infeasible": first})
    plans = [(p.time_s, order[name], name, r, p) for name, runs in variants.items() for r in runs.runs
             for p in r.plans]
    uncertified = [c for c in plans if not np.isfinite(c[4].result.certificate.bound)]
    if uncertified:                             # never a verdict without a certificate
        t, _, name, run, plan = min(uncertified, key=lambda c: (c[0], c[1], c[3].seed))
        witness = {"type": "uncertified plan", "variant": name, "seed": run.seed, "time_s": t,
                   "solver": plan.result.solver, "status": plan.result.status}
        summary = (f"solver failure: the plan at t = {t:.2f} s of the risk {name} run with seed {run.seed} "
                   f"has no finite certificate ({plan.result.solver} [{plan.result.status}])")
        return Judgement("failed", summary, prop, witness, {"first_infeasible": first})
    n_runs = sum(len(runs.runs) for runs in variants.values())
    summary = f"verified: no collision in {n_noun(n_runs, 'run')}, {n_noun(len(plans), 'plan')} certified"
    return Judgement("verified", summary, prop, None, {"first_infeasible": first})


def _first_infeasible(variants: Mapping[str, HighwayRuns], order: Mapping[str, int]) -> dict | None:
    infeasible = [(rec.time_s, order[name], name, r, rec) for name, runs in variants.items()
                  for r in runs.runs for rec in r.fcu if not rec.feasible]
    if not infeasible:
        return None
    _t, _, name, run, rec = min(infeasible, key=lambda c: (c[0], c[1], c[3].seed))
    bad = rec.nominal if not rec.nominal.feasible else rec.tube
    assert bad is not None                      # an infeasible check failed on its footprint or else on its tube
    w = bad.witness
    return {"variant": name, "seed": run.seed, "time_s": rec.time_s, "plan_created_s": rec.plan_created_s,
            "checked": "tracked footprint" if bad is rec.nominal else "reach tube",
            "p_violation": bad.p_violation, "p_threshold": bad.p_threshold, "n_overlaps": bad.n_overlaps,
            "n_risk_boxes": rec.n_risk_boxes,
            "witness": None if w is None else {"time_s": w.time_s, "footprint_index": w.footprint_index,
                                               "box_index": w.box_index, "cell": list(w.cell),
                                               "p_collision": w.p_collision, "ego_xy_m": list(w.ego_xy_m)}}


# --- campaigns --------------------------------------------------------------------------------

def campaign_run(scenario: HighwayScenario, settings: HighwaySettings, seed: int) -> tuple[HighwayResult, dict]:
    """A campaign's one run: one seeded run at the variant's alpha, named ``"averse"`` (``"neutral"`` at 0).

    Parameters
    ----------
    scenario : HighwayScenario
    settings : HighwaySettings
    seed : int
    """
    runs = run_many(1, seed, settings, scenario)
    return HighwayResult({"averse" if settings.alpha > 0 else "neutral": runs}, scenario), {}


def highway_record(result: HighwayResult) -> tuple[dict[str, Any], dict[str, float]]:
    """The fields of a campaign record of a one-run result, and the run's timings [s].

    Parameters
    ----------
    result : HighwayResult
        With one variant of one run (:func:`campaign_run`).
    """
    run = next(iter(result.variants.values())).runs[0]
    infeasible = run.first_infeasible()
    solvers: dict[str, int] = {}
    for plan in run.plans:
        solvers[plan.result.solver] = solvers.get(plan.result.solver, 0) + 1
    certificates = [p.result.certificate.relative for p in run.plans]
    return {
        "collided": run.collided,
        "first_collision_s": run.first_collision_s,
        "first_off_road_s": run.first_off_road_s,
        "min_clearance_m": run.min_clearance_m,
        "n_plans": len(run.plans),
        "n_replans": int(run.replan_times_s().size),
        "n_fcu_checks": len(run.fcu),
        "n_infeasible": sum(not r.feasible for r in run.fcu),
        "first_infeasible_s": None if infeasible is None else infeasible.time_s,
        "max_certificate_relative": max(certificates) if certificates else None,
        "solvers": solvers,
        "fallbacks": sum(p.result.fallback_reason is not None for p in run.plans),
        "progress_m": float(run.x_m[-1] - run.x_m[0]),
        "final_speed_mps": float(run.speed_mps[-1]),
        "n_infeasible_at_creation": sum(not r.feasible for r in run.fcu if r.time_s == r.plan_created_s),
        "n_clear_of_high_risk": sum(p.shielded for p in run.plans),
        "plan_s": [p.solve_s for p in run.plans],
        "lane_change_columns": [p.controller.turn_columns for p in run.plans],
        "tracking_deviation_m": run.plan_deviation_m,
        "time_s": run.time_s,
        "y_m": run.y_m,
    }, dict(run.timings_s)


def compiled_program(scenario: HighwayScenario, settings: HighwaySettings) -> tuple[tuple, dict]:
    """Example 1's planner program at the initial state, solved once so that cvxpy compiles it.

    Parameters
    ----------
    scenario : HighwayScenario
    settings : HighwaySettings
        With ``method = "convex"``.

    Returns
    -------
    tuple
        ``((program,), {})`` when it compiled (whatever status its first solve ended with),
        ``((), {})`` when its range was refused before any solve (the runs fall back).
    """
    from ..errors import RangeError, SolverError
    from ..planner import draw_preview_samples, kernel_of, program_for

    mdp, _cell, _controller = plan_mdp(scenario, settings, scenario.initial_state(), scenario.predicted())
    model = mdp if settings.n_samples is None else draw_preview_samples(mdp, settings.n_samples,
                                                                        np.random.default_rng(0))
    kernel = kernel_of(model, settings.alpha, "nested")      # the structure the pipeline's plans solve
    program = program_for(kernel)
    try:
        program.solve(kernel)
    except RangeError:
        return (), {}                 # refused before any solve: nothing compiled to share
    except SolverError:
        pass                          # solved without an optimal status: compiled all the same; the runs
                                      # meet the status themselves and fall back (recorded)
    return (program,), {}


def share_program(scenario: HighwayScenario, settings: HighwaySettings) -> tuple[str, Callable[[], tuple[tuple, dict]]] | None:
    """What a convex-planning variant shares: its compiled program (None for value iteration).

    Parameters
    ----------
    scenario : HighwayScenario
    settings : HighwaySettings
    """
    if settings.method != "convex":
        return None
    return repr((scenario, settings)), lambda: compiled_program(scenario, settings)


HIGHWAY_CAMPAIGN = CampaignPart(
    run=lambda sf, seed, _shared: campaign_run(sf.config.scenario, sf.config.settings, seed),
    record=highway_record,
    outcomes=("status", "collided", "first_collision_s", "min_clearance_m", "n_plans", "n_replans", "n_fcu_checks",
              "n_infeasible", "first_infeasible_s", "max_certificate_relative", "fallbacks", "progress_m",
              "final_speed_mps", "programs_built", "wall_s"),
    metrics=("min_clearance_m", "n_plans", "n_replans", "n_infeasible", "first_infeasible_s", "progress_m",
             "max_certificate_relative"),
    rate=("collisions", "collided"),
    counted=lambda record: bool(record.get("collided")),
    property="no run's ego footprint meets an actual vehicle's footprint (exact geometry), every plan certified",
    share=lambda sf: share_program(sf.config.scenario, sf.config.settings),
    check_record=schemas.highway_record_problem,
    margin=("min_clearance_m", "smallest clearance to any vehicle in a run [m]",
            "Each run's smallest separating-axis clearance between the ego and any vehicle, over the runs of each "
            "variant (below 0: the footprints overlapped).", True),
    columns=(("median clearance [m]", "min_clearance_m"), ("median replans", "n_replans"),
             ("lateral spread [m]", "lateral_band.lateral_spread_m")),
)

KIND = register_kind(ScenarioKind(
    name="highway", title="Example 1: 3-lane highway", config_type=HighwayConfig, result_type=HighwayResult,
    tables=HIGHWAY_TABLES, parse=parse_highway, to_mapping=highway_tables,
    with_alpha=lambda config, alpha: config.with_alpha(alpha), file_key=highway_file_key, ranges=HIGHWAY_RANGES,
    estimate=highway_estimate, steps=variant_steps, run=_run, judge=judge_highway, summary=highway_summary,
    report=lazy("rapq_verify.plugins._highway_report", "highway_report"),
    figures=lazy("rapq_verify.plugins._highway_report", "highway_figures"),
    recording=lazy("rapq_verify.plugins._highway_recording", "highway_recording"),
    check_report=schemas.check_grid_figures, campaign=HIGHWAY_CAMPAIGN,
    run_time_s=lambda sf: 2.0 * sf.runs * sf.config.settings.horizon_s, check=check_highway,
    html={"timings": lambda report: report["timings"].get("mean_per_run", report["timings"]),
          "witness_drawn": True}))
