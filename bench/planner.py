"""Planner benchmark: replans on the 11 x 39 x 3 grid against Storm and a plain numpy value
iteration, value iteration's growth up to 4M states, and the convex program.

Prints medians and ratios measured in the same run:

* **replan** (``solve`` of the next local MDP, one column and ``tau_env`` later, warm-started
  from the previous Q shifted by that column; kernel costs, value iteration and
  certificate included) on the paper's MDP (one-cell moves) and on the manoeuvre MDP the
  loop ships, risk neutral and at ``alpha = 0.2``, against a cold ``solve``, a plain numpy
  value iteration of the same operator (no certificate) and, risk neutral, Storm's
  optimistic value iteration on the same MDP (stormpy, bench-only dependency; the model
  is built before timing, discount as continuation probability into a sink);
* **growth**: value iteration (its kernel built) at 0.25M-4M states, and the exponent of
  time against states fitted over the sizes;
* the convex program (build and first solve, then a re-solve through Parameters).

Usage: ``python bench/planner.py [--repeats N] [--max-states N]``.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import math
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

from _bench import median_s  # first: keeps bench/ off sys.path

import numpy as np
from scipy.special import logsumexp

import hybrid
from rapq_verify.errors import RangeError
from rapq_verify.highway import HighwayScenario, PredictedVehicle, highway_local_mdp, paper_highway
from rapq_verify.mdp import GridSpec, LocalMDP, _grid_transitions
from rapq_verify.pipeline import HighwaySettings, plan_mdp
from rapq_verify.planner import ConvexProgram, Kernel, QResult, kernel_of, shifted_q, solve, value_iteration

#: One line of the benchmark's table: what, median seconds, ratio (or None), note.
Row = tuple[str, float, float | None, str]


def plain_value_iteration(kernel: Kernel, rtol: float = 1e-10) -> np.ndarray:
    """Textbook numpy value iteration of ``kernel``'s exact-form operator on its (S, A, K) arrays:
    the same stopping rule as the planner's, no certificate, a new array per operation."""
    n_s, n_a = kernel.shape
    term = kernel.terminal
    succ = np.where(kernel.cont & ~term[:, None, None], kernel.next_state, n_s)
    g = kernel.fast_discount[None, :, None]
    factor = kernel.gamma * kernel.horizon_factor()
    logw, cost = kernel.logw, kernel.cost          # a kernel has those its alpha reads
    q = np.zeros((n_s, n_a))
    while True:
        vn = np.append(q.min(axis=1), 0.0)[succ]
        if kernel.alpha > 0:
            assert logw is not None
            nq = logsumexp(logw + kernel.alpha * g * vn, axis=2) / kernel.alpha
        else:
            assert cost is not None
            nq = (kernel.prob * (cost + g * vn)).sum(axis=2)
        nq[term] = 0.0
        step = np.abs(nq - q).max()
        q = nq
        if step * factor <= rtol * np.abs(q).max() or step == 0.0:
            return q


def storm_model(kernel: Kernel, folder: Path) -> tuple[Callable[[], Any], int]:
    """The risk-neutral ``kernel`` as a Storm MDP (DRN): action costs, discount as the probability
    of going on, a sink for the rest; ``Rmin=? [F "sink"]`` is then the planner's V."""
    # imported by name: stormpy is a bench-only dependency without type information
    stormpy: Any = importlib.import_module("stormpy")

    n_s, n_a = kernel.shape
    sink = n_s
    assert kernel.cost is not None   # risk neutral: the kernel has costs
    cost = (kernel.prob * kernel.cost).sum(axis=2)
    lines = []
    n_choices = 1
    for s in range(n_s):
        lines.append(f"state {s} [0]" + (" init" if s == 0 else ""))
        if kernel.terminal[s]:
            lines += ["\taction 0 [0]", f"\t\t{sink} : 1"]
            n_choices += 1
            continue
        for a in range(n_a):
            g = float(kernel.fast_discount[a])
            lines.append(f"\taction {a} [{float(cost[s, a])!r}]")
            mass: dict[int, float] = {}
            for k in np.nonzero(kernel.prob[s, a] > 0)[0]:
                p = float(kernel.prob[s, a, k])
                t = int(kernel.next_state[s, a, k]) if kernel.cont[s, a, k] else sink
                mass[t] = mass.get(t, 0.0) + p * g
                mass[sink] = mass.get(sink, 0.0) + p * (1.0 - g)
            lines += [f"\t\t{t} : {m!r}" for t, m in sorted(mass.items())]
            n_choices += 1
    lines += [f"state {sink} [0] sink", "\taction 0 [0]", f"\t\t{sink} : 1"]
    head = ["@type: MDP", "@parameters", "", "@reward_models", "cost", "@nr_states", str(n_s + 1),
            "@nr_choices", str(n_choices), "@model"]
    path = folder / "planner.drn"
    path.write_text("\n".join(head + lines) + "\n")
    model = stormpy.build_model_from_drn(str(path))
    prop = stormpy.parse_properties('Rmin=? [F "sink"]')[0]
    env = stormpy.Environment()
    minmax = env.solver().min_max()
    minmax.method = stormpy.environments.MinMaxMethod.OPTIMISTIC_VALUE_ITERATION
    return lambda: stormpy.model_checking(model, prop, environment=env), n_s


