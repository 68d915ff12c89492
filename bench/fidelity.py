"""Physical fidelity of the Example 1 loop: do the plans the FCU checks match what the car does?

Runs (or resumes) the campaign ``rapq_verify/campaigns/fidelity.toml`` -- Example 1 with
the paper's parameters, seeds 0-99 for alpha = 0 and alpha = 0.2 -- through the same code
as ``rapq-verify campaign``, then prints one table row per figure:

* the median (and 95th percentile, max) of |plan - tracked| lateral deviation over all
  runs and tracking samples;
* the share of plans the FCU finds infeasible at the instant they are made;
* collisions per alpha with the 95 % Wilson interval;
* the lateral spread (mean width of the 10-90 % band of y over time) per batch of 10
  seeds, and in how many batches risk averse is below risk neutral;
* the first-detection times (first FCU flag) beside the paper's "about 4 s";
* speed: the median replan cycle (local manoeuvre MDP + solve + plan), the median wall
  time of a 12 s run, and building the measured success probabilities, each beside a
  baseline measured in this run (the paper's one-column MDP plan; a cached lookup).

Usage: ``python bench/fidelity.py [--out DIR] [--workers N] [--seeds 100]``. The campaign
directory is kept (default ``fidelity-campaign/``), so a second call only re-reads it.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

try:
    import _bench
except ModuleNotFoundError:     # a pool worker re-importing this script: sys.path is already fixed
    pass

import numpy as np
from scipy.stats import binomtest

from rapq_verify.campaign import parse_campaign, run_campaign

PAPER_FIRST_DETECTION_S = 4.0
"""The paper's Example 1 text: the FCU flags an infeasible plan at about t = 4 s."""


def _records(out: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))]


def _row(name: str, value: str, note: str = "") -> None:
    print(f"| {name} | {value} | {note} |")


def _spread(runs: list[dict]) -> float:
    y = np.vstack([np.asarray(r["y_m"], dtype=float) for r in runs])
    q10, q90 = np.quantile(y, [0.1, 0.9], axis=0)
    return float(np.mean(q90 - q10))


