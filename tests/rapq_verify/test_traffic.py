"""rapq_verify.traffic: lanes + vehicles + ego -> local MDP and R_h, checked against geometry and Monte Carlo."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from rapq_verify.errors import ConfigError
from rapq_verify.mdp import GridSpec
from rapq_verify.rau import PredictedVehicle, cv_occupancy
from rapq_verify.safety import Action, SafetyState as Z
from rapq_verify.traffic import (EgoState, Lane, TrafficSettings, TrafficVehicle, check_intended, intended_footprints,
                                 plan_traffic, predicted_vehicles, road_layout, traffic_local_mdp)

from .models import PROPERTY

HIGH = {Z.HR.code, Z.UN.code}


def _lanes(n: int, width: float = 4.0) -> list[Lane]:
    return [Lane(-width * i, width) for i in range(n)]


def _state(local, row: int, col: int) -> int:
    return int(local.mdp.safety[local.grid.state(row, col)])


@PROPERTY
@given(n_lanes=st.integers(1, 6), ego_lane=st.integers(0, 5), lane=st.integers(0, 5),
       ahead_m=st.floats(15.0, 150.0), rel_mps=st.floats(-4.0, 4.0), speed=st.floats(15.0, 32.0),
       ego_length=st.floats(3.0, 8.0))
def test_a_vehicles_cells_are_high_risk(n_lanes, ego_lane, lane, ahead_m, rel_mps, speed, ego_length) -> None:
    """Every cell whose centre the inflated vehicle's mean footprint covers (with 3 sigma to spare) when the
    ego reaches its column is hr or un; the oracle is the vehicle's straight-line position, not the RAU."""
    ego_lane, lane = ego_lane % n_lanes, lane % n_lanes
    lanes = _lanes(n_lanes)
    ego = EgoState(0.0, lanes[ego_lane].centre_y_m, speed, length_m=ego_length)
    v = TrafficVehicle(ahead_m, lanes[lane].centre_y_m, speed + rel_mps)
    local = traffic_local_mdp([v], lanes, ego)
    half = (v.length_m + ego_length) / 2
    row = local.layout.row_of(v.y_m)
    hit = 0
    for col in range(1, local.grid.cols):
        t = col * local.dt_col_s
        x_cell = local.grid.centre_m(row, col)[0]
        sigma = 0.25 + 0.3 * t
        if abs(x_cell - (v.x_m + v.vx_mps * t)) <= half - 3 * sigma:
            hit += 1
            assert _state(local, row, col) in HIGH, (row, col)
    assert local.layout.lane_of_row[row] == lane
    other = [r for r in range(local.grid.rows) if local.layout.lane_of_row[r] != lane]
    for r in other:                    # a vehicle on its lane's centre leaves the other lanes safe
        assert all(_state(local, r, c) not in HIGH for c in range(1, local.grid.cols))


@PROPERTY
@given(n_lanes=st.integers(1, 7), widths=st.lists(st.floats(2.5, 5.0), min_size=7, max_size=7),
       gaps=st.lists(st.sampled_from([0.0, 0.0, 1.0, 3.0]), min_size=7, max_size=7), which=st.integers(0, 6))
