"""reach.scenarios: the T-intersection geometry, participants and a full risk query."""

from __future__ import annotations

import numpy as np
import pytest

from reach import (
    Example2EgoModel,
    collision_probability,
    occupancy,
    predict,
    t_intersection,
)


def test_paths_of_the_side_road_car(scenario) -> None:
    right, left = (h.path for h in scenario.side_car.hypotheses)
    assert [h.name for h in scenario.side_car.hypotheses] == ["turn_right", "turn_left"]
    assert [h.p_weight for h in scenario.side_car.hypotheses] == [0.6, 0.4]
    # both start on the side road's eastbound lane, west of the main road
    np.testing.assert_allclose(right.xy_m[0], [-61.25, 148.25])
    np.testing.assert_allclose(left.xy_m[0], [-61.25, 148.25])
    # right turn: into the overtaking lane (x = -1.75), heading south; radius 9.5 m
    np.testing.assert_allclose(right.xy_m[-1, 0], -1.75, atol=1e-9)
    assert right.pose(right.length_m)[1] == pytest.approx(-np.pi / 2)
    assert right.radius_m(right.s_m).min() == pytest.approx(9.5, rel=1e-3)
    # left turn: across it into the ego's lane (x = 1.75) ahead of the ego, heading north; radius 15.5 m
    np.testing.assert_allclose(left.xy_m[-1, 0], 1.75, atol=1e-9)
    assert left.xy_m[-1, 1] > 150.0
    assert left.pose(left.length_m)[1] == pytest.approx(np.pi / 2)
    assert left.radius_m(left.s_m).min() == pytest.approx(15.5, rel=1e-3)
    for path in (right, left, scenario.bicycle.hypotheses[0].path):
        assert path.length_m >= 200.0


def test_bicycle_and_ego(scenario) -> None:
    bike = scenario.bicycle
    assert (bike.initial_s_m, bike.initial_v_mps) == ((40.0, 50.0), (5.0, 7.0))
    assert (bike.body.length_m, bike.body.width_m) == (2.0, 1.0)
    assert (scenario.side_car.body.length_m, scenario.side_car.body.width_m) == (2.0, 2.0)
    assert (scenario.ego_body.length_m, scenario.ego_body.width_m) == (3.5, 2.0)
    ego = scenario.ego_path
    np.testing.assert_allclose(ego.point(0.0), [1.75, 0.0])
    x_at = np.interp([10.0, 72.0, 140.0], ego.xy_m[:, 1], ego.xy_m[:, 0])
    np.testing.assert_allclose(x_at, [1.75, -1.75, 1.75], atol=1e-9)  # out to overtake and back
    assert scenario.ego_grid.shape == (3, 50)


def test_turning_car_slows_down_before_its_curve(scenario, settings) -> None:
    """The curve speed limit makes the side car brake before the 9.5 m radius."""
    right = scenario.side_car.hypotheses[0]
    gamma = scenario.side_car.driver.input_matrices(right.path, settings.partition, settings.inputs)
    part = settings.partition
    before_curve_fast, far_slow = part.index(9, 5), part.index(1, 2)  # s 45-50 m at 10-12 m/s; s 5-10 m at 4-6 m/s
    assert gamma[before_curve_fast][3:, :].sum() < gamma[far_slow][3:, :].sum()
    pred = predict(scenario.side_car, settings)
    speed = [h.p_state_time[:, :-1].reshape(-1, part.n_s, part.n_v).sum(axis=1) @ (part.v_edges_mps[:-1] + 1.0)
             for h in pred.hypotheses]
    # after 2 s the right-turning car (tighter curve) is slower on average than the left-turning one
    assert speed[0][4] < speed[1][4]


def test_risk_query_for_an_ego_plan(scenario, settings) -> None:
    """End to end: the ego follows its path at constant throttle; collision risk per interval."""
    grid = scenario.ego_grid
    instants = settings.dt_s * (np.arange(settings.n_steps)[:, None] + np.linspace(0.0, 1.0, 6)[None, :])
    s, _ = Example2EgoModel().trajectory(0.0, 16.0, 0.0, instants.ravel(), scenario.ego_path)
    p_ego = grid.plan_occupancy(s.reshape(instants.shape))
    np.testing.assert_allclose(p_ego.sum(axis=1), 1.0)
    preds = [predict(p, settings) for p in scenario.participants]
    risk = collision_probability(grid.body_regions(scenario.ego_body), p_ego, preds)
    assert risk.p_collision.shape == (2, settings.n_steps)
    assert np.all((risk.p_collision >= 0.0) & (risk.p_collision <= 1.0))
    assert risk.p_collision.max() > 0.0
    occ = [occupancy(p, grid).p_cell for p in preds]
    # collision needs both: zero wherever the participant cannot be near any ego cell in use
    for k in range(settings.n_steps):
        for i in range(2):
            if occ[i][k].max() == 0.0:
                assert risk.p_collision[i, k] == 0.0


def test_weights_are_parameters() -> None:
    sc = t_intersection(p_turn_right=1.0, p_turn_left=0.0)
    assert [h.p_weight for h in sc.side_car.hypotheses] == [1.0, 0.0]
