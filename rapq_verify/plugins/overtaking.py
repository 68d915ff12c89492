"""The ``overtaking`` plug-in: the paper's Example 2, overtaking a bicycle before a T-intersection
(``scenarios/overtaking.toml``).

Its config is :class:`~rapq_verify.overtaking.OvertakingConfig` (one ``[overtaking]`` table,
``alpha`` at the top level); a run is the Markov-chain prediction
(:func:`~rapq_verify.overtaking.build_overtaking`), then the planner and both baselines
against it and the file's ``runs`` seeded experiments against realised traffic
(:func:`~rapq_verify.overtaking.run_overtaking`). The result is an
:class:`~rapq_verify.overtaking.OvertakingResult`, judged by :func:`judge_overtaking`.
Its report figures and recording live in :mod:`rapq_verify.plugins._overtaking_report` and
:mod:`rapq_verify.plugins._overtaking_recording`.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Mapping

import numpy as np

from reach import cache_key

from ..kinds import CampaignPart, ScenarioKind, lazy, register_kind
from ..limits import overtaking_estimate
from ..overtaking import (POLICIES, OvertakingConfig, OvertakingResult, build_overtaking, run_overtaking,
                          transition_matrices)
from ..scenario_files import DURATION_S, LENGTH_M, PLANNER_RANGES, POSITION_M, PROB, WIDTH_M, FileReader, plain_table
from ..verdict import Judgement, n_noun
from .. import schemas

__all__ = ["KIND", "judge_overtaking", "parse_overtaking", "OVERTAKING_RANGES"]

_RANGES = {
    "preview_s": DURATION_S, "tau_env_s": (0.01, 60.0), "gamma": (0.0, 1.0), "horizon_s": DURATION_S,
    "ego_speed_mps": (0.0, 100.0), "ego_length_m": LENGTH_M, "ego_width_m": WIDTH_M,
    "bicycle_length_m": LENGTH_M, "bicycle_width_m": WIDTH_M, "car_length_m": LENGTH_M, "car_width_m": WIDTH_M,
    "p_turn_right": PROB, "p_turn_left": PROB, "prediction_dt_s": (0.01, 60.0), "plan_columns": (1, 1000),
    "control_dt_s": (1.0e-4, 1.0), "check_dt_s": (1.0e-3, 10.0), "lane_change_s": (0.01, 600.0),
    "overtake_out_m[]": POSITION_M, "overtake_back_m[]": POSITION_M, "side_car_initial_s_m[]": POSITION_M,
    "follow_gap_m": (0.0, 1000.0),
    "follow_headway_s": (0.0, 60.0), "follow_decel_mps2": (0.0, 50.0), "follow_relax_s": (0.0, 60.0),
    "p_lead_quantile": PROB, "n_inputs": (1, 10_000), "grid_ds_m": (0.01, 100.0), "grid_dd_m": (0.01, 100.0),
}
#: The physical range of every number of an overtaking file's ``[overtaking]`` table.
OVERTAKING_RANGES: dict[str, tuple[float, float]] = {f"overtaking.{key}": value
                                                     for key, value in {**_RANGES, **PLANNER_RANGES}.items()}


def parse_overtaking(r: FileReader, data: Mapping[str, Any], alpha: float) -> OvertakingConfig:
    """Example 2's config from the ``[overtaking]`` table of a parsed file.

    Parameters
    ----------
    r : FileReader
        Names the file and the key in every error.
    data : Mapping
        The parsed TOML document.
    alpha : float
        The file's risk factor (>= 0).
    """
    return r.dataclass(OvertakingConfig, data["overtaking"], "overtaking", fixed={"alpha": ("alpha", alpha)})


def _run(sf: Any, on_step: Callable[[str], None], on_done: Callable[[], None]) -> OvertakingResult:
    on_step("prediction: Markov chains and conflict maps")
    model = build_overtaking(sf.config)
    on_done()
    on_step("planner and baselines")
    result = run_overtaking(model, range(sf.seed, sf.seed + sf.runs))
    on_done()
    return result


def _summary(_sf: Any, result: OvertakingResult) -> list[str]:
    lines = [f"{policy}: largest collision probability per interval {run.max_p_collision:.4f}, "
             f"progress {run.progress_m:.1f} m" for policy, run in result.runs.items()]
    if result.experiments:
        n = len(result.experiments)
        crashed = sum(e.collision_s is not None for e in result.experiments)
        overtook = sum(e.overtakes for e in result.experiments)
        progress = sorted(e.progress_m for e in result.experiments)
        lines.append(f"planner in {n_noun(n, 'experiment')} against realised traffic: {crashed}/{n} collide, "
                     f"{overtook}/{n} overtake, progress {progress[0]:.0f}-{progress[-1]:.0f} m")
    return lines


def judge_overtaking(result: OvertakingResult) -> Judgement:
    """Example 2: the planner's summed collision probability against ``tau_p`` per interval,
    then its experiments against realised traffic: none may collide."""
    tau = result.config.thresholds.tau_p
    planner = result.runs["planner"]
    p = planner.p_collision_sum
    prop = f"the planner's summed collision probability stays <= tau_p = {tau:g} in every evaluation interval"
    if result.experiments:
        prop += f", and none of its {len(result.experiments)} experiments against realised traffic collides"
    over = np.nonzero(p > tau)[0]
    crashed = [e for e in result.experiments if e.collision_s is not None]
    if not over.size and crashed:
        e = min(crashed, key=lambda x: (x.collision_s, x.seed))
        i = int(np.argmin(np.abs(e.times_s - e.collision_s)))
        j = e.traffic.names.index(e.collided_with)
        witness = {"type": "collision", "policy": "planner", "experiment_seed": e.seed, "time_s": e.collision_s,
                   "with": e.collided_with,
                   "ego": {"s_m": e.s_m[i], "d_m": e.d_m[i], "speed_mps": e.speed_mps[i]},
                   "other": {"x_m": e.traffic.x_m[j, i], "y_m": e.traffic.y_m[j, i],
                             "heading_rad": e.traffic.heading_rad[j, i]}}
        return Judgement("violated", f"violated: experiment {e.seed} collides with the {e.collided_with} at "
                                     f"t = {e.collision_s:.2f} s ({len(crashed)}/{len(result.experiments)} "
                                     "experiments collide)", prop, witness)
    if not over.size:
        n = len(result.experiments)
        tail = ("" if not n else "; its experiment against realised traffic does not collide" if n == 1
                else f"; none of its {n} experiments against realised traffic collides")
        return Judgement("verified", f"verified: the planner's collision probability stays <= tau_p = {tau:g} "
                                     f"(largest {float(p.max()):.3g}) in all {p.size} intervals{tail}", prop, None)
    k = int(over[0])
    t0 = float(result.interval_start_s[k])
    i = int(np.argmin(np.abs(planner.times_s - t0)))
    witness = {"type": "collision probability", "policy": "planner", "interval": k,
               "interval_start_s": t0, "interval_end_s": result.interval_end_s[k],
               "p_collision_sum": p[k],
               "p_collision": {name: planner.p_collision[j, k] for j, name in enumerate(result.participants)},
               "ego": {"time_s": planner.times_s[i], "s_m": planner.s_m[i], "d_m": planner.d_m[i],
                       "speed_mps": planner.speed_mps[i]}}
    summary = (f"violated: the planner's collision probability {p[k]:.3g} > tau_p = {tau:g} in "
               f"[{result.interval_start_s[k]:g}, {result.interval_end_s[k]:g}] s")
    return Judgement("violated", summary, prop, witness)


# --- campaigns --------------------------------------------------------------------------------

def _campaign_run(sf: Any, _seed: int, shared: Mapping[str, Any] | None) -> tuple[OvertakingResult, dict]:
    """The planner and both baselines, with the campaign's shared transition matrices when installed."""
    matrices = {} if shared is None else shared
    model = build_overtaking(sf.config, matrices=matrices)
    built = sum(c[0].matrices is not matrices.get(cache_key(c[0].matrices.spec)) for c in model.chains)
    return run_overtaking(model), {"reach_matrices_built": built}