def test_rows_goal_and_edge_rows_follow_the_lanes(n_lanes, widths, gaps, which) -> None:
    lanes, y = [], 0.0
    for i in range(n_lanes):                     # lanes from left (+y) to right, with optional gaps between them
        lanes.append(Lane(y - widths[i] / 2, widths[i]))
        y -= widths[i] + gaps[i]
    layout = road_layout(tuple(lanes), 1)
    cw = min(widths[:n_lanes])
    assert layout.cell_width_m == pytest.approx(cw)
    for r in range(layout.rows):
        yc = layout.y_min_m + (r + 0.5) * cw
        inside = [i for i, ln in enumerate(lanes) if abs(yc - ln.centre_y_m) < ln.width_m / 2 - 1e-9]
        assert (layout.lane_of_row[r] >= 0) == bool(inside)
        assert (r in layout.edge_rows) == (not inside)
    for ln in lanes:                             # every lane centre is a goal row
        assert layout.row_of(ln.centre_y_m) in layout.goal_rows or any(
            abs(layout.y_min_m + (g + 0.5) * cw - ln.centre_y_m) <= cw / 2 + 1e-9 for g in layout.goal_rows)
    if all(g == 0.0 for g in gaps[:n_lanes - 1]) and len(set(widths[:n_lanes])) == 1:
        assert layout.edge_rows == ()            # abutting equal lanes: no edge rows
    ego = EgoState(0.0, lanes[which % n_lanes].centre_y_m, 25.0)
    local = traffic_local_mdp([], lanes, ego)
    assert local.start == (layout.row_of(ego.y_m), 0)
    assert local.lane_of_row(local.start[0]) == which % n_lanes
    last = local.mdp.safety.reshape(local.grid.rows, local.grid.cols)[:, -1]
    assert {r for r in range(layout.rows) if last[r] == Z.TG.code} == set(layout.goal_rows)
    for r in layout.edge_rows:
        assert last[r] == Z.LR.code


def test_left_is_plus_y_and_raises_the_row() -> None:
    lanes = _lanes(3)
    local = traffic_local_mdp([], lanes, EgoState(0.0, -4.0, 25.0))
    tr = local.mdp.transitions
    s = local.grid.state(*local.start)
    for action, sign in ((Action.LEFT, 1), (Action.RIGHT, -1)):
        k = int(np.argmax(tr.prob[s, action.index]))
        end_row = local.grid.cell(int(tr.next_state[s, action.index, k]))[0]
        assert end_row == local.start[0] + sign
        y_end = local.grid.centre_m(end_row, 0)[1]
        assert np.sign(y_end - (-4.0)) == sign


def test_the_ego_body_inflates_the_vehicles() -> None:
    lanes = _lanes(3)
    v = TrafficVehicle(20.0, -4.0, 20.0)             # 5 m/s slower: the ego closes in along the preview
    counts = []
    for length in (2.0, 5.0, 12.0):
        local = traffic_local_mdp([v], lanes, EgoState(0.0, -4.0, 25.0, length_m=length))
        row = local.start[0]
        counts.append(sum(_state(local, row, c) in HIGH for c in range(local.grid.cols)))
    assert counts[0] < counts[1] < counts[2]
    # side by side in the next lane, centred on its lane: bodies 2 m apart, the ego's row stays clear
    local = traffic_local_mdp([TrafficVehicle(0.0, 0.0, 25.0)], lanes, EgoState(0.0, -4.0, 25.0))
    assert all(_state(local, 1, c) not in HIGH for c in range(1, local.grid.cols))
    assert _state(local, 2, 1) in HIGH
    # straddling the lane line, the body meets the ego's body centred on either row
    local = traffic_local_mdp([TrafficVehicle(0.0, -2.0, 25.0)], lanes, EgoState(0.0, -4.0, 25.0))
    assert _state(local, 1, 1) in HIGH and _state(local, 2, 1) in HIGH


def test_heading_widens_the_footprint() -> None:
    lanes = _lanes(3)
    ego = EgoState(0.0, -4.0, 25.0)
    straight, turned = predicted_vehicles([TrafficVehicle(40.0, 0.0, 25.0), TrafficVehicle(40.0, 0.0, 25.0,
                                                                                           heading_rad=0.3)], lanes, ego)
    assert turned.length_m == pytest.approx(5.0 * math.cos(0.3) + 2.0 * math.sin(0.3) + 5.0)
    assert turned.width_m > straight.width_m


