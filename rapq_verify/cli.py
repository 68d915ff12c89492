"""Command-line interface: ``rapq-verify`` (also ``python -m rapq_verify``).

Exit codes: 0 success, 1 a safety property violated (the plan ends in an unsafe cell),
2 bad input or solver failure.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

import numpy as np

from . import __version__
from .errors import VerifyError
from .highway import paper_highway
from .planner import ConvexSettings, draw_preview_samples, plan_path, solve
from .safety import SafetyState

__all__ = ["main"]

_SYMBOL = {SafetyState.SA: ".", SafetyState.UN: "X", SafetyState.HR: "H", SafetyState.LR: "l",
           SafetyState.TG: "G", SafetyState.CP: "C"}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rapq-verify", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"rapq-verify {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    plan = sub.add_parser(
        "plan", help="plan on the paper's 11 x 39 highway grid (Example 1, t = 0) and print the certificate",
        description="Build the local MDP of the paper's Example 1 at t = 0, solve the risk-averse Q "
                    "problem, print the safety map, the planned waypoints and the solver's certificate.")
    plan.add_argument("--alpha", type=float, default=None, help="risk factor alpha >= 0 (default: the paper's 0.2)")
    plan.add_argument("--gamma", type=float, default=None, help="discount factor in (0, 1] (default: the paper's 0.3)")
    plan.add_argument("--solver", choices=("vi", "convex"), default="vi",
                      help="value iteration (default) or the convex program (cvxpy + Clarabel)")
    plan.add_argument("--variant", choices=("nested", "paper"), default="nested",
                      help="nested entropic risk (default) or the paper's decomposition, eq. (13)")
    plan.add_argument("--form", choices=("exact", "relaxed"), default="exact",
                      help="min over the next action inside the expectation (default) or the paper's relaxation")
    plan.add_argument("--cost-scale", type=float, default=1.0,
                      help="multiply every cost by this factor (the paper's costs are ~1e4)")
    plan.add_argument("--samples", type=int, default=None,
                      help="solve Algorithm 1's sampled model with this many samples per (s, a)")
    plan.add_argument("--seed", type=int, default=0, help="seed of the preview samples (with --samples)")
    return parser


def _plan(args: argparse.Namespace) -> int:
    scenario = paper_highway()
    rewards = scenario.rewards if args.cost_scale == 1.0 else scenario.rewards.scaled(args.cost_scale)
    mdp = scenario.mdp().with_rewards(rewards)
    if args.gamma is not None:
        mdp = mdp.with_gamma(args.gamma)
    alpha = scenario.alpha if args.alpha is None else args.alpha
    model = mdp if args.samples is None else draw_preview_samples(mdp, args.samples, args.seed)
    result = solve(model, alpha, method=args.solver, variant=args.variant, form=args.form,
                   convex=ConvexSettings())
    start = scenario.start_cell()
    plan = plan_path(mdp, result, start)
    grid = mdp.grid
    zmap = mdp.safety_map()
    on_path = set(plan.cells)
    print(f"rapq-verify {__version__}: Example 1 highway, {grid.rows} x {grid.cols} grid, "
          f"{mdp.n_actions} actions, alpha = {alpha:g}, gamma = {mdp.gamma:g}")
    print("safety map (row 10 on top; X un, H hr, l lr, G tg, C cp, . sa; * planned path):")
    for r in range(grid.rows - 1, -1, -1):
        line = "".join("*" if (r, c) in on_path and c > 0 else _SYMBOL[SafetyState.from_code(zmap[r, c])]
                       for c in range(grid.cols))
        print(f"  {r:2d} {line}")
    print(f"plan from cell {start}: {len(plan.cells)} cells, ends: {plan.end}; cost-to-go V(s0) = {plan.expected_cost:.6g}")
    print("  actions: " + " ".join(a.value[0].upper() for a in plan.actions))
    print("  waypoints (x_m, y_m): " + ", ".join(f"({x:.2f}, {y:.2f})" for x, y in plan.waypoints_m))
    cert = result.certificate
    print(f"solver: {result.solver} [{result.status}], {result.iterations} iterations, "
          f"variant {result.variant}, form {result.form}, model {result.model}"
          + (f" (seed {result.seed})" if result.seed is not None else ""))
    print(f"certificate: ||TQ - Q||_inf = {cert.residual:.3e}, ||Q - Q*||_inf <= {cert.bound:.3e} "
          f"({cert.relative:.3e} relative), Bellman lower bound Q <= TQ: {cert.lower_bound}")
    print("timings: " + ", ".join(f"{k} {v * 1e3:.2f} ms" for k, v in result.timings_s.items()))
    if not np.isfinite(cert.bound):
        return 2
    return 1 if plan.end == "unsafe" else 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "plan":
            return _plan(args)
    except VerifyError as err:
        print(f"rapq-verify: error: {err}", file=sys.stderr)
        return 2
    return 2  # pragma: no cover - argparse requires a command


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
