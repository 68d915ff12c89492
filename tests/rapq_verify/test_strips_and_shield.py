"""Risk at the footprint's resolution (row strips) and the planner's shield.

Oracles independent of the code under test:
- the covered part of each row, against the extent itself (the slices partition it);
- strip occupancy against the one-vehicle geometry (a strip's event lies in its row's) and
  against the occupancy of the finer grid computed on its own;
- R_h boxes against a brute-force hull of the high-risk strips of each cell;
- the cost a partly covered swept cell pays, against the strips read off the occupancy
  in plain Python;
- the shield against an enumeration of every intended action sequence of small grids;
- the first-move check against R_h boxes placed on and off the car's path.
"""

from __future__ import annotations


import numpy as np
import pytest
from hypothesis import given, strategies as st

import hybrid
from rapq_verify.fcu import FeasibilityChecker, RiskSet
from rapq_verify.highway import highway_occupancy_strips, paper_highway
from rapq_verify.mdp import ControllerModel, GridSpec, LocalMDP, rows_of_extents, slices_of_extents
from rapq_verify.pipeline import HighwaySettings, plan_mdp, start_clear
from rapq_verify.planner import plan_path, plan_reference, shield_of, solve
from rapq_verify.rau import PredictedVehicle, RiskThresholds, categorise, cv_occupancy, cv_occupancy_strips, risk_set, strip_grid
from rapq_verify.safety import Action, SafetyState

from .models import PROPERTY, SLOW_PROPERTY, small_rewards

RISKY = (SafetyState.HR.code, SafetyState.UN.code)
SEVERITY = {SafetyState.SA.code: 0, SafetyState.LR.code: 1, SafetyState.HR.code: 2, SafetyState.UN.code: 3}


# ---------------------------------------------------------------------------------- covered slices

@PROPERTY
@given(lo=st.floats(-3.0, 3.0), width=st.floats(0.01, 3.0))
def test_the_slices_of_an_extent_partition_it(lo: float, width: float) -> None:
    hi = lo + width
    (column,) = slices_of_extents([(lo, hi)])
    offsets = [o for o, _, _ in column]
    assert offsets == list(range(offsets[0], offsets[-1] + 1))                 # contiguous rows
    assert all(0.0 <= a < b <= 1.0 for _, a, b in column)
    assert sum(b - a for _, a, b in column) == pytest.approx(width, abs=3e-9)  # nothing lost, nothing doubled
    for o, a, b in column:                                                     # each slice is the extent in its row
        assert a == pytest.approx(max(lo, o - 0.5) - o + 0.5, abs=1e-12)
        assert b == pytest.approx(min(hi, o + 0.5) - o + 0.5, abs=1e-12)
    assert rows_of_extents([(lo, hi)]) == (tuple(offsets),)


def test_a_centred_body_wider_than_its_row_reaches_into_both_neighbours_by_its_margin() -> None:
    grid = GridSpec(rows=5, cols=6, cell_width_m=2.0)
    mdp = LocalMDP.on_grid(grid, np.full((5, 6), SafetyState.SA.code, dtype=np.int8), small_rewards(), 0.5,
                           controller=ControllerModel(1.0, 1.0, turn_columns=2), footprint_width_m=2.2)
    s = grid.state(2, 1)
    tr = mdp.transitions
    used = tr.sweep_delay[s, Action.STRAIGHT.index, 0] >= 0
    cells = [grid.cell(x) for x in tr.sweep_state[s, Action.STRAIGHT.index, 0][used]]
    extents = tr.sweep_extent[s, Action.STRAIGHT.index, 0][used]
    assert sorted(zip(cells, map(tuple, np.round(extents, 12)), strict=True)) == [((1, 2), (0.95, 1.0)), ((2, 2), (0.0, 1.0)),
                                                                     ((3, 2), (0.0, 0.05))]


# ---------------------------------------------------------------------------------- strip occupancy

vehicles = st.builds(PredictedVehicle, x_m=st.floats(-10, 60), y_m=st.floats(-6, 6), speed_mps=st.floats(-5, 5),
                     width_m=st.floats(0.5, 4.0), sigma_y_m=st.floats(0.05, 1.0))


