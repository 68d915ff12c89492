"""The measured effect of each departure from the paper (docs/paper-departures.md), in one run.

For every row of the departures table that can be switched, Example 1 is run with
rapq-verify's choice (the baseline, measured in the same run) and with the alternative
(the paper's value where it gives one), on the same seeds, and one table row per
departure is printed: collisions, plans infeasible when made, median first FCU detection,
lateral spread (10-90 % band), median |plan - tracked|, runs that braked, median progress.

Usage: ``python bench/departures.py [--seeds 20] [--alpha 0.2]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

try:
    import _bench  # noqa: F401  first: keeps bench/ off sys.path
except ModuleNotFoundError:
    pass

import numpy as np

from rapq_verify.highway import Vehicle, paper_highway
from rapq_verify.pipeline import HighwayRuns, HighwaySettings, run_many
from rapq_verify.rau import RiskThresholds
from rapq_verify.rewards import TruncatedNormal, paper_reward_model


def _figures(runs: HighwayRuns) -> dict[str, str]:
    plans = sum(len(r.plans) for r in runs.runs)
    made = sum(not f.feasible for r in runs.runs for f in r.fcu if f.time_s == f.plan_created_s)
    first = [bad.time_s for r in runs.runs if (bad := r.first_infeasible()) is not None]
    dev = np.concatenate([r.plan_deviation_m for r in runs.runs])
    return {"collisions": f"{runs.collisions}/{len(runs.runs)}",
            "infeasible when made": f"{made}/{plans}",
            "first detection": f"{np.median(first):.2f} s ({len(first)} runs)" if first else "none",
            "spread": f"{runs.lateral_spread_m:.2f} m",
            "dev": f"{np.median(dev):.3f} m" if dev.size else "-",
            "braked": f"{sum(r.speed_mps.min() < r.speed_mps[0] - 1e-6 for r in runs.runs)}",
            "progress": f"{np.median([r.x_m[-1] - r.x_m[0] for r in runs.runs]):.0f} m"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--alpha", type=float, default=0.2)
    args = parser.parse_args()
    base = HighwaySettings(alpha=args.alpha)
    paper = paper_highway()
    moving_v1 = dataclasses.replace(paper, vehicles=(Vehicle(28.0, -4.0, 2.6),) + paper.vehicles[1:])
    hr_scaled = dataclasses.replace(paper_reward_model(), hr=TruncatedNormal(1.0e2, 1.0, 0.0, 1.0e4))
    variants = [
        ("rapq-verify (baseline)", base, paper),
        ("risk neutral (alpha = 0)", dataclasses.replace(base, alpha=0.0), paper),
        ("FCU look-ahead 4 s (the old default)", dataclasses.replace(base, fcu_horizon_s=4.0), paper),
        ("traffic at constant speed (paper)", dataclasses.replace(base, speed_walk_mps=0.0), paper),
        ("vehicle 1 at 2.6 m/s (not static)", base, moving_v1),
        ("ego at 16.7 m/s (paper's text)", base, dataclasses.replace(paper, ego_speed_mps=16.7)),
        ("hr costs with mean 1e2 (other reading)", base, dataclasses.replace(paper, rewards=hr_scaled)),
        ("tau_p = 0.15 (other reading of 'tau = 15')",
         dataclasses.replace(base, thresholds=RiskThresholds(tau_p=0.15)), paper),
        ("constant success 0.95 / 0.8 (paper)", dataclasses.replace(base, controller="constant"), paper),
        ("lane change within 1.0 mu g (not 0.5)", dataclasses.replace(base, accel_fraction=1.0), paper),
        ("sampled slips executed", dataclasses.replace(base, slip_execution=True, controller="constant"), paper),
        ("no reach tube in the FCU", dataclasses.replace(base, check_tube=False), paper),
        ("gamma = 0.9 (sensitivity only, not a choice)", base, dataclasses.replace(paper, gamma=0.9)),
        ("whole 2 m cells in R_h and the MDP (paper)", dataclasses.replace(base, strips_per_row=1), paper),
        ("no shield (paper's greedy policy)", dataclasses.replace(base, shield=False), paper),
        ("neither strips nor shield", dataclasses.replace(base, strips_per_row=1, shield=False), paper),
    ]
    columns = ["collisions", "infeasible when made", "first detection", "spread", "dev", "braked", "progress"]
    print(f"Example 1, alpha = {args.alpha:g}, seeds 0-{args.seeds - 1}\n")
    print("| variant | " + " | ".join(columns) + " | wall |")
    print("|---" * (len(columns) + 2) + "|")
    for name, settings, scenario in variants:
        t0 = time.perf_counter()
        figures = _figures(run_many(args.seeds, seed=0, settings=settings, scenario=scenario))
        print(f"| {name} | " + " | ".join(figures[c] for c in columns) + f" | {time.perf_counter() - t0:.0f} s |",
              flush=True)


if __name__ == "__main__":
    main()