def test_a_vehicle_moving_sideways_makes_the_ego_lane_high_risk_and_stops_on_the_next_lane() -> None:
    lanes = _lanes(3)
    ego = EgoState(0.0, -4.0, 25.0)
    # 5 m/s slower, 30 m ahead in the lane to the left: the ego reaches it at column 30 (6 s), when a car
    # moving 2 m/s to the right is long in the ego's lane
    keeps = traffic_local_mdp([TrafficVehicle(30.0, 0.0, 20.0)], lanes, ego)
    cuts_in = traffic_local_mdp([TrafficVehicle(30.0, 0.0, 20.0, vy_mps=-2.0)], lanes, ego)
    assert _state(keeps, 1, 30) not in HIGH and _state(keeps, 2, 30) in HIGH
    assert _state(cuts_in, 1, 30) in HIGH and _state(cuts_in, 2, 30) not in HIGH
    (p,) = predicted_vehicles([TrafficVehicle(30.0, 0.0, 20.0, vy_mps=-2.0)], lanes, ego)
    assert p.y_stop_m == -4.0                       # the next lane's centre, not beyond
    far = cuts_in.occupancy[:, 0, :]                # the lane beyond the ego's is never reached
    assert far.max() < 1e-3


def test_lateral_occupancy_agrees_with_monte_carlo() -> None:
    grid = GridSpec(rows=5, cols=8, cell_width_m=2.0, cell_length_m=4.0, y_min_m=-5.0, x_min_m=0.0)
    v = PredictedVehicle(x_m=10.0, y_m=-2.0, speed_mps=3.0, length_m=4.5, width_m=1.8, sigma_x_m=0.6, sigma_y_m=0.5,
                         sigma_speed_mps=0.4, lateral_speed_mps=1.5, y_stop_m=2.0)
    times = np.array([0.0, 1.0, 2.0, 4.0])
    dt = 0.3
    p = cv_occupancy(grid, times, dt, (v,))
    rng = np.random.default_rng(1)
    n = 200_000
    x_lo = grid.x_min_m + np.arange(grid.cols) * grid.cell_length_m
    y_lo = grid.y_min_m + np.arange(grid.rows) * grid.cell_width_m
    for k, t in enumerate(times):
        cx = rng.normal(v.x_m + v.speed_mps * t, v.sigma_x_m + v.sigma_speed_mps * t, n)
        moving = v.y_m + v.lateral_speed_mps * t < v.y_stop_m
        cy = rng.normal(min(v.y_m + v.lateral_speed_mps * t, v.y_stop_m), v.sigma_y_m, n)
        sx, sy = abs(v.speed_mps) * dt / 2, (abs(v.lateral_speed_mps) * dt / 2 if moving else 0.0)
        in_x = (cx[:, None] + v.length_m / 2 + sx > x_lo) & (cx[:, None] - v.length_m / 2 - sx < x_lo + 4.0)
        in_y = (cy[:, None] + v.width_m / 2 + sy > y_lo) & (cy[:, None] - v.width_m / 2 - sy < y_lo + 2.0)
        mc = (in_y[:, :, None] & in_x[:, None, :]).mean(axis=0)
        assert np.abs(mc - p[k]).max() < 5e-3


def test_without_lateral_speed_the_occupancy_is_unchanged_to_the_bit() -> None:
    grid = GridSpec(rows=5, cols=8, cell_width_m=2.0, cell_length_m=4.0, y_min_m=-5.0, x_min_m=0.0)
    a = PredictedVehicle(10.0, -1.0, 3.0)
    b = PredictedVehicle(10.0, -1.0, 3.0, lateral_speed_mps=0.0, y_stop_m=4.0)
    times = np.linspace(0, 3, 7)
    assert cv_occupancy(grid, times, 0.2, (a,)).tobytes() == cv_occupancy(grid, times, 0.2, (b,)).tobytes()