def _speed() -> tuple[float, float, float, float]:
    """Median replan cycle (manoeuvre MDP, and the paper's grid as baseline), success-rate build, cached lookup."""
    import hybrid
    from rapq_verify import manoeuvres
    from rapq_verify.highway import highway_local_mdp, paper_highway
    from rapq_verify.pipeline import HighwaySettings, plan_waypoints
    from rapq_verify.planner import plan_path, solve

    scenario, settings = paper_highway(), HighwaySettings()
    ego, vehicles, tracker = scenario.initial_state(), scenario.predicted(), hybrid.LateralTracker()
    manoeuvres.measure_controller.cache_clear()
    t0 = time.perf_counter()
    manoeuvres.controller_model(scenario.grid, tracker, ego.speed_mps, n_runs=settings.success_runs,
                                yaw_accel_noise=settings.lateral_noise, dt_s=settings.dt_s)
    build_s = time.perf_counter() - t0
    lookup_s = _bench.median_s(lambda: manoeuvres.controller_model(
        scenario.grid, tracker, ego.speed_mps, n_runs=settings.success_runs,
        yaw_accel_noise=settings.lateral_noise, dt_s=settings.dt_s), 20)
    rng = np.random.default_rng(0)
    cycle_s = _bench.median_s(lambda: plan_waypoints(scenario, settings, ego, vehicles, rng, tracker), 20)

    def paper_cycle() -> None:
        mdp, cell = highway_local_mdp(scenario, ego.x_m, ego.y_m, ego.speed_mps, vehicles, settings.thresholds)
        plan_path(mdp, solve(mdp, settings.alpha), cell)

    return cycle_s, _bench.median_s(paper_cycle, 20), build_s, lookup_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("fidelity-campaign"))
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--seeds", type=int, default=100)
    args = parser.parse_args()
    text = (Path(__file__).resolve().parent.parent / "rapq_verify" / "campaigns" / "fidelity.toml").read_text()
    text = text.replace("seeds = 100", f"seeds = {args.seeds}")
    spec = parse_campaign(text, "fidelity.toml")
    t0 = time.perf_counter()
    run_campaign(spec, args.out, workers=args.workers)
    wall = time.perf_counter() - t0
    records = _records(args.out)
    alpha_of = {v["index"]: float(v["alpha"]) for v in json.loads((args.out / "report.json").read_text())["variants"]}
    by_alpha: dict[float, list[dict]] = {}
    for r in records:
        if "collided" in r:
            by_alpha.setdefault(alpha_of[r["variant"]], []).append(r)
    for runs in by_alpha.values():
        runs.sort(key=lambda r: r["seed"])
    print(f"campaign: {len(records)} runs in {args.out}/ ({wall:.0f} s this call)\n")
    print("| figure | value | target / note |")
    print("|---|---|---|")
    dev = np.concatenate([np.asarray(r["tracking_deviation_m"], dtype=float) for r in records if "collided" in r])
    _row("median abs(plan - tracked) lateral [m]", f"{np.median(dev):.3f} (p95 {np.quantile(dev, 0.95):.3f}, "
         f"max {dev.max():.3f})", "<= 0.3 m")
    for alpha, runs in sorted(by_alpha.items()):
        plans = sum(r["n_plans"] for r in runs)
        bad = sum(r["n_infeasible_at_creation"] for r in runs)
        _row(f"plans infeasible when made, alpha = {alpha:g}", f"{bad}/{plans} = {bad / max(plans, 1):.1%}", "<= 5 %")
    for alpha, runs in sorted(by_alpha.items()):
        hits = sum(bool(r["collided"]) for r in runs)
        ci = binomtest(hits, len(runs)).proportion_ci(confidence_level=0.95, method="wilson")
        _row(f"collisions, alpha = {alpha:g}", f"{hits}/{len(runs)}, 95 % Wilson [{ci.low:.3f}, {ci.high:.3f}]",
             "0 in 100")
    if 0.0 in by_alpha and 0.2 in by_alpha:
        neutral, averse = by_alpha[0.0], by_alpha[0.2]
        batches = min(len(neutral), len(averse)) // 10
        pairs = [(_spread(averse[10 * b:10 * b + 10]), _spread(neutral[10 * b:10 * b + 10])) for b in range(batches)]
        below = sum(a < n for a, n in pairs)
        text = ", ".join(f"{a:.2f}/{n:.2f}" for a, n in pairs)
        _row("lateral spread averse/neutral per batch of 10 [m]", text, f"averse below in {below} of {batches} (>= 9 of 10)")
    for alpha, runs in sorted(by_alpha.items()):
        first = [r["first_infeasible_s"] for r in runs if r["first_infeasible_s"] is not None]
        if first:
            q = np.quantile(first, [0.1, 0.5, 0.9])
            value = f"{len(first)}/{len(runs)} runs flag; median {q[1]:.2f} s (10-90 %: {q[0]:.2f}-{q[2]:.2f} s)"
        else:
            value = f"0/{len(runs)} runs flag"
        _row(f"first FCU detection, alpha = {alpha:g}", value, f"paper: about {PAPER_FIRST_DETECTION_S:g} s")
    final = np.array([r["final_speed_mps"] for r in records if "collided" in r])
    _row("final speed [m/s]", f"min {final.min():.2f}, median {np.median(final):.2f}; "
         f"{int((final <= 2.5).sum())} runs end at the 2 m/s floor", "no crawling at the speed floor")
    ks = sorted({k for r in records if "collided" in r for k in r["lane_change_columns"]})
    _row("lane-change columns k seen", ", ".join(map(str, ks)), "derived from the tracked vehicle")
    plan_s = [s for r in records if "collided" in r for s in r["plan_s"]]
    walls = [r["timings_s"]["wall"] for r in records if "collided" in r]
    cycle_s, paper_s, build_s, lookup_s = _speed()
    _row("replan cycle in runs (median) [ms]", f"{1e3 * statistics.median(plan_s):.2f}", "<= 10 ms")
    _row("replan cycle at t = 0 (median of 20) [ms]", f"{1e3 * cycle_s:.2f}",
         f"paper's one-column MDP: {1e3 * paper_s:.2f} ms (ratio {cycle_s / paper_s:.2f})")
    _row("12 s run, wall (median) [s]", f"{statistics.median(walls):.3f}", "<= 0.5 s")
    _row("measured success probabilities, build [s]", f"{build_s:.3f}",
         f"<= 2 s; cached lookup {1e6 * lookup_s:.1f} us")


if __name__ == "__main__":
    main()
