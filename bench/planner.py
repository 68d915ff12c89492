"""Planner benchmark on the paper's 11 x 39 x 3 grid (alpha = 0.2, gamma = 0.3).

Prints a table of medians: value iteration with its certificate (at the paper's cost
magnitudes, and on the representable instance with costs scaled by 1e-3), the convex
program (build and first solve, then a re-solve through Parameters with changed costs)
on the representable instance, and the ratios against value iteration measured in the
same run. Usage: ``python bench/planner.py [--repeats N]``.
"""

from __future__ import annotations

import argparse

from _bench import median_s  # first: keeps bench/ off sys.path

import numpy as np

from rapq_verify.errors import RangeError
from rapq_verify.highway import paper_highway
from rapq_verify.planner import ConvexProgram, QResult, kernel_of, solve


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    alpha = 0.2
    mdp = paper_highway().mdp()
    small = mdp.with_rewards(mdp.rewards.scaled(1e-3))
    other = mdp.with_rewards(mdp.rewards.scaled(2e-3))

    solve(mdp, alpha)  # warm-up: imports, allocator
    k_small = kernel_of(small, alpha, "nested")
    ConvexProgram(k_small).solve(k_small)

    rows = []
    vi_paper = median_s(lambda: solve(mdp, alpha), args.repeats * 4)
    vi_small = median_s(lambda: solve(small, alpha), args.repeats * 4)
    ref = solve(small, alpha)

    def build_and_solve() -> QResult:
        k = kernel_of(small, alpha, "nested")
        return ConvexProgram(k).solve(k)

    build = median_s(build_and_solve, args.repeats)
    program = ConvexProgram(k_small)
    program.solve(k_small)
    kernels = [kernel_of(other, alpha, "nested"), k_small]
    flip = iter(range(10**9))
    resolve = median_s(lambda: program.solve(kernels[next(flip) % 2]), args.repeats)
    cvx = build_and_solve()
    agree = float(np.abs(cvx.q - ref.q).max() / np.abs(ref.q).max())
    try:
        solve(mdp, alpha, method="convex")
        refused = "solved"
    except RangeError as err:
        refused = f"refused, log range {err.log_range:.0f}"

    rows.append(("value iteration + certificate, costs 1e4", vi_paper, 1.0,
                 f"cert {solve(mdp, alpha).certificate.relative:.1e} rel"))
    rows.append(("value iteration + certificate, costs 1e4 x 1e-3", vi_small, vi_small / vi_paper,
                 f"cert {ref.certificate.relative:.1e} rel"))
    rows.append(("convex exact: build + solve (1,287 U variables)", build, build / vi_small,
                 f"|Q - Q_vi| {agree:.1e} rel"))
    rows.append(("convex exact: re-solve via Parameters", resolve, resolve / vi_small,
                 f"re-solve / build {resolve / build:.2f}"))
    rows.append(("convex exact at costs 1e4", float("nan"), float("nan"), refused))

    print(f"planner benchmark: 11 x 39 x 3 grid, alpha = {alpha}, gamma = {mdp.gamma}, "
          f"medians of {args.repeats}-{args.repeats * 4} runs")
    print(f"{'what':50s} {'median':>10s} {'x VI':>8s}  note")
    for name, t, ratio, note in rows:
        shown = "-" if np.isnan(t) else f"{t * 1e3:8.2f} ms"
        r = "-" if np.isnan(ratio) else f"{ratio:8.1f}"
        print(f"{name:50s} {shown:>10s} {r:>8s}  {note}")


if __name__ == "__main__":
    main()
