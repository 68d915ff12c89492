"""End-to-end benchmark: one Example 1 replan cycle (RAU + plan + FCU) and whole runs.

Prints medians of repeated runs and ratios against the baseline measured in the same
run: the parts of the replan cycle against the whole cycle, the 12 s Example 1 run
against the time it simulates (real-time factor), the 10 s Example 2 run against the
paper's reported 1.719 s (MATLAB, i7 1.9 GHz), and each fast path of the loop against the
plain implementation it replaced, kept as the tests' oracle (``tests/hybrid/oracle.py``,
``tests/rapq_verify/oracles.py``; ratio = baseline / fast). Usage, from the repository:
``python bench/pipeline.py [--repeats N]``.
"""

from __future__ import annotations

import argparse
import functools
import statistics
import sys
from pathlib import Path

from _bench import median_s  # first: keeps bench/ off sys.path

import numpy as np

import hybrid
from rapq_verify.fcu import FeasibilityChecker, FeasibilityResult, Footprints, RiskSet
from rapq_verify.highway import HighwayScenario, _occupancy_strips, highway_occupancy_strips, paper_highway
from rapq_verify.mdp import ControllerModel, LocalMDP
from rapq_verify.planner import Plan, QResult
from rapq_verify.pipeline import (HighwaySettings, _footprints_of, assess_risk, check_plan,
                                  plan_waypoints, run_highway)
from rapq_verify.rau import cv_occupancy_strips

sys.path.append(str(Path(__file__).resolve().parent.parent))     # the oracles live with the tests
from tests.hybrid.oracle import dense_generators, stepwise_plant
from tests.rapq_verify.oracles import dense_occupancy, fresh_fcl_pairs, sat_check


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    scenario = paper_highway()
    settings = HighwaySettings()
    ego = hybrid.TABLE_II_INITIAL_STATE
    vehicles = scenario.predicted()
    tracker = hybrid.LateralTracker()
    checker = FeasibilityChecker(settings.p_threshold)
    rng = np.random.default_rng(0)

    def rau() -> RiskSet:
        _occupancy_strips.cache_clear()   # every env step sees new traffic: no cached occupancy for the RAU
        return assess_risk(scenario, settings, 0.0, ego, vehicles)

    def plan() -> tuple[np.ndarray, hybrid.LateralReference, QResult, Plan, ControllerModel, LocalMDP]:
        return plan_waypoints(scenario, settings, ego, vehicles, rng)

    risk = rau()
    reference = plan()[1]                 # the plan is the reference the car tracks

    def fcu() -> tuple[FeasibilityResult, FeasibilityResult | None, Footprints | None]:
        return check_plan(checker, tracker, settings, 0.0, ego, reference, risk)

    def cycle() -> tuple[FeasibilityResult, FeasibilityResult | None, Footprints | None]:
        r = rau()
        return check_plan(checker, tracker, settings, 0.0, ego, plan()[1], r)

    run_highway(seed=0)  # warm-up
    t_rau, t_plan, t_fcu = (median_s(f, args.repeats * 5) for f in (rau, plan, fcu))
    t_cycle = median_s(cycle, args.repeats * 5)
    seeds = iter(range(10**6))
    runs = []

    def one_run() -> None:
        runs.append(run_highway(seed=next(seeds), settings=settings))

    t_run = median_s(one_run, args.repeats)
    plan_s = statistics.median(p.solve_s for r in runs for p in r.plans)
    parts = {k: statistics.median(r.timings_s[k] for r in runs) for k in ("rau", "plan", "fcu")}

    rows = [
        ("RAU (occupancy 39 x 11 x 39, R_h)", t_rau, t_rau / t_cycle, ""),
        ("plan (manoeuvre MDP + VI + certificate + path)", t_plan, t_plan / t_cycle, "replan at t = 0"),
        ("FCU (tracked footprint + reach tube, FCL)", t_fcu, t_fcu / t_cycle, f"{len(risk)} R_h boxes"),
        ("replan cycle: RAU + plan + FCU", t_cycle, 1.0, ""),
        ("replan cycle in runs (plan_s, median)", plan_s, plan_s / t_cycle, "target <= 10 ms"),
        ("Example 1 run, 12 s, alpha 0.2", t_run, t_run / 12.0, "x real time; judged: run <= 250 ms"),
    ]
    rows += [(f"  of which {k} (median per run)", v, v / t_run, "share of the run") for k, v in parts.items()]
    from rapq_verify.overtaking import OvertakingConfig, build_overtaking, run_overtaking

    model = build_overtaking(OvertakingConfig())  # offline: participants, cached chains, grid
    run_overtaking(model)
    t2 = median_s(lambda: run_overtaking(model), args.repeats)
    rows.append(("Example 2 run, 10 s (RAU, plans, baselines)", t2, t2 / 1.719,
                 "x paper's 1.719 s; target <= 0.17 s"))
    print(f"pipeline benchmark: medians of {args.repeats}-{args.repeats * 5} repeats")
    print(f"{'what':46s} {'median':>11s} {'ratio':>8s}  note")
    for name, t, ratio, note in rows:
        print(f"{name:46s} {t * 1e3:8.2f} ms {ratio:8.3f}  {note}")
    print()
    fast_paths(args.repeats * 5, scenario, settings, tracker, reference, risk)


