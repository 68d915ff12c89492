"""Benchmark of the hybrid package: medians of repeated runs, with a side-by-side baseline.

Run: ``.venv/bin/python bench/hybrid_bench.py``. Cases:

- closed loop: Example 1's 12 s horizon at dt = 0.01 s from Table II's initial state along a
  lane change (exact discretisation); baseline: scipy's ``solve_ivp`` (DOP853) on the same
  sampled-data loop, one call per step. Target <= 20 ms.
- reach tube: 39 steps of 0.2 s (Example 1's plan horizon), batch generator computation;
  baseline: step-by-step ``Zonotope.linear_map`` / ``minkowski_sum``. Target <= 5 ms.
- automaton: a 12 s run with env every 0.2 s, pl every 7.8 s and one rpl at 4 s (no target).
"""

from __future__ import annotations

from typing import Callable

from _bench import median_s  # first: keeps bench/ off sys.path, so `hybrid` is the package

import numpy as np
from scipy.integrate import solve_ivp

from hybrid.automaton import AutomatonTiming, FeasibilityVerdict, HybridAutomaton
from hybrid.lqr import LateralTracker
from hybrid.reference import reference_from_waypoints
from hybrid.simulate import discretise, simulate_tracking
from hybrid.tube import ReachTube, reach_tube
from hybrid.vehicle import TABLE_II_INITIAL_STATE, SingleTrackParams, single_track_matrices
from hybrid.zonotope import Zonotope

V0 = 16.75
TRACKER = LateralTracker()
REFERENCE = reference_from_waypoints(
    np.column_stack([3.5 * np.arange(60), [1.0] * 3 + [3.0, 5.0] + [6.0] * 55]), V0, SingleTrackParams()
)
X0 = Zonotope.box(TABLE_II_INITIAL_STATE.lateral, np.array([0.3, 0.02, 0.05, 0.1]))
W_BAR = np.array([0.0, 0.0, 0.05, 0.1])


def median_ms(fn: Callable[[], object], repeats: int) -> float:
    return 1e3 * median_s(fn, repeats)  # after one untimed call: gain and discretisation caches warm


def closed_loop() -> object:
    return simulate_tracking(TRACKER, REFERENCE, TABLE_II_INITIAL_STATE, 12.0, 0.01)


def closed_loop_solve_ivp(dt: float = 0.01, n: int = 1200) -> np.ndarray:
    A, B = single_track_matrices(TRACKER.params, V0)
    K = TRACKER.gain(V0)
    r = REFERENCE.y_m(V0 * dt * np.arange(n + 1))
    x = TABLE_II_INITIAL_STATE.lateral
    for k in range(n):
        def rhs(t: float, z: np.ndarray, k: int = k) -> np.ndarray:
            ref = r[k] + (r[k + 1] - r[k]) * (t - k * dt) / dt
            return A @ z - B @ (K @ (z - np.array([ref, 0.0, 0.0, 0.0])))

        x = solve_ivp(rhs, (k * dt, (k + 1) * dt), x, method="DOP853", rtol=1e-9, atol=1e-12).y[:, -1]
    return x


def tube() -> ReachTube:
    return reach_tube(TRACKER, REFERENCE, X0, 0.0, V0, 0.2, 39, W_BAR)


def tube_stepwise() -> list[Zonotope]:
    d = discretise(TRACKER, V0, 0.2)
    noise = Zonotope(np.zeros(4), d.gamma_w[:, 2:] * W_BAR[2:])
    r = REFERENCE.y_m(V0 * 0.2 * np.arange(40))
    sets = [X0]
    for k in range(39):
        step = sets[-1].linear_map(d.phi).minkowski_sum(noise)
        sets.append(Zonotope(step.center + d.gamma_ref0 * r[k] + d.gamma_ref1 * r[k + 1], step.generators))
    return sets


def automaton_run() -> object:
    automaton = HybridAutomaton(
        planner=lambda env, v: np.column_stack([v.x_m + 3.5 * np.arange(40), np.zeros(40)]),
        feasibility=lambda env, v, plan: FeasibilityVerdict(env != 20, "bench"),
        timing=AutomatonTiming(0.2, 7.8, 1.0, 0.01),
        environment_update=lambda env, t: env + 1,
    )
    return automaton.simulate(0, TABLE_II_INITIAL_STATE, 12.0)


def main() -> None:
    exact, stepwise = tube(), tube_stepwise()
    gap = max(np.abs(exact.at(k).generators - s.generators).max() for k, s in enumerate(stepwise))
    if gap > 1e-12:  # the two tube methods must agree before they are timed
        raise SystemExit(f"batch and stepwise tubes differ by {gap:.3g}")
    rows = [
        ("closed loop, 12 s at dt 0.01 s", median_ms(closed_loop, 31), "solve_ivp per step",
         median_ms(closed_loop_solve_ivp, 3), "<= 20"),
        ("reach tube, 39 steps of 0.2 s", median_ms(tube, 101), "stepwise zonotope ops",
         median_ms(tube_stepwise, 101), "<= 5"),
        ("automaton, 12 s, 1 rpl", median_ms(automaton_run, 11), "-", float("nan"), "-"),
    ]
    print(f"{'case':34} {'median ms':>10}  {'baseline':22} {'median ms':>10} {'ratio':>7}  {'target ms':>9}")
    for case, ms, base, base_ms, target in rows:
        base_text, ratio = (f"{base_ms:10.3f}", f"{base_ms / ms:7.1f}") if np.isfinite(base_ms) else ("-", "-")
        print(f"{case:34} {ms:10.3f}  {base:22} {base_text:>10} {ratio:>7}  {target:>9}")


if __name__ == "__main__":
    main()
