"""highway-env campaign: crash rates, speed and lane changes of the planner and of IDM + MOBIL; the monitor.

Run from the repository root (highway-env installed: ``pip install -e '.[highway-env]'``)::

    SDL_VIDEODRIVER=dummy PYTHONPATH=. python bench/highway_env.py --seeds 50 --jsonl out/hwenv.jsonl

Over seeds x densities {1, 2} on highway-fast-v0 (4 lanes, 50 vehicles, 40 s, 5 Hz):

* ego policies: the risk-averse planner (alpha = 0.2), the risk-neutral planner (alpha = 0)
  and highway-env's IDM + MOBIL: crash rate with its Wilson interval (95 %), mean speed,
  lane changes per episode; the paired effect of alpha on crashes (exact McNemar test on
  the same seeds);
* the monitor (RAU + FCU beside the policy): its recall on the crashing episodes of the
  constant-IDLE policy and of IDM + MOBIL (flagged at a decision before the crash), and its
  false-alarm rate on the IDM + MOBIL episodes that do not crash;
* speed: the planner's time per decision (median), env steps per second with and without
  the monitor (IDM + MOBIL on the same seeds, measured in this run; their ratio).

Every episode is appended to ``--jsonl`` as it ends; a rerun with the same file resumes.
"""

from __future__ import annotations

import _bench  # noqa: F401  (first: takes bench/ off sys.path, where this file would shadow highway_env)

import argparse
import json
import math
import os
import statistics
import time
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

from scipy.stats import binomtest

from rapq_verify.highway_env import HighwayEnvConfig, make_env, run_episode
from rapq_verify.report import wilson_interval

POLICIES = {"planner a=0.2": ("planner", 0.2), "planner a=0": ("planner", 0.0), "IDM+MOBIL": ("idm", 0.2)}


def _config(policy: str, alpha: float, density: float, duration_s: float, monitor: bool) -> HighwayEnvConfig:
    return HighwayEnvConfig(env_id="highway-fast-v0", lanes_count=4, vehicles_count=50, vehicles_density=density,
                            duration_s=duration_s, policy_frequency_hz=5.0, policy=policy, alpha=alpha,
                            monitor=monitor)


def _load(path: Path) -> dict[tuple, dict]:
    done = {}
    if path.exists():
        for line in path.read_text().splitlines():
            if line.strip():
                row = json.loads(line)
                done[(row["label"], row["density"], row["seed"], row["monitor"])] = row
    return done


def _run(path: Path, done: dict, label: str, policy: str, alpha: float, density: float, seeds: range,
         duration_s: float, monitor: bool, summary_only: bool = False) -> list[dict]:
    config = _config(policy, alpha, density, duration_s, monitor)
    env = None
    rows = []
    for seed in seeds:
        key = (label, density, seed, monitor)
        if key not in done and summary_only:
            continue
        if key not in done:
            env = make_env(config) if env is None else env
            t0 = time.perf_counter()
            e = run_episode(config, seed, env=env)
            row = {"label": label, "density": density, "seed": seed, "monitor": monitor, "wall_s": time.perf_counter() - t0,
                   "env_s": e.env_s, "monitor_s": e.monitor_s, "planner_s": list(e.planner_s), **e.summary()}
            with path.open("a") as f:
                f.write(json.dumps(row) + "\n")
            done[key] = row
            print(f"  {label:14s} density {density:g} seed {seed:3d}: crashed {e.crashed!s:5s} "
                  f"speed {e.mean_speed_mps:5.2f} lane changes {e.lane_changes:2d} flags {len(e.flags):3d} "
                  f"({row['wall_s']:.1f} s)", flush=True)
        rows.append(done[key])
    if env is not None:
        env.close()
    return rows


def _wilson(k: int, n: int) -> str:
    lo, hi = wilson_interval(k, n, 0.95)
    return f"{k}/{n} [{lo:.3f}, {hi:.3f}]"


