"""Oracle benchmark: "a safe overtaking exists" over Example 2's side-car grid (independent of the planner).

For every side-car initial position (the centre of its 10 m initial interval along its
paths) and right-turn weight, the oracle of ``tests/rapq_verify/overtaking_oracle.py``
searches the ego's lane-change start times and return gaps and judges each by Monte Carlo
collision probability per 0.5 s interval against ``tau_p`` (docs/overtaking-oracle.md).
Prints the markdown table (decision, best start time, its largest per-interval estimate
and Wilson upper bound, both from the confirmation set) and medians of the run time: the
set-up (bicycle, candidates, bicycle collisions; shared by the grid), one side-car
position (all weights), the whole grid. Usage:
``python bench/overtaking_oracle.py [--samples N] [--start-step S] [--repeats R]``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import _bench  # noqa: F401  first: keeps bench/ off sys.path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository: tests.rapq_verify.overtaking_oracle

from rapq_verify.overtaking import OvertakingConfig
from tests.rapq_verify.overtaking_oracle import (
    GRID_POSITIONS_M as POSITIONS_M,
    GRID_TURN_WEIGHTS as TURN_WEIGHTS,
    OracleSettings,
    OracleVerdict,
    OvertakingOracle,
)


def _cell(v: OracleVerdict) -> str:
    if v.start_s is None:
        return f"{v.decision} (no overtaking)"
    return f"{v.decision} {v.start_s:.2f} s / {v.return_gap_m:+.0f} m, {v.p_max:.4f} (<= {v.p_upper:.4f})"


def run_grid(config: OvertakingConfig, settings: OracleSettings) -> tuple[dict[float, tuple[OracleVerdict, ...]],
                                                                          float, list[float], OvertakingOracle]:
    """One pass over the grid: verdicts, set-up seconds, seconds per position."""
    t0 = time.perf_counter()
    oracle = OvertakingOracle(config, settings)
    setup = time.perf_counter() - t0
    verdicts, per_position = {}, []
    for s in POSITIONS_M:
        t1 = time.perf_counter()
        verdicts[s] = oracle.verdicts(s, TURN_WEIGHTS)
        per_position.append(time.perf_counter() - t1)
    return verdicts, setup, per_position, oracle


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=4000, help="trajectories per set and side-car hypothesis")
    parser.add_argument("--start-step", type=float, default=0.05, help="spacing of the lane-change start times [s]")
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--repeats", type=int, default=1, help="passes over the whole grid (medians)")
    args = parser.parse_args()
    config = OvertakingConfig()
    settings = OracleSettings(n_samples=args.samples, start_step_s=args.start_step, seed=args.seed)
    setups, positions, totals = [], [], []
    verdicts: dict[float, tuple[OracleVerdict, ...]] = {}
    oracle = None
    for _ in range(max(args.repeats, 1)):
        t0 = time.perf_counter()
        verdicts, setup, per_position, oracle = run_grid(config, settings)
        totals.append(time.perf_counter() - t0)
        setups.append(setup)
        positions.extend(per_position)
    assert oracle is not None
    every, over = oracle.all_candidates, oracle.ego
    print(f"overtaking oracle: Example 2 (ego {config.ego_speed_mps:g} m/s, {config.horizon_s:g} s, "
          f"tau_p = {oracle.tau_p:g}), {settings.n_samples} trajectories per set and side-car hypothesis, "
          f"z = {settings.z:g}, seed {settings.seed}")
    floor = settings.z ** 2 / (settings.n_samples + settings.z ** 2)
    print(f"smallest upper bound possible (no collision in a set): {floor:.4f}"
          + ("" if floor <= oracle.tau_p else " > tau_p: 'exists' is out of reach, raise --samples"))
    print(f"candidates: {every.n} = {every.n // len(settings.return_gaps_m)} start times (every "
          f"{settings.start_step_s:g} s) x {len(settings.return_gaps_m)} return gaps "
          f"({min(settings.return_gaps_m):+g}..{max(settings.return_gaps_m):+g} m); {over.n} overtake "
          f"(start <= {over.start_s.max():.2f} s)")
    print()
    print("cell: decision, best start t0 / return gap, its largest per-interval collision probability "
          "(<= Wilson upper bound), set B")
    print()
    print("| side car s0 [m] | " + " | ".join(f"w = {w:g}" for w in TURN_WEIGHTS) + " |")
    print("|---|" + "---|" * len(TURN_WEIGHTS))
    for s, row in verdicts.items():
        lo, hi = row[0].side_car_initial_s_m
        print(f"| {s:g} ({lo:g}-{hi:g}) | " + " | ".join(_cell(v) for v in row) + " |")
    counts = {d: sum(v.decision == d for row in verdicts.values() for v in row) for d in ("exists", "none", "undecided")}
    print()
    print(f"variants: {sum(counts.values())}; " + ", ".join(f"{d} {n}" for d, n in counts.items()))
    print()
    print(f"run time (medians of {len(totals)} pass(es), {len(positions)} positions):")
    print(f"{'what':52s} {'median':>9s}")
    print(f"{'set-up: bicycle sets A+B, candidates, bicycle collisions':52s} {statistics.median(setups):7.2f} s")
    print(f"{'one side-car position (2 sets x 2 hypotheses, 5 weights)':52s} {statistics.median(positions):7.2f} s")
    print(f"{'whole grid (' + str(len(verdicts)) + ' positions x ' + str(len(TURN_WEIGHTS)) + ' weights)':52s} "
          f"{statistics.median(totals):7.2f} s")


if __name__ == "__main__":
    main()