def paired(fast: Callable[[], object], base: Callable[[], object], repeats: int) -> tuple[float, float, float]:
    """Medians of ``fast`` and ``base`` timed alternately (after one untimed call each), and the median
    of the per-pair ratios fast / base: on a loaded machine a pair sees the same load, so the ratio
    is far steadier than the ratio of the two medians."""
    fast(), base()
    t_fast, t_base, ratios = [], [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fast()
        t1 = time.perf_counter()
        base()
        t2 = time.perf_counter()
        t_fast.append(t1 - t0)
        t_base.append(t2 - t1)
        ratios.append((t1 - t0) / (t2 - t1))
    return statistics.median(t_fast), statistics.median(t_base), statistics.median(ratios)


def next_instant(scenario: HighwayScenario, speed_mps: float,
                 columns: int = 1) -> tuple[float, tuple[PredictedVehicle, ...]]:
    """Ego and traffic ``columns`` columns of the ego's travel later (constant speeds)."""
    dt = columns * scenario.grid.cell_length_m / speed_mps
    x = np.array([v.x_m + v.speed_mps * dt for v in scenario.vehicles])
    return scenario.ego_x_m + columns * scenario.grid.cell_length_m, scenario.predicted(x_m=x)


def replan_rows(name: str, first: LocalMDP, second: LocalMDP, repeats: int, folder: Path) -> list[Row]:
    rows: list[Row] = []
    if second.grid is None:
        raise SystemExit(f"{name}: the second MDP has no grid to shift the warm start onto")
    for alpha in (0.0, 0.2):
        previous = solve(first, alpha)
        warm = shifted_q(previous, second.grid, 1)
        cold = solve(second, alpha)
        hot = solve(second, alpha, warm_start=warm)
        gap = float(np.abs(hot.q - cold.q).max())
        rows_s = np.arange(second.n_states)
        slack = 2 * (hot.certificate.bound + cold.certificate.bound) * (1 + 1e-9)
        # each certified policy optimal for the other Q within both bounds (the tie rule may pick apart)
        agree = bool(np.all(cold.q[rows_s, hot.policy] <= cold.values + slack)
                     and np.all(hot.q[rows_s, cold.policy] <= hot.values + slack))
        same = gap <= hot.certificate.bound + cold.certificate.bound and agree
        n_diff = int((hot.policy != cold.policy).sum())
        kernel = kernel_of(second, alpha, "nested")
        plain_q = plain_value_iteration(kernel)
        if np.abs(plain_q - cold.q).max() > 2 * cold.certificate.bound + 1e-9 * np.abs(cold.q).max():
            raise SystemExit("the plain value iteration disagrees with the planner")
        def replan(alpha: float = alpha, warm: np.ndarray = warm) -> QResult:
            return solve(second, alpha, warm_start=warm)

        def cold_solve(alpha: float = alpha) -> QResult:
            return solve(second, alpha)

        def plain(kernel: Kernel = kernel) -> np.ndarray:
            return plain_value_iteration(kernel)

        t_hot, t_cold, r_cold = paired(replan, cold_solve, repeats)
        _t, t_plain, r_plain = paired(replan, plain, repeats)
        what = "risk neutral" if alpha == 0 else f"alpha = {alpha}"
        rows.append((f"{name}, {what}: replan (warm, kernel + VI + cert)", t_hot, None,
                     f"{hot.iterations} sweeps (cold {cold.iterations}); |dQ| and policies within bounds: {same} "
                     f"({n_diff} states pick another certified action)"))
        rows.append((f"{name}, {what}: cold solve", t_cold, r_cold, "replan / cold (median of paired ratios)"))
        rows.append((f"{name}, {what}: plain numpy VI, no certificate", t_plain, r_plain,
                     "replan / plain, paired (judged for alpha > 0: <= 1.2)"))
        if alpha == 0:
            try:
                check, n_s = storm_model(kernel, folder)
            except ImportError:
                rows.append((f"{name}, {what}: Storm OVI", float("nan"), None,
                             "stormpy not installed: pip install stormpy==2.0.0"))
                continue
            result = check()
            v = np.array([result.get_value(s) for s in range(n_s)])
            storm_gap = float(np.abs(v - cold.values).max() / np.abs(cold.values).max())
            _t, t_storm, r_storm = paired(replan, check, repeats)
            rows.append((f"{name}, {what}: Storm 2.0.0 optimistic VI", t_storm, r_storm,
                         f"replan / Storm, paired (judged: <= 1); |V_storm - V| {storm_gap:.1e} rel"))
    return rows


def grid_kernel(n_states: int, alpha: float, seed: int = 0) -> Kernel:
    """A risk-averse kernel on an 11-row grid of about ``n_states`` states: the paper's one-column moves
    (``grid_transitions``), random cell costs (Normal laws, costs 0-10, 2 % of cells absorbing), built
    directly (:func:`~rapq_verify.planner._kernel.build_kernel`) to keep the memory of millions of states low."""
    from rapq_verify.mdp import grid_transitions
    from rapq_verify.planner._kernel import build_kernel

    cols = max(39, n_states // 11)
    grid = GridSpec(rows=11, cols=cols, cell_width_m=2.0, cell_length_m=3.5, y_min_m=-11.0, x_min_m=-1.75)
    tr = grid_transitions(grid)
    rng = np.random.default_rng(seed)
    mean, std = rng.uniform(0.0, 10.0, grid.n_states), rng.uniform(0.1, 1.0, grid.n_states)
    terminal = rng.random(grid.n_states) < 0.02
    m, sd = mean[tr.next_state], std[tr.next_state]
    moments = {t: np.where(tr.exits, 0.0, t * m + 0.5 * (t * sd) ** 2) for t in (alpha, alpha * 0.3)}
    cont = (tr.prob > 0) & ~tr.exits & ~terminal[tr.next_state]
    _grid_transitions.cache_clear()                       # keep no grid of millions of states alive
    return build_kernel(tr.next_state, cont, tr.prob, logmgf_alpha=moments[alpha], logmgf_alpha_gamma=moments[alpha * 0.3],
                        mean_cost=m, terminal=terminal, alpha=alpha, gamma=0.3, variant="nested", horizon=None)


def growth_rows(max_states: int, repeats: int, report: Callable[[Row], None]) -> None:
    sizes: list[int] = []
    times: list[float] = []
    plain: list[float] = []
    n = 500_000
    while n <= max_states:
        kernel = grid_kernel(n, 0.2)
        r = value_iteration(kernel)
        t = median_s(functools.partial(value_iteration, kernel), repeats)
        t_plain = median_s(functools.partial(plain_value_iteration, kernel), 1, warm_up=False)    # slow: once
        sweeps = r.iterations + 1                        # and the certificate's
        n_s = kernel.shape[0]
        sizes.append(n_s)
        times.append(t / sweeps)
        plain.append(t_plain / r.iterations)
        report((f"VI at {n_s / 1e6:.2f}M states, alpha 0.2 (per sweep)", t / sweeps, t / t_plain,
                f"{r.iterations} sweeps + certificate; ratio: VI / plain numpy"))
        del kernel, r
        n *= 2
    if len(sizes) >= 2:
        slope = float(np.polyfit(np.log(sizes), np.log(times), 1)[0])
        slope_plain = float(np.polyfit(np.log(sizes), np.log(plain), 1)[0])
        report((f"growth exponent {sizes[0] / 1e6:.2f}M-{sizes[-1] / 1e6:.2f}M states", float("nan"), None,
                f"{slope:.3f} (judged: <= 1.1); plain numpy {slope_plain:.3f}"))


def convex_rows(repeats: int) -> list[Row]:
    alpha = 0.2
    mdp = paper_highway().mdp()
    small = mdp.with_rewards(mdp.rewards.scaled(1e-3))
    other = mdp.with_rewards(mdp.rewards.scaled(2e-3))
    k_small = kernel_of(small, alpha, "nested")
    ConvexProgram(k_small).solve(k_small)
    ref = solve(small, alpha)
    vi_small = median_s(lambda: solve(small, alpha), repeats * 4)

    def build_and_solve() -> QResult:
        k = kernel_of(small, alpha, "nested")
        return ConvexProgram(k).solve(k)

    build = median_s(build_and_solve, repeats)
    program = ConvexProgram(k_small)
    program.solve(k_small)
    kernels = [kernel_of(other, alpha, "nested"), k_small]
    flip = iter(range(10**9))
    resolve = median_s(lambda: program.solve(kernels[next(flip) % 2]), repeats)
    agree = float(np.abs(build_and_solve().q - ref.q).max() / np.abs(ref.q).max())
    try:
        solve(mdp, alpha, method="convex")
        refused = "solved"
    except RangeError as err:
        refused = f"refused, log range {err.log_range:.0f}"
    return [("VI + certificate, costs 1e4 x 1e-3 (convex's baseline)", vi_small, None, f"cert {ref.certificate.relative:.1e} rel"),
            ("convex exact: build + solve (1,287 U variables)", build, build / vi_small, f"x VI; |Q - Q_vi| {agree:.1e} rel"),
            ("convex exact: re-solve via Parameters", resolve, resolve / vi_small, f"x VI; re-solve / build {resolve / build:.2f}"),
            ("convex exact at costs 1e4", float("nan"), None, refused)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--max-states", type=int, default=4_000_000)
    args = parser.parse_args()
    scenario = paper_highway()
    speed = scenario.ego_speed_mps
    x1, vehicles1 = next_instant(scenario, speed)
    paper0 = scenario.mdp()
    paper1 = highway_local_mdp(scenario, x1, scenario.ego_y_m, speed, vehicles1, HighwaySettings().thresholds)[0]
    settings = HighwaySettings()
    ego0 = hybrid.TABLE_II_INITIAL_STATE
    ego1 = hybrid.VehicleState(x_m=x1, y_m=ego0.y_m, yaw_rad=0.0, sideslip_rad=0.0, yaw_rate_radps=0.0,
                               speed_mps=ego0.speed_mps)
    man0 = plan_mdp(scenario, settings, ego0, scenario.predicted())[0]
    man1 = plan_mdp(scenario, settings, ego1, vehicles1)[0]
    print(f"planner benchmark: gamma = {scenario.gamma}, medians of {max(3, args.repeats // 5)}-{args.repeats * 4} runs")
    print(f"{'what':62s} {'median':>11s} {'ratio':>7s}  note")

    def report(row: Row) -> None:
        name, t, ratio, note = row
        shown = "-" if math.isnan(t) else f"{t * 1e3:8.3f} ms"
        r = "-" if ratio is None else f"{ratio:7.2f}"
        print(f"{name:62s} {shown:>11s} {r:>7s}  {note}", flush=True)

    with tempfile.TemporaryDirectory() as tmp:
        for row in replan_rows("paper MDP 11x39x3", paper0, paper1, args.repeats * 4, Path(tmp)):
            report(row)
        for row in replan_rows("manoeuvre MDP 11x39x3", man0, man1, args.repeats * 4, Path(tmp)):
            report(row)
    for row in convex_rows(args.repeats):
        report(row)
    growth_rows(args.max_states, max(3, args.repeats // 5), report)


if __name__ == "__main__":
    main()