def test_risk_set_and_the_fcu_find_the_vehicle_ahead() -> None:
    lanes = _lanes(3)
    ego = EgoState(0.0, -4.0, 25.0)
    local = traffic_local_mdp([TrafficVehicle(30.0, -4.0, 15.0)], lanes, ego, TrafficSettings(lane_change_s=1.5),
                              time_s=10.0)
    assert local.risk is not None
    assert len(local.risk) > 0 and local.risk.t_start_s.min() >= 10.0 - local.dt_col_s
    keep = check_intended(local, intended_footprints(local, -4.0, 2.0, 0.1))
    assert not keep.feasible                        # 25 m/s into a car at 15 m/s, 30 m ahead: met within 2 s
    assert keep.witness is not None
    assert 10.0 < keep.witness.time_s <= 12.0
    assert keep.witness.ego_xy_m[1] == pytest.approx(-4.0)
    swerve = check_intended(local, intended_footprints(local, 0.0, 2.0, 0.1))
    assert swerve.feasible                          # to the free lane on the left, out of its way in time


def test_plan_traffic_slows_behind_a_wall_and_changes_lane_to_a_free_one() -> None:
    lanes = _lanes(3)
    ego = EgoState(0.0, -4.0, 25.0)
    settings = TrafficSettings(lane_change_s=1.5)
    wall = [TrafficVehicle(45.0, y, 20.0) for y in (0.0, -4.0, -8.0)]
    slow = plan_traffic(wall, lanes, ego, 0.2, (20.0, 25.0, 30.0), settings)
    assert slow.speed_mps == 20.0 and slow.rejected_speeds_mps == (30.0, 25.0)
    free_left = [TrafficVehicle(30.0, y, 15.0) for y in (-4.0, -8.0)]
    move = plan_traffic(free_left, lanes, ego, 0.2, (20.0, 25.0, 30.0), settings, lookahead_s=1.0)
    assert move.target_lane == 0                   # lane 0 is the left one (y = 0)
    assert move.plan.shielded
    first = [m for m in move.plan.moves if m.col * move.local.dt_col_s < 1.0 and m.action is Action.LEFT]
    assert first                                   # the plan moves left within the second
    now = plan_traffic(free_left, lanes, ego, 0.2, (20.0, 25.0, 30.0), settings)       # the first move only
    assert now.target_lane == now.local.lane_of_row(now.plan.moves[0].end_row)
    assert move.result.certificate.relative < 1e-6


@pytest.mark.parametrize("make, match", [
    (lambda: Lane(0.0, 0.0), r"lane\.width_m = 0\.0"),
    (lambda: EgoState(0.0, 0.0, -1.0), r"ego\.speed_mps = -1\.0"),
    (lambda: TrafficVehicle(0.0, float("nan"), 1.0), r"vehicle\.y_m = nan"),
    (lambda: TrafficSettings(gamma=1.5), r"traffic\.gamma = 1\.5"),
    (lambda: traffic_local_mdp([], [], EgoState(0.0, 0.0, 20.0)), r"lanes = \(\)"),
    (lambda: traffic_local_mdp([], _lanes(2), EgoState(0.0, 9.0, 20.0)), r"ego\.y_m = 9\.0"),
    (lambda: traffic_local_mdp([(1, 2)], _lanes(2), EgoState(0.0, 0.0, 20.0)),  # type: ignore[list-item]
     r"vehicles = "),
])
def test_bad_input_names_the_field(make, match) -> None:
    with pytest.raises(ConfigError, match=match):
        make()


def test_a_lane_change_pays_both_rows_while_between_them() -> None:
    """A car alongside in the target lane (2 m behind, 12 m/s slower): the centre line alone would reach the
    target row only once the ego is well past it, but the ego's body is in both lanes from the start."""
    from rapq_verify.planner import shield_of

    lanes = _lanes(3)
    ego = EgoState(0.0, -4.0, 30.0)
    settings = TrafficSettings(lane_change_s=1.5)
    local = traffic_local_mdp([TrafficVehicle(-2.0, 0.0, 18.0)], lanes, ego, settings)
    s = local.grid.state(*local.start)
    assert not shield_of(local.mdp).allowed[s, Action.LEFT.index]
    assert shield_of(local.mdp).allowed[s, Action.RIGHT.index]
    swept = local.mdp.swept_safety[s, Action.LEFT.index, int(np.argmax(local.mdp.transitions.prob[s, Action.LEFT.index]))]
    assert set(swept.tolist()) & HIGH
