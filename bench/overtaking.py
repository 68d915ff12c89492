"""Example 2's planner against the oracle of "a safe overtaking exists": the confusion table.

For every variant of the oracle's grid (side-car initial position x right-turn weight,
docs/overtaking-oracle.md) the planner runs Example 2 (``build_overtaking`` +
``run_overtaking`` with ``side_car_initial_s_m`` and ``p_turn_right`` set) and its run is
judged by the oracle's own rules (``OvertakingOracle.judge_run``): does it overtake (out,
back in lane by the end, ahead of the bicycle's 99% front), and its largest per-interval
Monte Carlo collision probability. Prints the per-variant table, the confusion table
(oracle decision x planner overtakes) and the medians of one Example 2 run. With
``--experiments N`` each variant also runs N seeded experiments (realised traffic observed
at every update, ``run_experiment``): their overtakings and collisions per variant and in
total, and the median time of an experiment. Usage:
``python bench/overtaking.py [--samples N] [--start-step S] [--experiments N]``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import _bench  # noqa: F401  first: keeps bench/ off sys.path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository: tests.rapq_verify.overtaking_oracle

from rapq_verify.overtaking import OvertakingConfig, build_overtaking, run_overtaking
from tests.rapq_verify.overtaking_oracle import (
    GRID_POSITIONS_M,
    GRID_TURN_WEIGHTS,
    OracleSettings,
    OvertakingOracle,
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=4000, help="oracle trajectories per set and hypothesis")
    parser.add_argument("--start-step", type=float, default=0.05, help="oracle's spacing of lane-change starts [s]")
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--experiments", type=int, default=0, help="seeded experiments per variant (0: none)")
    args = parser.parse_args()
    base = OvertakingConfig()
    settings = OracleSettings(n_samples=args.samples, start_step_s=args.start_step, seed=args.seed)
    t0 = time.perf_counter()
    oracle = OvertakingOracle(base, settings)
    rows, run_s = [], []
    confusion: dict[tuple[str, bool], int] = {}
    for s0 in GRID_POSITIONS_M:
        verdicts = oracle.verdicts(s0, GRID_TURN_WEIGHTS)
        for verdict in verdicts:
            w = verdict.turn_weight
            cfg = oracle.variant_config(s0, w)
            t1 = time.perf_counter()
            result = run_overtaking(build_overtaking(cfg), range(args.experiments))
            run_s.append(time.perf_counter() - t1)
            run = result.runs["planner"]
            judged = oracle.judge_run(s0, w, run.times_s, run.s_m, run.d_m)
            key = (verdict.decision, judged.overtakes)
            confusion[key] = confusion.get(key, 0) + 1
            rows.append((s0, w, verdict.decision, judged, run, result.experiments))
    total = time.perf_counter() - t0
    print("| side car s0 [m] | w | oracle | planner overtakes | planner's largest MC p (<= upper) | end s [m] |"
          " experiments: overtake | collide |")
    print("|---|---|---|---|---|---|---|---|")
    for s0, w, decision, judged, run, experiments in rows:
        n = len(experiments)
        print(f"| {s0:g} | {w:g} | {decision} | {'yes' if judged.overtakes else 'no'} | "
              f"{judged.p_max:.4f} (<= {judged.p_upper:.4f}) | {run.progress_m:.1f} | "
              f"{sum(e.overtakes for e in experiments)}/{n} | {sum(e.collision_s is not None for e in experiments)}/{n} |")
    print()
    print("| oracle \\ planner | overtakes | does not |")
    print("|---|---|---|")
    for decision in ("exists", "none", "undecided"):
        print(f"| {decision} | {confusion.get((decision, True), 0)} | {confusion.get((decision, False), 0)} |")
    exists = confusion.get(("exists", True), 0) + confusion.get(("exists", False), 0)
    rate = confusion.get(("exists", True), 0) / exists if exists else float("nan")
    print()
    print(f"planner overtakes in {confusion.get(('exists', True), 0)}/{exists} = {rate:.0%} of the variants where a "
          f"safe overtaking exists (target >= 90%) and in {confusion.get(('none', True), 0)} where none exists "
          "(target 0)")
    unsafe = sum(1 for _, _, _, j, _, _ in rows if j.p_upper > base.thresholds.tau_p)
    print(f"planner runs whose Monte Carlo upper bound exceeds tau_p = {base.thresholds.tau_p:g} in some interval: "
          f"{unsafe}/{len(rows)}")
    print(f"one Example 2 build + run (planner, both baselines, {args.experiments} experiments): median "
          f"{statistics.median(run_s):.3f} s; whole bench {total:.1f} s")
    every = [e for row in rows for e in row[5]]
    if every:
        for decision in ("exists", "none", "undecided"):
            mine = [e for row in rows if row[2] == decision for e in row[5]]
            if mine:
                print(f"experiments where the oracle says {decision}: {sum(e.overtakes for e in mine)}/{len(mine)} "
                      f"overtake, {sum(e.collision_s is not None for e in mine)}/{len(mine)} collide")
        print(f"one experiment: median {statistics.median(e.timings_s['total'] for e in every):.3f} s "
              f"(RAU {statistics.median(e.timings_s['rau'] for e in every):.3f} s)")


if __name__ == "__main__":
    main()
