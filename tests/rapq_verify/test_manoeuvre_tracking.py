"""Plans of the manoeuvre MDP are physically followable: the tracked, saturated car stays in the cells they sweep.

The local MDP charges a manoeuvre for the cells it sweeps (``rapq_verify.mdp``); the FCU
checks the LQR-tracked vehicle on the saturated plant along the plan's reference. These
tests close the loop between the two: for any start row, speed and sequence of actions,
the tracked body (its rotated footprint, without the MDP's margin) never overlaps a row
the MDP did not charge the move for, in any column; and the reference is the plan.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, strategies as st

import hybrid
from rapq_verify.manoeuvres import controller_model
from rapq_verify.mdp import GridSpec, grid_transitions
from rapq_verify.planner import Move, plan_reference
from rapq_verify.safety import Action

from .models import SLOW_PROPERTY

GRID = GridSpec(rows=11, cols=160, cell_width_m=2.0, cell_length_m=3.5, y_min_m=-11.0, x_min_m=-1.75)
BODY_LENGTH_M, BODY_WIDTH_M, MARGIN_M = 3.5, 2.0, 0.05
TRACKER = hybrid.LateralTracker()


def _moves(start_row: int, actions: list[Action], k: int) -> tuple[Move, ...]:
    """The moves of ``actions`` from column 0, with the MDP's walls (an off-road target stays on the edge)."""
    moves, row, col = [], start_row, 0
    for action in actions:
        end = min(max(row + action.row_step, 0), GRID.rows - 1)
        cols = 1 if action is Action.STRAIGHT else k
        moves.append(Move(action, row, col, end, cols))
        row, col = end, col + cols
    return tuple(moves)


def _swept_rows(tr, move: Move) -> dict[int, set[int]]:
    """Column -> rows the MDP charges ``move`` for (its successful outcome)."""
    s, a = GRID.state(move.row, move.col), move.action.index
    k = int(np.argmax(tr.prob[s, a]))
    out: dict[int, set[int]] = {}
    for cell, delay in zip(tr.sweep_state[s, a, k], tr.sweep_delay[s, a, k], strict=True):
        if delay >= 0:
            r, c = GRID.cell(int(cell))
            out.setdefault(c, set()).add(r)
    return out


@SLOW_PROPERTY
@given(start_row=st.integers(1, 9), speed=st.sampled_from([9.3, 12.0, 16.75, 21.1]),
       actions=st.lists(st.sampled_from(list(Action)), min_size=3, max_size=7))
def test_the_tracked_car_stays_in_the_cells_its_plan_sweeps(start_row: int, speed: float,
                                                            actions: list[Action]) -> None:
    controller = controller_model(GRID, TRACKER, speed, source="constant", body_length_m=BODY_LENGTH_M,
                                  body_width_m=BODY_WIDTH_M, margin_m=MARGIN_M)
    tr = grid_transitions(GRID, controller, footprint_width_m=BODY_WIDTH_M + 2 * MARGIN_M)
    moves = _moves(start_row, actions, controller.turn_columns)
    reference = plan_reference(GRID, start_row, moves)
    owner = {c: mv for mv in moves for c in range(mv.col + 1, mv.col + mv.columns + 1)}
    sweeps = {id(mv): _swept_rows(tr, mv) for mv in moves}
    last_col = moves[-1].col + moves[-1].columns
    horizon = round((last_col * GRID.cell_length_m / speed) / 0.02) * 0.02
    start = hybrid.VehicleState(0.0, GRID.centre_m(start_row, 0)[1], 0.0, 0.0, 0.0, speed)
    run = hybrid.simulate_tracking(TRACKER, reference, start, horizon, 0.02)
    reach = BODY_LENGTH_M / 2 * np.abs(np.sin(run.lateral[:, 1])) + BODY_WIDTH_M / 2
    for x, y, half in zip(run.x_m, run.lateral[:, 0], reach, strict=True):
        col = int(np.floor((x - GRID.x_min_m) / GRID.cell_length_m))
        if col not in owner:
            continue
        lo = (y - half - GRID.y_min_m) / GRID.cell_width_m
        hi = (y + half - GRID.y_min_m) / GRID.cell_width_m
        body_rows = {min(max(r, 0), GRID.rows - 1)          # the grid has no cells off the road: the edge rows
                     for r in range(int(np.floor(lo)), int(np.ceil(hi))) if min(hi, r + 1) - max(lo, r) > 1e-9}
        assert body_rows <= sweeps[id(owner[col])][col], (x, y, col, owner[col])
    # the reference is the plan: at the end of every move the car's reference is on the end row's centre
    for mv in moves:
        assert reference.y_m(GRID.centre_m(0, mv.col + mv.columns)[0]) == pytest.approx(GRID.centre_m(mv.end_row, 0)[1])
    assert not run.saturated.any()        # lane changes of k columns stay within the plant's limits