@PROPERTY
@given(traffic=st.lists(vehicles, min_size=1, max_size=3), m=st.integers(2, 6))
def test_strip_occupancy_is_the_finer_grids_and_never_above_its_rows(traffic, m: int) -> None:
    grid = GridSpec(rows=5, cols=8, cell_width_m=2.0, cell_length_m=3.5, y_min_m=-5.0, x_min_m=-1.75)
    times = 0.2 * np.arange(6)
    p, strips = cv_occupancy_strips(grid, times, 0.2, tuple(traffic), m)
    assert strips is not None
    np.testing.assert_allclose(p, cv_occupancy(grid, times, 0.2, tuple(traffic)), rtol=0, atol=1e-15)
    np.testing.assert_allclose(strips, cv_occupancy(strip_grid(grid, m), times, 0.2, tuple(traffic)), rtol=0,
                               atol=1e-15)
    # overlapping a strip means overlapping its row: for every vehicle, hence for their union
    assert np.all(strips.reshape(6, 5, m, 8) <= p[:, :, None, :] + 1e-12)
    assert cv_occupancy_strips(grid, times, 0.2, tuple(traffic), 1)[1] is None


def _paper_occupancy(m: int = 4):
    scenario = paper_highway()
    ego = scenario.initial_state()
    return scenario, ego, highway_occupancy_strips(scenario, ego.x_m, ego.speed_mps, scenario.predicted(), m)


def test_risk_set_boxes_are_cut_to_the_hull_of_their_high_risk_strips() -> None:
    _scenario, _ego, (grid, p, strips, times, dt) = _paper_occupancy(4)
    th = RiskThresholds()
    whole = risk_set(grid, times, dt, p, th)
    cut = risk_set(grid, times, dt, p, th, strips)
    # the same boxes in time and along the road, with the same probabilities
    for name in ("t_start_s", "t_end_s", "x_min_m", "x_max_m", "p_collision", "cells"):
        np.testing.assert_array_equal(getattr(cut, name), getattr(whole, name))
    assert np.all(cut.y_min_m >= whole.y_min_m) and np.all(cut.y_max_m <= whole.y_max_m)
    assert np.any(cut.y_max_m - cut.y_min_m < 2.0)                              # some are cut
    k_of = {round(t, 9): i for i, t in enumerate(times - dt / 2)}
    for i in range(len(cut)):
        k = k_of[round(float(cut.t_start_s[i]), 9)]
        r, c = cut.cells[i]
        high = [j for j in range(4) if strips[k, 4 * r + j, c] >= th.tau_p]
        lo, hi = (high[0], high[-1] + 1) if high else (0, 4)
        assert (cut.y_min_m[i], cut.y_max_m[i]) == pytest.approx((grid.y_min_m + 2.0 * r + 0.5 * lo,
                                                                  grid.y_min_m + 2.0 * r + 0.5 * hi))


def test_risk_set_rejects_strips_of_the_wrong_shape() -> None:
    _scenario, _ego, (grid, p, strips, times, dt) = _paper_occupancy(4)
    with pytest.raises(Exception, match="p_strips"):
        risk_set(grid, times, dt, p, RiskThresholds(), strips[:, :-1])


def _brute_body_diagonal(p: np.ndarray, reach: int) -> np.ndarray:
    _t, rows, cols = p.shape
    out = np.zeros((rows, cols))
    for r in range(rows):
        for c in range(cols):
            out[r, c] = max(p[k, r, c] for k in range(max(0, c - reach), min(cols, c + reach + 1)))
    return out


