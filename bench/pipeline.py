"""End-to-end benchmark: one Example 1 replan cycle (RAU + plan + FCU) and whole runs.

Prints medians of repeated runs and ratios against the baseline measured in the same
run: the parts of the replan cycle against the whole cycle, the 12 s Example 1 run
against the time it simulates (real-time factor), and the 10 s Example 2 run against the
paper's reported 1.719 s (MATLAB, i7 1.9 GHz). Usage: ``python bench/pipeline.py [--repeats N]``.
"""

from __future__ import annotations

import argparse

from _bench import median_s  # first: keeps bench/ off sys.path

import numpy as np  # noqa: E402

import hybrid  # noqa: E402
from rapq_verify.fcu import FeasibilityChecker  # noqa: E402
from rapq_verify.highway import paper_highway  # noqa: E402
from rapq_verify.pipeline import HighwaySettings, assess_risk, check_plan, plan_waypoints, run_highway  # noqa: E402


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

    def rau():
        return assess_risk(scenario, settings, 0.0, ego, vehicles)

    def plan():
        return plan_waypoints(scenario, settings, ego, vehicles, rng)

    risk = rau()
    reference = plan()[1]                 # the plan is the reference the car tracks

    def fcu():
        return check_plan(checker, tracker, settings, 0.0, ego, reference, risk)

    def cycle():
        r = rau()
        return check_plan(checker, tracker, settings, 0.0, ego, plan()[1], r)

    run_highway(seed=0)  # warm-up
    t_rau, t_plan, t_fcu = (median_s(f, args.repeats * 5) for f in (rau, plan, fcu))
    t_cycle = median_s(cycle, args.repeats * 5)
    seeds = iter(range(10**6))
    t_run = median_s(lambda: run_highway(seed=next(seeds), settings=settings), args.repeats)

    rows = [
        ("RAU (occupancy 39 x 11 x 39, R_h)", t_rau, t_rau / t_cycle, ""),
        ("plan (manoeuvre MDP + VI + certificate + path)", t_plan, t_plan / t_cycle, ""),
        ("FCU (tracked footprint + reach tube, FCL)", t_fcu, t_fcu / t_cycle, f"{len(risk)} R_h boxes"),
        ("replan cycle: RAU + plan + FCU", t_cycle, 1.0, "target <= 10 ms"),
        ("Example 1 run, 12 s, alpha 0.2", t_run, t_run / 12.0, "x real time; target <= 0.5 s"),
    ]
    from rapq_verify.overtaking import OvertakingConfig, build_overtaking, run_overtaking  # noqa: PLC0415

    model = build_overtaking(OvertakingConfig())  # offline: participants, cached chains, grid
    run_overtaking(model)
    t2 = median_s(lambda: run_overtaking(model), args.repeats)
    rows.append(("Example 2 run, 10 s (RAU, plans, baselines)", t2, t2 / 1.719,
                 "x paper's 1.719 s; target <= 0.17 s"))
    print(f"pipeline benchmark: medians of {args.repeats}-{args.repeats * 5} repeats")
    print(f"{'what':46s} {'median':>11s} {'ratio':>8s}  note")
    for name, t, ratio, note in rows:
        print(f"{name:46s} {t * 1e3:8.2f} ms {ratio:8.3f}  {note}")


if __name__ == "__main__":
    main()