def test_an_offset_start_is_blended_in_not_stepped() -> None:
    """At t = 0 the ego sits between rows: the reference starts where it is and reaches the row centre."""
    controller = controller_model(GRID, TRACKER, 16.75, source="constant")
    k = controller.turn_columns
    straight = _moves(6, [Action.STRAIGHT] * (k + 3), k)
    ref = plan_reference(GRID, 6, straight, start_y_m=1.0, settle_columns=k)
    assert ref.y_m(0.0) == pytest.approx(1.0) and ref.y_m(k * GRID.cell_length_m) == pytest.approx(2.0)
    assert ref.peak_lateral_accel_mps2(16.75) < 0.5 * TRACKER.params.max_lateral_accel_mps2
    # a lane change starting at once absorbs the offset: one move from 1.0 m to row 7's centre, ending on time
    turn = _moves(6, [Action.LEFT, Action.STRAIGHT], k)
    ref = plan_reference(GRID, 6, turn, start_y_m=1.0, settle_columns=k)
    assert ref.start_x_m.size == 1 and ref.y_m(0.0) == pytest.approx(1.0)
    assert ref.y_m(k * GRID.cell_length_m) == pytest.approx(GRID.centre_m(7, 0)[1])


def test_lane_changes_take_longer_when_faster_or_on_a_slippery_road() -> None:
    k = [controller_model(GRID, TRACKER, v, source="constant").turn_columns for v in (10.0, 16.75, 25.0)]
    assert k[0] < k[1] < k[2]
    icy = hybrid.LateralTracker(params=hybrid.SingleTrackParams(friction_mu=0.4))
    assert controller_model(GRID, icy, 16.75, source="constant").turn_columns > k[1]


def test_measured_success_falls_with_the_disturbance_and_is_reported_with_its_evidence() -> None:
    calm = controller_model(GRID, TRACKER, 16.75, yaw_accel_noise=0.05, n_runs=200)
    rough = controller_model(GRID, TRACKER, 16.75, yaw_accel_noise=12.0, n_runs=200)
    assert calm.source == rough.source == "measured" and calm.evidence is not None
    assert rough.p_turn_success < calm.p_turn_success and rough.p_straight_success <= calm.p_straight_success
    assert rough.evidence is not None
    lo, hi = rough.evidence.success_interval("lane_change")
    assert lo <= rough.p_turn_success <= hi
    # cached: the same parameters give the same object, another seed another measurement
    assert controller_model(GRID, TRACKER, 16.75, yaw_accel_noise=12.0, n_runs=200).evidence is rough.evidence
    assert controller_model(GRID, TRACKER, 16.75, yaw_accel_noise=12.0, n_runs=200, seed=1).evidence \
        is not rough.evidence


def test_a_replan_finishes_the_lane_change_under_way() -> None:
    """A plan made mid-lane-change keeps the move, and plans from the row and column where it ends."""
    from rapq_verify.highway import paper_highway
    from rapq_verify.pipeline import HighwaySettings, plan_waypoints

    scenario, settings = paper_highway(), HighwaySettings()
    k = controller_model(scenario.grid, TRACKER, 16.75).turn_columns
    # the car is 10 m into a lane change from row 6 (y = 2) to row 7 (y = 4) that started at x = -10 m;
    # its end (x = -10 + k L) lands a rounding error off the row centre
    active = hybrid.manoeuvre.lane_change_reference(-10.0, 2.0, 2.0 + 1e-13, k * 3.5)
    ego = hybrid.VehicleState(0.0, float(active.y_m(0.0)), 0.05, 0.0, 0.0, 16.75)
    points, reference, _result, path, _ctrl, _mdp = plan_waypoints(
        scenario, settings, ego, scenario.predicted(), np.random.default_rng(0), TRACKER, active=active)
    x_end = -10.0 + k * 3.5
    assert reference.start_x_m[0] == pytest.approx(-10.0) and reference.length_m[0] == pytest.approx(k * 3.5)
    assert np.all(reference.start_x_m[1:] >= x_end - 1e-9)               # the rest starts after it ends
    row, col = path.cells[0]
    assert row == 7 and col == int(np.ceil(x_end / 3.5 - 1e-9))
    np.testing.assert_allclose(points[:, 1], reference.y_m(points[:, 0]))
    assert points[0, 0] == 0.0 and reference.y_m(0.0) == pytest.approx(ego.y_m)