def test_a_partly_covered_swept_cell_pays_the_strips_it_covers() -> None:
    scenario, ego, (_grid, _p, strips, _times, _dt) = _paper_occupancy(4)
    settings = HighwaySettings()
    mdp, _cell, _ctrl = plan_mdp(scenario, settings, ego, scenario.predicted())
    whole_mdp, _cell, _ctrl = plan_mdp(scenario, HighwaySettings(strips_per_row=1), ego, scenario.predicted())
    assert whole_mdp.sweep_safety is None and mdp.sweep_safety is not None
    diag = _brute_body_diagonal(strips, reach=1)          # a 3.5 m body on 3.5 m columns reaches one column
    tr, grid = mdp.transitions, mdp.grid
    assert grid is not None
    used = tr.sweep_delay >= 0
    lo, hi = tr.sweep_extent[..., 0], tr.sweep_extent[..., 1]
    partial = used & ((lo > 1e-9) | (hi < 1 - 1e-9))
    assert partial.any()
    np.testing.assert_array_equal(mdp.swept_safety[used & ~partial], whole_mdp.swept_safety[used & ~partial])
    rng = np.random.default_rng(0)
    picks = np.argwhere(partial)
    for idx in picks[rng.choice(len(picks), 400, replace=False)]:
        idx = tuple(idx)
        r, c = grid.cell(int(tr.sweep_state[idx]))
        worst = max(diag[4 * r + j, c] for j in range(4)
                    if min(hi[idx], (j + 1) / 4) - max(lo[idx], j / 4) > 1e-9)
        want = int(categorise(np.array([worst]))[0])
        if r in scenario.edge_rows and want == SafetyState.SA.code:
            want = SafetyState.LR.code
        assert mdp.swept_safety[idx] == want
        whole = int(whole_mdp.swept_safety[idx])
        if whole in SEVERITY:                    # a part never risks more than its whole cell
            assert SEVERITY[want] <= SEVERITY[whole]


# ---------------------------------------------------------------------------------- the shield

def _random_grid_mdp(seed: int, rows: int, cols: int, k: int) -> LocalMDP:
    rng = np.random.default_rng(seed)
    codes = rng.choice([SafetyState.SA.code, SafetyState.LR.code, SafetyState.HR.code, SafetyState.UN.code],
                       size=(rows, cols), p=[0.55, 0.2, 0.17, 0.08]).astype(np.int8)
    codes[rng.integers(0, rows), -1] = SafetyState.TG.code
    ctrl = ControllerModel(0.9, 0.75, turn_columns=k, p_turn_short=0.7)
    return LocalMDP.on_grid(GridSpec(rows=rows, cols=cols), codes, small_rewards(), 0.7, controller=ctrl,
                            footprint_width_m=float(rng.choice([1.0, 1.1])))


def _clear_path_exists(mdp: LocalMDP, state: int) -> bool:
    """Enumerate intended action sequences from ``state``: is one free of hr/un up to its end?"""
    tr = mdp.transitions
    risky = np.isin(mdp.swept_safety, RISKY) & (tr.sweep_delay >= 0)

    def ok(s: int, depth: int) -> bool:
        code = mdp.safety[s]
        if code == SafetyState.TG.code:
            return True
        if code in RISKY or mdp.terminal[s] or depth == 0:
            return False
        for a in range(mdp.n_actions):
            k = int(np.argmax(tr.prob[s, a]))
            if risky[s, a, k].any():
                continue
            if tr.exits[s, a, k] or ok(int(tr.next_state[s, a, k]), depth - 1):
                return True
        return False

    assert mdp.grid is not None
    return ok(state, mdp.grid.cols)


@SLOW_PROPERTY
@given(seed=st.integers(0, 2**31), k=st.integers(1, 3))
def test_the_shield_is_the_set_of_states_with_a_clear_intended_path(seed: int, k: int) -> None:
    mdp = _random_grid_mdp(seed, rows=4, cols=6, k=k)
    shield = shield_of(mdp)
    assert mdp.grid is not None
    for s in range(mdp.n_states):
        assert bool(shield.safe[s]) == _clear_path_exists(mdp, s), mdp.grid.cell(s)


def _clear(mdp: LocalMDP, plan) -> bool:
    """The plan's cells are not hr/un, its intended moves sweep no hr/un entry, it ends off the grid or in the goal."""
    tr, grid = mdp.transitions, mdp.grid
    assert grid is not None
    if any(mdp.safety[grid.state(*cell)] in RISKY for cell in plan.cells):
        return False
    for mv in plan.moves:
        s, a = grid.state(mv.row, mv.col), list(Action).index(mv.action)
        k = int(np.argmax(tr.prob[s, a]))
        if np.isin(mdp.swept_safety[s, a, k][tr.sweep_delay[s, a, k] >= 0], RISKY).any():
            return False
    return plan.end in ("goal", "exit")