def _prediction_key(config: OvertakingConfig) -> str:
    """What Example 2's transition matrices depend on (a variant sweeping only the planner shares them)."""
    return repr((config.prediction_dt_s, config.n_prediction_steps, config.p_turn_right, config.p_turn_left,
                 config.bicycle_length_m, config.bicycle_width_m, config.car_length_m, config.car_width_m,
                 config.ego_length_m, config.ego_width_m))


def _record(result: OvertakingResult) -> tuple[dict[str, Any], dict[str, float]]:
    plans = [(e, e.certificate) for e in result.events if e.certificate is not None]
    solvers: dict[str, int] = {}
    for e, _ in plans:
        assert e.solver is not None             # a plan's event (it has a certificate) carries its solver
        solvers[e.solver] = solvers.get(e.solver, 0) + 1
    out: dict[str, Any] = {
        "n_plans": len(plans),
        "n_replans": sum(e.kind == "rpl" for e in result.events),
        "first_lane_change_s": next((e.time_s for e in result.events if e.kind == "pl"), None),
        "max_certificate_relative": max((cert.relative for _, cert in plans), default=None),
        "solvers": solvers,
        "fallbacks": 0,
    }
    for policy in POLICIES:
        suffix = "" if policy == "planner" else f"_{policy.replace('-', '_')}"
        out[f"max_p_collision{suffix}"] = result.runs[policy].max_p_collision
        out[f"progress{suffix}_m"] = result.progress_m(policy)
    return out, dict(result.timings_s)


