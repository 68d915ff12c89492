"""The manoeuvre MDP: lane changes over k columns, swept-cell costs, gamma^k, and the planner on it.

Oracles independent of the kernel and value iteration:
- the swept rows of a manoeuvre against a dense sampling of the footprint along the profile;
- Q* by backward induction over columns, written out per state, action, outcome and swept
  cell in plain Python (the grid's columns make it a DAG, so one pass is exact);
- the convex program (Clarabel) against value iteration on the same manoeuvre MDP.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from rapq_verify.mdp import ControllerModel, GridSpec, LocalMDP, grid_transitions, sweep_pattern
from rapq_verify.planner import plan_path, plan_reference, solve
from rapq_verify.safety import Action, SafetyState

from .models import PROPERTY, SLOW_PROPERTY, small_rewards


def _dense_sweep(delta_rows: int, columns: int, width_ratio: float) -> tuple[tuple[int, ...], ...]:
    """Rows overlapped by the footprint at 2001 points per column (the oracle of sweep_pattern)."""
    out = []
    for j in range(1, columns + 1):
        xi = np.clip(np.linspace((j - 0.5) / columns, (j + 0.5) / columns, 2001), 0.0, 1.0)
        y = delta_rows * xi**3 * (10 - 15 * xi + 6 * xi * xi)
        lo, hi = y - width_ratio / 2, y + width_ratio / 2
        rows = set()
        for o in range(-4, 5):
            if np.any(np.minimum(hi, o + 0.5) - np.maximum(lo, o - 0.5) > 1e-6):
                rows.add(o)
        out.append(tuple(sorted(rows)))
    return tuple(out)


@PROPERTY
@given(delta=st.integers(-2, 2), columns=st.integers(1, 12), ratio=st.sampled_from([0.5, 1.0]))
def test_swept_rows_match_a_dense_sampling_of_the_footprint(delta: int, columns: int, ratio: float) -> None:
    assert sweep_pattern(delta, columns, ratio) == _dense_sweep(delta, columns, ratio)


def test_a_lane_change_sweeps_both_rows_in_every_column_and_lands_k_columns_ahead() -> None:
    grid = GridSpec(rows=5, cols=20)
    ctrl = ControllerModel(0.95, 0.9, turn_columns=6)
    tr = grid_transitions(grid, ctrl)
    s = grid.state(2, 3)
    left = Action.LEFT.index
    assert tr.steps.tolist() == [1, 6, 6]
    assert grid.cell(tr.next_state[s, left, 0]) == (3, 9)          # success: one row over, 6 columns on
    used = tr.sweep_delay[s, left, 0] >= 0
    cells = {grid.cell(x) for x in tr.sweep_state[s, left, 0][used]}
    assert cells == {(r, c) for r in (2, 3) for c in range(4, 10)}
    assert sorted(tr.sweep_delay[s, left, 0][used].tolist()) == sorted(2 * list(range(6)))
    # straight pays its own row only, one column on
    st_used = tr.sweep_delay[s, Action.STRAIGHT.index, 0] >= 0
    assert [grid.cell(x) for x in tr.sweep_state[s, Action.STRAIGHT.index, 0][st_used]] == [(2, 4)]
    # a lane change that would pass the last column leaves the grid, paying what it swept inside
    late = grid.state(2, 17)
    assert tr.exits[late, left].all()
    late_cells = {grid.cell(x) for x in tr.sweep_state[late, left, 0][tr.sweep_delay[late, left, 0] >= 0]}
    assert late_cells == {(r, c) for r in (2, 3) for c in (18, 19)}


def _oracle_q(mdp: LocalMDP, alpha: float) -> np.ndarray:
    """Q* of a grid manoeuvre MDP by backward induction over columns, plain Python."""
    grid, tr, rewards, g = mdp.grid, mdp.transitions, mdp.rewards, mdp.gamma
    q = np.zeros((mdp.n_states, mdp.n_actions))
    v = np.zeros(mdp.n_states)
    for col in range(grid.cols - 1, -1, -1):
        for row in range(grid.rows):
            s = grid.state(row, col)
            if mdp.terminal[s]:
                continue
            for a in range(mdp.n_actions):
                terms = []
                for k in range(tr.prob.shape[2]):
                    p = tr.prob[s, a, k]
                    if p == 0:
                        continue
                    log_cost = 0.0        # log E exp(alpha * C): independent swept cells
                    mean_cost = 0.0
                    for code, delay in zip(mdp.swept_safety[s, a, k], tr.sweep_delay[s, a, k]):
                        if delay < 0:
                            continue
                        law = rewards.distribution(SafetyState.from_code(code))
                        if alpha > 0:
                            log_cost += law.log_mgf(alpha * g**delay)
                        mean_cost += g**delay * law.expected
                    nxt = tr.next_state[s, a, k]
                    cont = not tr.exits[s, a, k] and not mdp.terminal[nxt]
                    v_next = v[nxt] if cont else 0.0
                    disc = g ** tr.steps[a]
                    terms.append((p, log_cost, mean_cost, disc * v_next))
                if alpha > 0:
                    q[s, a] = math.log(sum(p * math.exp(lc + alpha * dv) for p, lc, _, dv in terms)) / alpha
                else:
                    q[s, a] = sum(p * (mc + dv) for p, _, mc, dv in terms)
            v[s] = q[s].min()
    return q


def _random_manoeuvre_mdp(seed: int, rows: int, cols: int, k: int, gamma: float, scale: float = 1.0) -> LocalMDP:
    rng = np.random.default_rng(seed)
    codes = rng.choice([SafetyState.SA.code, SafetyState.LR.code, SafetyState.HR.code, SafetyState.UN.code],
                       size=(rows, cols), p=[0.6, 0.2, 0.15, 0.05])
    codes[:, -1] = SafetyState.TG.code
    codes[rows // 2, 0] = SafetyState.CP.code
    ctrl = ControllerModel(0.9, 0.75, turn_columns=k, p_turn_short=0.7)
    return LocalMDP.on_grid(GridSpec(rows=rows, cols=cols), codes.astype(np.int8), small_rewards(scale), gamma,
                            controller=ctrl)


@SLOW_PROPERTY
@given(seed=st.integers(0, 2**31), k=st.integers(2, 5), gamma=st.sampled_from([0.3, 0.8, 1.0]),
       alpha=st.sampled_from([0.0, 0.2, 1.0]))
def test_value_iteration_equals_backward_induction_on_manoeuvre_mdps(seed: int, k: int, gamma: float,
                                                                      alpha: float) -> None:
    mdp = _random_manoeuvre_mdp(seed, rows=4, cols=9, k=k, gamma=gamma)
    result = solve(mdp, alpha, rtol=1e-13)
    oracle = _oracle_q(mdp, alpha)
    live = ~mdp.terminal
    assert np.max(np.abs(result.q[live] - oracle[live])) <= max(result.certificate.bound, 1e-9) + 1e-9
    assert result.certificate.bound < 1e-6


@SLOW_PROPERTY
@given(seed=st.integers(0, 2**31), alpha=st.sampled_from([0.0, 0.2, 1.0]))
def test_swept_entries_pay_their_own_safety_states_when_given(seed: int, alpha: float) -> None:
    """``sweep_safety`` (what a footprint covering part of a cell risks) reaches every solver's costs."""
    mdp = _random_manoeuvre_mdp(seed, rows=4, cols=9, k=3, gamma=0.8)
    rng = np.random.default_rng(seed)
    codes = rng.choice([SafetyState.SA.code, SafetyState.LR.code, SafetyState.HR.code],
                       size=mdp.transitions.sweep_state.shape).astype(np.int8)
    own = dataclasses.replace(mdp, sweep_safety=codes)
    np.testing.assert_array_equal(own.swept_safety, codes)
    result = solve(own, alpha, rtol=1e-13)
    live = ~own.terminal
    assert np.max(np.abs(result.q[live] - _oracle_q(own, alpha)[live])) <= max(result.certificate.bound, 1e-9) + 1e-9
    assert not np.allclose(result.q[live], solve(mdp, alpha, rtol=1e-13).q[live])
    np.testing.assert_array_equal(own.with_gamma(0.5).sweep_safety, codes)
    assert own.with_safety(own.safety_map()).sweep_safety is None