@SLOW_PROPERTY
@given(seed=st.integers(0, 2**31), k=st.integers(1, 3), alpha=st.sampled_from([0.0, 0.5]))
def test_a_shielded_plan_avoids_high_risk_and_leaves_clear_plans_alone(seed: int, k: int, alpha: float) -> None:
    mdp = _random_grid_mdp(seed, rows=4, cols=7, k=k)
    result = solve(mdp, alpha)
    shield = shield_of(mdp)
    assert mdp.grid is not None
    for row in range(4):
        start = (row, 0)
        free = plan_path(mdp, result, start)
        plan = plan_path(mdp, result, start, shield=shield)
        assert plan.shielded == bool(shield.safe[mdp.grid.state(*start)])
        if plan.shielded:
            assert _clear(mdp, plan)
        if _clear(mdp, free):                         # the policy's own plan was clear: the shield keeps it
            assert plan.shielded and plan.cells == free.cells


def test_restricting_a_state_of_the_shield() -> None:
    mdp = _random_grid_mdp(3, rows=4, cols=6, k=2)
    shield = shield_of(mdp)
    s = next(s for s in range(mdp.n_states) if shield.allowed[s].sum() >= 2)
    assert shield.restricted(s, np.ones(3, dtype=bool)).safe[s]
    assert not shield.restricted(s, np.zeros(3, dtype=bool)).safe[s]
    one = np.zeros(3, dtype=bool)
    one[int(np.argmax(shield.allowed[s]))] = True
    narrowed = shield.restricted(s, one)
    assert narrowed.safe[s] and narrowed.allowed[s].sum() == 1
    assert not shield.allowed.flags.writeable and not narrowed.allowed.flags.writeable


# ---------------------------------------------------------------------------------- the first move

def _box(x0: float, x1: float, y0: float, y1: float, t1: float = 100.0) -> RiskSet:
    one = np.array
    return RiskSet(t_start_s=one([0.0]), t_end_s=one([t1]), x_min_m=one([x0]), x_max_m=one([x1]), y_min_m=one([y0]),
                   y_max_m=one([y1]), p_collision=one([0.9]), cells=one([[0, 0]]))


def test_the_first_move_is_checked_from_the_cars_actual_swing() -> None:
    """Table II's initial yaw rate swings the car up before the LQR brings it back onto its row."""
    scenario = paper_highway()
    ego = scenario.initial_state()                       # y = 1 m, yaw rate 0.7 rad/s, side-slip -0.2 rad
    settings, tracker, checker = HighwaySettings(), hybrid.LateralTracker(), FeasibilityChecker(0.1)
    grid = scenario.grid
    hold = plan_reference(grid, 6, (), ego.y_m, 11)      # hold row 6 (centre y = 2 m)
    run = hybrid.simulate_tracking(tracker, hold, ego, 3.0, settings.fcu_dt_s)
    peak = float(run.lateral[:, 0].max())
    top = peak + hybrid.EGO_WIDTH_M / 2
    stretch = 22 * grid.cell_length_m
    clear = start_clear(checker, tracker, settings, 0.0, ego, hold, RiskSet.empty(), 0.0, stretch)
    assert clear
    # a box just above where the swing takes the body: clear; just below that height: not
    above = _box(0.0, 60.0, top + 0.3, top + 2.0)
    into = _box(0.0, 60.0, top - 0.2, top + 2.0)
    assert start_clear(checker, tracker, settings, 0.0, ego, hold, above, 0.0, stretch)
    assert not start_clear(checker, tracker, settings, 0.0, ego, hold, into, 0.0, stretch)
    # a box the car reaches only after it has settled, far beyond the stretch, is not the start's business
    late = _box(60.0 * 16.75, 61.0 * 16.75, -20.0, 20.0)
    assert start_clear(checker, tracker, settings, 0.0, ego, hold, late, 0.0, stretch)
