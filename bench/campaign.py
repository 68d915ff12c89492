"""Campaign throughput: runs per second serially and on the 2-process pool, measured in one run.

Each repeat runs the same campaign (``--runs`` Example 1 runs of the paper's 12 s, seeds
0, 1, ...) from scratch into a fresh directory, once serially in this process and once on
a local process pool of ``--workers`` processes (its start-up included: that is what a
user waits for). Prints the median wall time and runs/s of each, and the pool's speed-up
over the serial baseline measured in the same run. With ``--convex`` the planner solves
the convex program on a representable cost scale, and the pool is also run without
sharing the compiled programs (every worker compiles its own) to show what sharing saves.

Usage: ``python bench/campaign.py [--runs 40] [--repeats 3] [--workers 2] [--convex]``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

try:
    import _bench  # noqa: F401  first: keeps bench/ off sys.path
except ModuleNotFoundError:     # a pool worker re-importing this script: sys.path is already fixed
    pass

from rapq_verify.campaign import parse_campaign, run_campaign

_SCALED_REWARDS = ("rewards = [{dominance_ratio = 10.0, sa = {mean = 0.0, std = 1e-4}, un = {mean = 10.0, std = 1e-4}, "
                   "hr = {mean = 1.0, std = 1e-3, low = 0.0, high = 10.0}, "
                   "lr = {mean = 5e-3, std = 1e-3, low = 0.0, high = 1e-2}, tg = {mean = -10.0, std = 1e-4}}]")


def campaign_text(runs: int, convex: bool) -> str:
    sweep = f'"settings.method" = ["convex"]\n{_SCALED_REWARDS}\n' if convex else ""
    return f'name = "bench"\nscenario = "highway"\nseeds = {runs}\n[sweep]\nalpha = [0.2]\n{sweep}'


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--convex", action="store_true", help="plan with the convex program (representable costs)")
    args = parser.parse_args()
    spec = parse_campaign(campaign_text(args.runs, args.convex), "bench.toml")
    cases = [("serial", dict(backend="serial")), (f"pool x{args.workers}", dict(backend="pool", workers=args.workers))]
    if args.convex:
        cases.append((f"pool x{args.workers}, no sharing",
                      dict(backend="pool", workers=args.workers, share_artefacts=False)))
    walls: dict[str, list[float]] = {name: [] for name, _ in cases}
    reports: dict[str, bytes] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):
            for name, kwargs in cases:
                out = Path(tmp) / f"{name}-{r}".replace(" ", "_")
                t0 = time.perf_counter()
                run_campaign(spec, out, **kwargs)
                walls[name].append(time.perf_counter() - t0)
                reports.setdefault(name, (out / "report.json").read_bytes())
    same = len(set(reports.values())) == 1
    base = statistics.median(walls["serial"])
    print(f"campaign of {spec.n_runs} Example 1 runs ({'convex program' if args.convex else 'value iteration'}), "
          f"medians of {args.repeats} repeats; report.json identical across backends: {same}")
    print(f"{'backend':<24}{'wall [s]':>10}{'runs/s':>10}{'vs serial':>11}")
    for name, _ in cases:
        wall = statistics.median(walls[name])
        print(f"{name:<24}{wall:>10.2f}{spec.n_runs / wall:>10.2f}{base / wall:>10.2f}x")


if __name__ == "__main__":
    main()