@pytest.mark.parametrize("alpha", [0.0, 0.3])
def test_convex_program_agrees_with_value_iteration_on_a_manoeuvre_mdp(alpha: float) -> None:
    mdp = _random_manoeuvre_mdp(7, rows=4, cols=8, k=3, gamma=0.6, scale=0.1)
    vi = solve(mdp, alpha, rtol=1e-13)
    cx = solve(mdp, alpha, method="convex")
    assert cx.solver.startswith(("convex", "lp"))
    assert np.max(np.abs(vi.q - cx.q)) <= 1e-5


def test_the_plan_is_its_reference_and_reaches_the_goal_lane() -> None:
    rows, cols, k = 5, 24, 4
    codes = np.full((rows, cols), SafetyState.SA.code, dtype=np.int8)
    codes[:, -1] = SafetyState.LR.code
    codes[3, -1] = SafetyState.TG.code            # only row 3 is a goal
    codes[1, 0] = SafetyState.CP.code
    grid = GridSpec(rows=rows, cols=cols, cell_width_m=2.0, cell_length_m=3.5, y_min_m=0.0, x_min_m=-1.75)
    mdp = LocalMDP.on_grid(grid, codes, small_rewards(), 0.9, controller=ControllerModel(1.0, 1.0, turn_columns=k))
    plan = plan_path(mdp, solve(mdp, 0.2), (1, 0))
    assert plan.end == "goal" and plan.cells[-1] == (3, cols - 1)
    turns = [m for m in plan.moves if m.action is not Action.STRAIGHT]
    assert len(turns) == 2 and all(m.columns == k for m in turns)
    ref = plan_reference(grid, 1, plan.moves)
    # the waypoints are the reference sampled at the column centres, row centres at move ends
    assert np.allclose(plan.waypoints_m[:, 1], ref.y_m(plan.waypoints_m[:, 0]))
    for m in plan.moves:
        x_end = grid.centre_m(0, min(m.col + m.columns, cols - 1))[0]
        assert ref.y_m(x_end) == pytest.approx(grid.centre_m(m.end_row, 0)[1])
    # its lateral acceleration at 16.75 m/s is what k columns allow: v^2 * 2 m * 5.77 / (k L)^2
    assert ref.peak_lateral_accel_mps2(16.75) == pytest.approx(16.75**2 * 2.0 * 10 / math.sqrt(3) / (k * 3.5) ** 2)


def test_one_column_turns_keep_the_papers_grid() -> None:
    """With k = 1 the model is the paper's: a move pays the cell it lands in, discounted by gamma."""
    tr = grid_transitions(GridSpec(rows=4, cols=5), ControllerModel())
    assert tr.steps.tolist() == [1, 1, 1] and tr.sweep_state.shape[3] == 1
    live = ~tr.exits & (tr.prob > 0)
    assert np.array_equal(tr.sweep_state[..., 0][live], tr.next_state[live])
    assert (tr.sweep_delay[..., 0][live] == 0).all() and (tr.sweep_delay[..., 0][tr.exits] == -1).all()