KIND = register_kind(ScenarioKind(
    name="overtaking", title="Example 2: overtaking a bicycle before a T-intersection",
    config_type=OvertakingConfig, result_type=OvertakingResult, tables=("overtaking",), parse=parse_overtaking,
    to_mapping=lambda config: {"overtaking": plain_table(config, exclude=("alpha",))},
    with_alpha=lambda config, alpha: dataclasses.replace(config, alpha=alpha),
    file_key=lambda field_name: f"overtaking.{field_name}", ranges=OVERTAKING_RANGES,
    estimate=overtaking_estimate, steps=lambda _sf: 2, run=_run, judge=judge_overtaking, summary=_summary,
    report=lazy("rapq_verify.plugins._overtaking_report", "overtaking_report"),
    figures=lazy("rapq_verify.plugins._overtaking_report", "overtaking_figures"),
    recording=lazy("rapq_verify.plugins._overtaking_recording", "overtaking_recording"),
    check_report=lambda _doc: None,
    campaign=CampaignPart(
        run=_campaign_run, record=_record,
        outcomes=("status", "max_p_collision", "progress_m", "max_p_collision_always_overtake",
                  "progress_always_overtake_m", "max_p_collision_never_overtake", "progress_never_overtake_m",
                  "n_plans", "n_replans", "first_lane_change_s", "max_certificate_relative", "reach_matrices_built",
                  "wall_s"),
        metrics=("max_p_collision", "progress_m", "max_p_collision_always_overtake", "progress_always_overtake_m",
                 "max_p_collision_never_overtake", "progress_never_overtake_m", "n_plans", "n_replans",
                 "first_lane_change_s", "max_certificate_relative"),
        rate=("violations", "violated the property"),
        counted=lambda record: record["status"] == "violated",
        property="in every run the planner's summed collision probability stays <= tau_p in every evaluation "
                 "interval, every plan certified",
        one_seed=True,
        share=lambda sf: (_prediction_key(sf.config), lambda: ((), transition_matrices(build_overtaking(sf.config)))),
        check_record=schemas.overtaking_record_problem,
        margin=("max_p_collision", "largest summed collision probability per interval [-]",
                "The planner's largest per-interval collision probability (Althoff et al. 2009) over the runs of "
                "each variant.", False),
        columns=(("median largest p", "max_p_collision"), ("median progress [m]", "progress_m"),
                 ("always-overtake largest p", "max_p_collision_always_overtake"))),
    run_time_s=lambda sf: 3.0 * sf.config.horizon_s,
    html={"events": lazy("rapq_verify.plugins._overtaking_report", "events_html"),
          "glossary_skip": frozenset({"safety states", "space-time grid", "env / pl / rpl"}),
          "witness_drawn": False}))