def _mcnemar(a: list[dict], b: list[dict]) -> str:
    """Exact McNemar test on paired seeds: crashes of a only (b10) vs of b only (b01)."""
    by_seed = {r["seed"]: r["crashed"] for r in b}
    b10 = sum(r["crashed"] and not by_seed[r["seed"]] for r in a)
    b01 = sum(by_seed[r["seed"]] and not r["crashed"] for r in a)
    p = binomtest(b10, b10 + b01, 0.5).pvalue if b10 + b01 else 1.0
    return f"discordant pairs: {b10} crash at alpha 0.2 only, {b01} at alpha 0 only; exact McNemar p = {p:.3f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--densities", type=float, nargs="+", default=[1.0, 2.0])
    parser.add_argument("--duration-s", type=float, default=40.0)
    parser.add_argument("--speed-seeds", type=int, default=5, help="IDM episodes timed with and without the monitor")
    parser.add_argument("--jsonl", type=Path, default=Path("out/bench-highway-env.jsonl"))
    parser.add_argument("--summary-only", action="store_true",
                        help="run nothing: summarise the episodes already in --jsonl")
    parser.add_argument("--only", nargs="+", default=None, help="run only these rows (e.g. 'planner a=0.2' IDLE); "
                                                                 "no summary")
    args = parser.parse_args()
    args.jsonl.parent.mkdir(parents=True, exist_ok=True)
    done = _load(args.jsonl)
    seeds = range(args.seeds)
    table, idle, idm = {}, [], []
    for density in args.densities:
        for label, (policy, alpha) in POLICIES.items():
            monitor = policy == "idm"             # the monitor's false alarms are judged on IDM + MOBIL
            if args.only is None or label in args.only:
                table[(label, density)] = _run(args.jsonl, done, label, policy, alpha, density, seeds,
                                               args.duration_s, monitor, args.summary_only)
        if args.only is None or "IDLE" in args.only:
            idle += _run(args.jsonl, done, "IDLE", "idle", 0.2, density, seeds, args.duration_s, True,
                         args.summary_only)
        if args.only is None:
            idm += table[("IDM+MOBIL", density)]
    if args.only is not None:
        return
    speed_seeds = range(args.speed_seeds)
    timed = {m: _run(args.jsonl, done, "IDM timing", "idm", 0.2, args.densities[0], speed_seeds, args.duration_s, m,
                     args.summary_only) for m in (False, True)}

    print(f"\nhighway-fast-v0, 4 lanes, 50 vehicles, {args.duration_s:g} s at 5 Hz, seeds from 0 (n per row)")
    print(f"{'policy':14s} {'density':>7s}  {'crashes [Wilson 95 %]':26s} {'mean speed m/s':>14s} "
          f"{'lane changes/ep':>15s}")
    for (label, density), rows in table.items():
        if not rows:
            continue
        crashes = sum(r["crashed"] for r in rows)
        speed = statistics.mean(r["mean_speed_mps"] for r in rows)
        changes = statistics.mean(r["lane_changes"] for r in rows)
        print(f"{label:14s} {density:7g}  {_wilson(crashes, len(rows)):26s} {speed:14.2f} {changes:15.2f}")
    for density in args.densities:
        averse, neutral = table[("planner a=0.2", density)], table[("planner a=0", density)]
        paired = {r["seed"] for r in averse} & {r["seed"] for r in neutral}
        print(f"alpha effect, density {density:g}, {len(paired)} paired seeds: "
              + _mcnemar([r for r in averse if r["seed"] in paired], [r for r in neutral if r["seed"] in paired]))
    for name, rows in (("IDLE", idle), ("IDM+MOBIL", idm)):
        crashed = [r for r in rows if r["crashed"]]
        hit = sum(bool(r["flagged_before_crash"]) for r in crashed)
        leads = [r["lead_time_s"] for r in crashed if r["lead_time_s"] is not None]
        lead = (f"; flagged without a break up to the crash: {len(leads)}, median lead {statistics.median(leads):.1f} s"
                if leads else "")
        print(f"monitor recall on {name} crashes: {_wilson(hit, len(crashed)) if crashed else '0/0'}{lead}")
    if not idm:
        return
    calm = [r for r in idm if not r["crashed"]]
    false = sum(bool(r["flags"]) for r in calm)
    print(f"monitor false alarms on non-crashing IDM+MOBIL episodes: {_wilson(false, len(calm))}")
    decisions = [t for (label, _d), rows in table.items() if label.startswith("planner") for r in rows
                 for t in r["planner_s"]]
    print(f"planner time per decision: median {1e3 * statistics.median(decisions):.2f} ms over {len(decisions)} "
          f"decisions")
    rates = {}
    for m, rows in timed.items():
        steps = sum(r["steps"] for r in rows)
        rates[m] = steps / sum(r["wall_s"] for r in rows) if rows else math.nan   # the loop: observe, step, monitor
    if all(timed.values()):
        print(f"env steps/s: {rates[False]:.1f} alone, {rates[True]:.1f} with the monitor "
              f"(ratio {rates[True] / rates[False]:.2f}; IDM+MOBIL, {len(timed[True])} seeds)")
    steps = sum(r["steps"] for r in idm)
    wall, mon = sum(r["wall_s"] for r in idm), sum(r["monitor_s"] for r in idm)
    print(f"within the monitored IDM+MOBIL episodes: {steps / (wall - mon):.1f} steps/s without the monitor's "
          f"share, {steps / wall:.1f} with it (ratio {(wall - mon) / wall:.2f})")


if __name__ == "__main__":
    main()