def fast_paths(repeats: int, scenario: HighwayScenario, settings: HighwaySettings, tracker: hybrid.LateralTracker,
               reference: hybrid.LateralReference, risk: RiskSet) -> None:
    """Each fast path of the loop against the plain implementation it replaced, on Example 1's t = 0 inputs."""
    ego, dt, horizon = hybrid.TABLE_II_INITIAL_STATE, settings.fcu_dt_s, settings.fcu_horizon_s
    n = round(horizon / dt)
    run = hybrid.simulate_tracking(tracker, reference, ego, horizon, dt)
    lateral, _ = stepwise_plant(tracker, reference, ego, horizon, dt)
    footprints = _footprints_of(run, 0.0, 1, hybrid.EGO_LENGTH_M, hybrid.EGO_WIDTH_M)
    checker = FeasibilityChecker(settings.p_threshold)
    pairs = {(int(f), int(b)) for f, b in checker.check(footprints, risk).pairs}
    if np.abs(run.lateral - lateral).max() > 1e-9 or pairs != fresh_fcl_pairs(footprints, risk):
        raise SystemExit("a fast path and its baseline disagree")  # they must agree before they are timed
    start = hybrid.Zonotope.box(ego.lateral, np.array([settings.tube_initial_m, 0.0, 0.0, 0.0]))
    w_bar = np.array(settings.tube_disturbance)
    d = hybrid.simulate.discretise(tracker, ego.speed_mps, dt)
    vehicles, strips = scenario.predicted(), settings.strips_per_row
    grid, _p, _s, times, dt_col = highway_occupancy_strips(scenario, ego.x_m, ego.speed_mps, vehicles, strips)
    cases = [
        (f"saturated closed loop, Table II, {n} x {dt:g} s",
         lambda: hybrid.simulate_tracking(tracker, reference, ego, horizon, dt),
         "step by step, scalar RK4", lambda: stepwise_plant(tracker, reference, ego, horizon, dt)),
        (f"FCU check, {n + 1} footprints, {len(risk)} boxes", lambda: checker.check(footprints, risk),
         "fresh FCL objects, all", lambda: fresh_fcl_pairs(footprints, risk)),
        (f"reach tube + hull, {n} steps", lambda: hybrid.reach_tube(tracker, reference, start, ego.x_m, ego.speed_mps,
                                                                   dt, n, w_bar).interval_hull(),
         "dense generators", lambda: np.abs(dense_generators(d.phi, d.gamma_w, start, w_bar, n)).sum(axis=2)),
        (f"RAU occupancy, {strips} strips per row", lambda: cv_occupancy_strips(grid, times, dt_col, vehicles, strips),
         "dense, four ndtr", lambda: dense_occupancy(grid, times, dt_col, vehicles, strips)),
    ]
    print(f"{'fast path':46s} {'median':>11s}  {'baseline':26s} {'median':>11s} {'ratio':>7s}")
    for name, fast, base_name, base in cases:
        t_fast, t_base = median_s(fast, repeats), median_s(base, max(3, repeats // 5))
        print(f"{name:46s} {t_fast * 1e3:8.3f} ms  {base_name:26s} {t_base * 1e3:8.3f} ms {t_base / t_fast:7.1f}")
    print()
    fcu_against_sat(repeats, tracker, settings, reference, risk)


def fcu_against_sat(repeats: int, tracker: hybrid.LateralTracker, settings: HighwaySettings,
                    reference: hybrid.LateralReference, risk: RiskSet) -> None:
    """The FCU check (FCL engine, numpy pre-filter) against the numpy separating-axis check of the same
    boxes (same broad phase, no FCL; tests/rapq_verify/oracles.py sat_check), judged ratio FCU / SAT <= 1.2.

    Three plans from Example 1's t = 0 state: the planner's (no overlap), holding the lane of the static
    car 1 (y = -4 m: overlaps, most decided in numpy) and the lane beside it (y = -6 m: the body's edge
    meets the car's cells, pairs near touching go to FCL's narrow phase)."""
    ego, dt, horizon = hybrid.TABLE_II_INITIAL_STATE, settings.fcu_dt_s, settings.fcu_horizon_s
    plans = [("the plan", reference), ("into car 1, y = -4 m", hybrid.LateralReference.constant(-4.0)),
             ("beside car 1, y = -6 m", hybrid.LateralReference.constant(-6.0))]
    print(f"{'FCU check of one plan (nominal footprint)':46s} {'FCU':>11s}  {'numpy SAT':>11s} {'FCU/SAT':>8s}  "
          f"pairs  to FCL")
    for name, ref in plans:
        run = hybrid.simulate_tracking(tracker, ref, ego, horizon, dt)
        fp = _footprints_of(run, 0.0, 1, hybrid.EGO_LENGTH_M, hybrid.EGO_WIDTH_M)
        checker = FeasibilityChecker(settings.p_threshold)
        result = checker.check(fp, risk)
        feasible, _pairs = sat_check(fp, risk, settings.p_threshold)
        narrow = checker.n_narrow
        if {(int(f), int(b)) for f, b in result.pairs} != fresh_fcl_pairs(fp, risk):
            raise SystemExit("the FCU and fresh FCL objects disagree")
        t_fcu = median_s(functools.partial(checker.check, fp, risk), repeats)
        t_sat = median_s(functools.partial(sat_check, fp, risk, settings.p_threshold), repeats)
        same = "same verdict" if feasible == result.feasible else "VERDICT DIFFERS"
        print(f"{name:46s} {t_fcu * 1e3:8.3f} ms  {t_sat * 1e3:8.3f} ms {t_fcu / t_sat:8.2f}  {result.n_overlaps:5d} "
              f"{narrow:6d}  ({same}; judged FCU/SAT <= 1.2)")


if __name__ == "__main__":
    main()
