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
from itertools import pairwise

import numpy as np
import pytest
from hypothesis import given, strategies as st

from rapq_verify.mdp import ControllerModel, GridSpec, LocalMDP, centre_offsets, grid_transitions, sweep_pattern
from rapq_verify.planner import draw_preview_samples, plan_path, plan_reference, solve
from rapq_verify.planner._kernel import Variant
from rapq_verify.planner.models import sampled_cost_moment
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
    assert grid is not None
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
                    log_cost = 0.0        # alpha * the discounted sum of the columns' certainty equivalents
                    mean_cost = 0.0
                    for code, delay, centre in zip(mdp.swept_safety[s, a, k], tr.sweep_delay[s, a, k],
                                                   tr.sweep_centre[s, a, k], strict=True):
                        state = SafetyState.from_code(code)
                        if delay < 0 or not (centre or state in (SafetyState.UN, SafetyState.HR, SafetyState.LR)):
                            continue
                        law = rewards.distribution(state)
                        if alpha > 0:
                            log_cost += g**delay * law.log_mgf(alpha)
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


def _random_manoeuvre_mdp(seed: int, rows: int, cols: int, k: int, gamma: float, scale: float = 1.0,
                          footprint_width_m: float | None = None) -> LocalMDP:
    rng = np.random.default_rng(seed)
    codes = rng.choice([SafetyState.SA.code, SafetyState.LR.code, SafetyState.HR.code, SafetyState.UN.code],
                       size=(rows, cols), p=[0.6, 0.2, 0.15, 0.05])
    codes[:, -1] = SafetyState.TG.code
    codes[rows // 2, 0] = SafetyState.CP.code
    ctrl = ControllerModel(0.9, 0.75, turn_columns=k, p_turn_short=0.7)
    return LocalMDP.on_grid(GridSpec(rows=rows, cols=cols), codes.astype(np.int8), small_rewards(scale), gamma,
                            controller=ctrl, footprint_width_m=footprint_width_m)


@SLOW_PROPERTY
@given(seed=st.integers(0, 2**31), k=st.integers(2, 5), gamma=st.sampled_from([0.3, 0.8, 1.0]),
       alpha=st.sampled_from([0.0, 0.2, 1.0]), width=st.sampled_from([None, 2.1, 3.0]))
def test_value_iteration_equals_backward_induction_on_manoeuvre_mdps(seed: int, k: int, gamma: float,
                                                                      alpha: float, width: float | None) -> None:
    mdp = _random_manoeuvre_mdp(seed, rows=4, cols=9, k=k, gamma=gamma, footprint_width_m=width)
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


@PROPERTY
@given(delta=st.integers(-2, 2), columns=st.integers(1, 12))
def test_the_centre_line_is_in_one_row_per_column_and_ends_in_the_end_row(delta: int, columns: int) -> None:
    mids = centre_offsets(delta, columns)
    assert len(mids) == columns and mids[-1] == delta
    assert centre_offsets(-delta, columns) == tuple(-o for o in mids)
    assert all(abs(b) >= abs(a) for a, b in pairwise((0, *mids)))     # never back towards the start
    for j, o in enumerate(mids, start=1):        # the row holding y = delta * sigma(j / k), ties to the end row
        xi = j / columns
        y = delta * xi**3 * (10 - 15 * xi + 6 * xi * xi)
        assert abs(y - o) <= 0.5 and (abs(y - o) < 0.5 or abs(o) > abs(y))


@PROPERTY
@given(k=st.integers(1, 6), width=st.sampled_from([None, 1.0, 2.1, 4.0]))
def test_every_column_of_a_move_has_one_centre_cell_among_its_swept_cells(k: int, width: float | None) -> None:
    grid = GridSpec(rows=5, cols=14)
    tr = grid_transitions(grid, ControllerModel(0.9, 0.8, turn_columns=k), footprint_width_m=width)
    used = tr.sweep_delay >= 0
    assert not (tr.sweep_centre & ~used).any()
    for d in range(k):
        per_column = (tr.sweep_centre & (tr.sweep_delay == d)).sum(axis=3)
        swept = (used & (tr.sweep_delay == d)).any(axis=3)
        np.testing.assert_array_equal(per_column, swept.astype(int))
    # a live move's last column is centred on the cell it lands in
    s = grid.state(2, 3)
    for a in range(tr.n_actions):
        for kk in range(tr.prob.shape[2]):
            last = tr.sweep_delay[s, a, kk] == tr.steps[a] - 1
            assert tr.next_state[s, a, kk] in tr.sweep_state[s, a, kk][last & tr.sweep_centre[s, a, kk]]


def test_a_safe_sliver_pays_nothing_and_a_hazard_sliver_pays_in_full() -> None:
    grid = GridSpec(rows=5, cols=12)
    codes = np.full((5, 12), SafetyState.SA.code, dtype=np.int8)
    mdp = LocalMDP.on_grid(grid, codes, small_rewards(), 0.8, controller=ControllerModel(0.9, 0.8, turn_columns=3),
                           footprint_width_m=2.1)
    tr, s, straight = mdp.transitions, grid.state(2, 2), Action.STRAIGHT.index
    swept = {grid.cell(x) for x in tr.sweep_state[s, straight, 0][tr.sweep_delay[s, straight, 0] >= 0]}
    assert swept == {(1, 3), (2, 3), (3, 3)}                  # the 0.05 m margins reach both neighbours
    paid = {grid.cell(x) for x in tr.sweep_state[s, straight, 0][mdp.swept_charged[s, straight, 0]]}
    assert paid == {(2, 3)}
    codes[3, 3] = SafetyState.LR.code
    lr = mdp.with_safety(codes)
    paid = {grid.cell(x) for x in tr.sweep_state[s, straight, 0][lr.swept_charged[s, straight, 0]]}
    assert paid == {(2, 3), (3, 3)}


@PROPERTY
@given(seed=st.integers(0, 2**31), k=st.integers(2, 5), gamma=st.sampled_from([0.3, 0.8, 1.0]),
       alpha=st.sampled_from([0.0, 0.2, 1.0, 5.0]), width=st.sampled_from([None, 2.1, 3.0]))
def test_a_lane_change_costs_what_the_straight_steps_through_the_same_columns_cost(
        seed: int, k: int, gamma: float, alpha: float, width: float | None) -> None:
    """No artefact of the action's length: on a safe road with certain moves, a lane change of k
    columns and k straight steps pay the same risk, for every alpha. (One entropic risk over the
    manoeuvre's columns would make the lane change cheaper; a full safe-cell draw for every margin
    sliver would make the straight steps dearer.)"""
    rows, cols = 5, 12
    codes = np.full((rows, cols), SafetyState.SA.code, dtype=np.int8)
    rewards = small_rewards(float(np.random.default_rng(seed).uniform(0.5, 5.0)))
    mdp = LocalMDP.on_grid(GridSpec(rows=rows, cols=cols), codes, rewards, gamma,
                           controller=ControllerModel(1.0, 1.0, turn_columns=k), footprint_width_m=width)
    q = solve(mdp, alpha, rtol=1e-13).q
    rows_, cols_ = np.divmod(np.arange(mdp.n_states), cols)
    inner = (cols_ + k < cols) & (rows_ >= 1) & (rows_ <= rows - 2)
    for turn in (Action.LEFT, Action.RIGHT):
        np.testing.assert_allclose(q[inner, turn.index], q[inner, Action.STRAIGHT.index], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("variant", ["nested", "paper"])
def test_algorithm_1_samples_converge_to_the_exact_manoeuvre_mdp(variant: Variant) -> None:
    """The sampled operator (each sample's first column, later columns' log-mean-exp within the
    sample's outcome) is a consistent estimate of the exact one, exits paying what they swept inside."""
    mdp = _random_manoeuvre_mdp(5, rows=4, cols=7, k=3, gamma=0.7, scale=0.3, footprint_width_m=2.1)
    assert mdp.transitions.exits[mdp.swept_charged.any(axis=3)].any()      # some exits pay inside cells
    exact = solve(mdp, 0.5, variant=variant, rtol=1e-13).q
    live = ~mdp.terminal
    errors = [np.abs(solve(draw_preview_samples(mdp, n, 2), 0.5, variant=variant).q - exact)[live].max()
              for n in (30, 300, 3000)]
    # Monte Carlo rate, about sqrt(10) per decade: demand a 5-fold drop over two decades
    assert errors[2] < errors[1] < errors[0] and errors[2] < errors[0] / 5 and errors[2] < 0.05


def test_algorithm_1_is_the_papers_for_one_column_moves() -> None:
    """With k = 1 the sampled log weight of a sample is t times its cost, as in the paper."""
    mdp = _random_manoeuvre_mdp(4, rows=4, cols=7, k=1, gamma=0.7)
    samples = draw_preview_samples(mdp, 50, 9)
    assert samples.column_cost.shape[3] == 1
    np.testing.assert_array_equal(sampled_cost_moment(samples, 0.3), 0.3 * samples.cost)
