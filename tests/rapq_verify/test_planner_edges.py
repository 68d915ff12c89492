"""Planner edge cases and solver faults: fallback, extreme sizes and costs, gamma = 1."""

from __future__ import annotations

import numpy as np
import pytest

import cvxpy as cp

from rapq_verify.errors import RangeError, SolverError
from rapq_verify.highway import paper_highway
from rapq_verify.mdp import GridSpec, LocalMDP
from rapq_verify.planner import ConvexSettings, plan_path, solve
from rapq_verify.rewards import paper_reward_model
from rapq_verify.safety import SafetyState as Z


@pytest.fixture(scope="module")
def small():
    mdp = paper_highway().mdp()
    return mdp.with_rewards(mdp.rewards.scaled(1e-3))


def test_range_refusal_falls_back_to_value_iteration_and_says_so() -> None:
    mdp = paper_highway().mdp()
    r = solve(mdp, 0.2, method="convex", fallback=True)
    assert r.solver == "value-iteration" and r.certificate.relative <= 1e-8
    assert r.fallback_reason is not None
    assert r.fallback_reason.startswith("convex-exact/CLARABEL (range)")
    with pytest.raises(RangeError):
        solve(mdp, 0.2, method="convex")


def test_inaccurate_status_and_certificate_failures_fall_back(small) -> None:
    inaccurate = solve(small, 0.2, method="convex", fallback=True, convex=ConvexSettings(clarabel=(("max_iter", 3),)))
    assert inaccurate.fallback_reason is not None
    assert inaccurate.solver == "value-iteration" and "max_iter" not in inaccurate.fallback_reason
    assert "(optimal_inaccurate)" in inaccurate.fallback_reason or "(user_limit)" in inaccurate.fallback_reason
    strict = solve(small, 0.2, method="convex", fallback=True, convex=ConvexSettings(certificate_rtol=1e-14))
    assert strict.fallback_reason is not None and "(certificate)" in strict.fallback_reason
    ok = solve(small, 0.2, method="convex", fallback=True)
    assert ok.solver == "convex-exact/CLARABEL" and ok.fallback_reason is None


def test_an_injected_clarabel_failure_falls_back(small, monkeypatch) -> None:
    def broken(self, *args, **kwargs):
        raise cp.error.SolverError("Solver 'CLARABEL' failed (injected)")

    monkeypatch.setattr(cp.Problem, "solve", broken)
    r = solve(small, 0.2, method="convex", fallback=True)
    assert r.fallback_reason is not None
    assert r.solver == "value-iteration" and "(solver_error)" in r.fallback_reason and "injected" in r.fallback_reason
    with pytest.raises(SolverError, match="injected"):
        solve(small, 0.2, method="convex")


def _grid_mdp(rows: int, cols: int, gamma: float = 0.3, z: np.ndarray | None = None, rewards=None) -> LocalMDP:
    grid = GridSpec(rows=rows, cols=cols)
    z = np.full((rows, cols), Z.SA.code, dtype=np.int8) if z is None else z
    return LocalMDP.on_grid(grid, z, rewards or paper_reward_model(), gamma)


def test_one_by_one_grid() -> None:
    r = solve(_grid_mdp(1, 1), 0.2)
    # the only move leaves the grid at no cost: Q = 0 to rounding, which the certificate
    # bounds (its rounding term included), and straight is chosen
    assert r.q.shape == (1, 3) and np.abs(r.q).max() <= r.certificate.bound < 1e-12
    assert r.policy.tolist() == [0]


def test_two_hundred_by_two_hundred_grid() -> None:
    rng = np.random.default_rng(0)
    z = rng.choice([Z.SA.code, Z.LR.code, Z.HR.code, Z.UN.code], size=(200, 200), p=[0.7, 0.15, 0.1, 0.05]).astype(np.int8)
    r = solve(_grid_mdp(200, 200, z=z), 0.2)
    assert r.q.shape == (40000, 3) and r.certificate.relative <= 1e-8


def test_costs_of_1e6_are_exact_in_log_space() -> None:
    z = np.full((3, 4), Z.SA.code, dtype=np.int8)
    z[1, 1:] = Z.UN.code
    mdp = _grid_mdp(3, 4, z=z, rewards=paper_reward_model().scaled(100.0))   # M = 1e6
    r = solve(mdp, 0.2)
    assert np.all(np.isfinite(r.q)) and r.certificate.relative <= 1e-8
    assert r.q.max() > 1e5


def test_gamma_one_with_absorbing_cells() -> None:
    z = np.full((3, 5), Z.SA.code, dtype=np.int8)
    z[:, -1] = Z.TG.code
    mdp = LocalMDP.on_grid(GridSpec(rows=3, cols=5), z, paper_reward_model(), 1.0, forward_edge="stay")
    r = solve(mdp, 0.2)
    assert mdp.horizon == 3 and r.certificate.bound <= 1e-6 and r.iterations <= 6
    assert mdp.grid is not None
    # every path reaches the goal: the value is the goal's cost plus the certainty-equivalent step costs
    assert np.all(r.values[[mdp.grid.state(row, 0) for row in range(3)]] < -9.9e3)


def test_unreachable_goal_ends_the_path_at_the_exit() -> None:
    z = np.full((3, 6), Z.SA.code, dtype=np.int8)
    z[:, 3] = Z.UN.code     # a wall of unsafe cells: every path into column 3 ends there
    mdp = _grid_mdp(3, 6, z=z)
    r = solve(mdp, 0.2)
    plan = plan_path(mdp, r, (1, 0))
    assert plan.end == "unsafe" and not plan.reached_goal and plan.cells[-1][1] == 3


def test_a_cached_program_re_solves_exactly_as_a_fresh_one(small) -> None:
    """program_for reuses the compiled program; a re-solve's bits do not depend on what it solved before."""
    import pickle

    from rapq_verify.planner import ConvexProgram, kernel_of, program_for
    from rapq_verify.planner.convex import programs_built

    ka, kb = kernel_of(small, 0.2, "nested"), kernel_of(small, 0.5, "nested")
    built = programs_built()
    cached = program_for(ka)
    assert program_for(kb) is cached and programs_built() - built <= 1     # alpha is a Parameter
    cached.solve(ka)
    again = cached.solve(kb)
    fresh = ConvexProgram(kb).solve(kb)
    assert np.array_equal(again.q, fresh.q)
    shipped = pickle.loads(pickle.dumps(cached))                             # as a campaign ships it
    assert np.array_equal(shipped.solve(kb).q, fresh.q) and shipped.key == cached.key
