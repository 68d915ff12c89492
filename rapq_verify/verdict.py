"""The verdict of a scenario's results: one judgement for the exit code and the report.

Example 1 (:class:`~rapq_verify.kinds.HighwayResult`): *violated* when the ego's
footprint met an actual vehicle's (exact geometry) in any run of any variant, the witness
being the earliest collision; otherwise *failed* when a plan carries no finite
certificate (never a verdict without one), else *verified*. The first infeasible FCU
check (:math:`\\Delta = +`, which triggers a replan) is reported with its witness whatever
the verdict. Example 2 (:class:`~rapq_verify.overtaking.OvertakingResult`): *violated* when the
planner's summed collision probability (Althoff et al. 2009) exceeds the RAU's
high-risk threshold ``tau_p`` in some evaluation interval, the witness being the first, or
when one of its experiments against realised traffic collides, the witness being the
earliest collision.

Exit codes: 0 verified, 1 violated, 2 failed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal, Mapping

import numpy as np

from .kinds import HighwayResult, kind_of
from .overtaking import OvertakingResult
from .pipeline import HighwayRun, HighwayRuns

__all__ = ["Judgement", "judge", "judge_highway", "judge_overtaking"]

_CODES = {"verified": 0, "violated": 1, "failed": 2}


@dataclass(frozen=True, slots=True)
class Judgement:
    """A verdict, its one-line summary, the property checked and the witness.

    ``extra`` holds further report entries (Example 1: ``first_infeasible``).
    """

    status: Literal["verified", "violated", "failed"]
    summary: str
    property: str
    witness: dict | None
    extra: Mapping[str, Any] = field(default_factory=dict)

    @property
    def code(self) -> int:
        """The exit code: 0 verified, 1 violated, 2 failed."""
        return _CODES[self.status]

    def report_entry(self) -> dict:
        """The ``verdict`` section of a report."""
        return {"status": self.status, "property": self.property, "witness": self.witness, **self.extra}


def judge(result: object) -> Judgement:
    """Judge a scenario's result by its kind (:func:`rapq_verify.kinds.kind_of`; see the module docstring)."""
    return kind_of(result).judge(result)


def _n(count: int, noun: str) -> str:
    return f"{count} {noun}" + ("" if count == 1 else "s")


def _ego_at(run: HighwayRun, k: int) -> dict[str, float]:
    """The ego's pose and speed at sample ``k`` of a highway run, for a witness."""
    return {"x_m": run.x_m[k], "y_m": run.y_m[k], "yaw_rad": run.yaw_rad[k], "speed_mps": run.speed_mps[k]}


def judge_highway(result: HighwayResult) -> Judgement:
    """Example 1: collisions, then certificates; the first FCU infeasibility as an extra."""
    variants = result.distinct()              # alpha = 0: "averse" and "neutral" may be the same runs
    order = {name: i for i, name in enumerate(variants)}
    prop = ("no run's ego footprint meets an actual vehicle's footprint (exact geometry) or leaves the road, "
            "every plan certified")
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
                   f"({_n(len(collided), 'colliding run')})")
        return Judgement("violated", summary, prop, witness, {"first_infeasible": first})
    departed = [(r.first_off_road_s, order[name], name, r) for name, runs in variants.items() for r in runs.runs
                if r.first_off_road_s is not None]
    if departed:
        t, _, name, run = min(departed, key=lambda c: (c[0], c[1], c[3].seed))
        k = int(np.argmin(np.abs(run.time_s - t)))
        witness = {"type": "road departure", "variant": name, "seed": run.seed, "time_s": t,
                   "ego": _ego_at(run, k)}
        summary = (f"violated: the ego leaves the road at t = {t:.2f} s in the risk {name} run with seed {run.seed} "
                   f"({_n(len(departed), 'run')} off the road)")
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
    summary = f"verified: no collision in {_n(n_runs, 'run')}, {_n(len(plans), 'plan')} certified"
    return Judgement("verified", summary, prop, None, {"first_infeasible": first})


def _first_infeasible(variants: Mapping[str, HighwayRuns], order: Mapping[str, int]) -> dict | None:
    infeasible = [(rec.time_s, order[name], name, r, rec) for name, runs in variants.items()
                  for r in runs.runs for rec in r.fcu if not rec.feasible]
    if not infeasible:
        return None
    _t, _, name, run, rec = min(infeasible, key=lambda c: (c[0], c[1], c[3].seed))
    bad = rec.nominal if not rec.nominal.feasible else rec.tube
    w = bad.witness
    return {"variant": name, "seed": run.seed, "time_s": rec.time_s, "plan_created_s": rec.plan_created_s,
            "checked": "tracked footprint" if bad is rec.nominal else "reach tube",
            "p_violation": bad.p_violation, "p_threshold": bad.p_threshold, "n_overlaps": bad.n_overlaps,
            "n_risk_boxes": rec.n_risk_boxes,
            "witness": None if w is None else {"time_s": w.time_s, "footprint_index": w.footprint_index,
                                               "box_index": w.box_index, "cell": list(w.cell),
                                               "p_collision": w.p_collision, "ego_xy_m": list(w.ego_xy_m)}}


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
