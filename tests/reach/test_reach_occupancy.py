"""reach.occupancy: occupancy on road grids and along the ego path, collision probability, precomputed maps."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from reach import (
    PredictionSettings,
    ReachConfigError,
    RoadGrid,
    collision_probability,
    occupancy,
    occupancy_map,
    predict,
    simulate_monte_carlo,
)


@pytest.fixture(scope="module")
def predictions(scenario, settings):
    return {p.name: predict(p, settings) for p in scenario.participants}


def test_highway_occupancy_has_the_grid_shape_and_follows_the_car(highway_car) -> None:
    pred = predict(highway_car, PredictionSettings())
    occ = occupancy(pred, RoadGrid.highway())
    grids = occ.as_grids()
    assert grids.shape == (18, 11, 39)
    assert np.all(grids >= 0.0) and np.all(grids <= 1.0)
    # during [0, 0.5] s the car (7 m x 4 m, centre 25-30 m, lateral strips within +-1 m) surely covers
    # the centre row at x in [24.5, 28] (column 7)
    assert grids[0, 5, 7] == pytest.approx(1.0)
    assert np.all(grids[:, :2, :] == 0.0) and np.all(grids[:, -2:, :] == 0.0)  # |y| > 7 never occupied
    assert np.all(grids[:, :, :3] == 0.0)  # behind it: speeds are >= 0
    first_col = [np.flatnonzero(g.max(axis=0) > 0.01)[-1] for g in grids]
    assert first_col[-1] > first_col[0]  # it moves forward


def test_occupancy_weights_the_hypotheses(scenario, settings, predictions) -> None:
    grid = scenario.ego_grid
    total = occupancy(predictions["side_car"], grid).p_cell
    parts = []
    for h in scenario.side_car.hypotheses:
        single = dataclasses.replace(scenario.side_car, hypotheses=(dataclasses.replace(h, p_weight=1.0),))
        parts.append(h.p_weight * occupancy(predict(single, settings), grid).p_cell)
    np.testing.assert_allclose(total, parts[0] + parts[1], atol=1e-12)


def test_collision_probability_laws(scenario, settings, predictions) -> None:
    grid = scenario.ego_grid
    ego_regions = grid.body_regions(scenario.ego_body)
    n_steps, n_cells = settings.n_steps, grid.n_d * grid.n_s
    # the ego parked in the right row (d in [-3, -1]) of column 12 (s in [48, 52]): on the bicycle's start
    p_park = np.zeros((n_steps, n_cells))
    p_park[:, 12] = 1.0
    preds = [predictions["bicycle"], predictions["side_car"]]
    col = collision_probability(ego_regions, p_park, preds)
    assert col.participants == ("bicycle", "side_car")
    assert col.p_collision.shape == (2, n_steps)
    assert np.all(col.p_collision >= 0.0) and np.all(col.p_collision <= 1.0)
    np.testing.assert_allclose(col.p_collision_sum, col.p_collision.sum(axis=0))
    assert col.p_collision[0, 0] == pytest.approx(1.0)  # the bicycle starts at 40-50 m
    assert col.p_collision[0, -1] < 0.01  # and has ridden away at the end
    # each participant alone gives its own row
    alone = collision_probability(ego_regions, p_park, [predictions["side_car"]])
    np.testing.assert_allclose(alone.p_collision[0], col.p_collision[1])
    # an ego that is nowhere collides with nothing; probabilities are linear in p_ego
    zero = collision_probability(ego_regions, np.zeros((n_steps, n_cells)), preds)
    assert np.all(zero.p_collision == 0.0)
    half = collision_probability(ego_regions, 0.5 * p_park, preds)
    np.testing.assert_allclose(half.p_collision, 0.5 * col.p_collision, atol=1e-12)


def test_collision_with_a_one_hot_ego_is_bounded_by_occupancy(scenario, settings, predictions) -> None:
    """Ego body = one grid cell of the highway grid: collision probability equals the occupancy."""
    grid = RoadGrid((-8.0, 8.0), (0.0, 200.0), 2.0, 4.0)
    pred = predictions["bicycle"]
    occ = occupancy(pred, grid).p_cell
    g = int(np.argmax(occ[4]))
    p_ego = np.zeros((settings.n_steps, grid.n_x * grid.n_y))
    p_ego[:, g] = 1.0
    col = collision_probability(grid.regions(), p_ego, [pred])
    np.testing.assert_allclose(col.p_collision[0], occ[:, g], atol=1e-12)




def test_precomputed_maps_give_the_same_answers(scenario, settings, predictions) -> None:
    grid = scenario.ego_grid
    ego_regions = grid.body_regions(scenario.ego_body)
    preds = [predictions["bicycle"], predictions["side_car"]]
    omap = occupancy_map(scenario.side_car, settings, grid.regions())
    np.testing.assert_array_equal(
        occupancy(preds[1], grid, occupancy_map=omap).p_cell, occupancy(preds[1], grid).p_cell
    )
    maps = [occupancy_map(p, settings, ego_regions) for p in scenario.participants]
    p_ego = grid.plan_occupancy(np.linspace(0.0, 150.0, 18 * 4).reshape(18, 4))
    np.testing.assert_array_equal(
        collision_probability(ego_regions, p_ego, preds, maps=maps).p_collision,
        collision_probability(ego_regions, p_ego, preds).p_collision,
    )
    # time points as well as intervals
    assert occupancy(preds[0], grid, kind="time").p_cell.shape == (19, 150)


def test_monte_carlo_predictions_map_to_occupancy_too(scenario, settings, predictions) -> None:
    grid = RoadGrid((-8.0, 8.0), (0.0, 203.0), 2.0, 3.5)
    mc = simulate_monte_carlo(scenario.bicycle, settings, 20_000, 5)
    occ_mc = occupancy(mc, grid).p_cell
    occ = occupancy(predictions["bicycle"], grid).p_cell
    assert np.all((occ_mc >= 0.0) & (occ_mc <= 1.0))
    # both occupy the same lane cells at the start
    np.testing.assert_allclose(occ_mc[0], occ[0], atol=0.1)


def test_bad_occupancy_and_collision_inputs_are_rejected(scenario, settings, predictions) -> None:
    grid = scenario.ego_grid
    regions = grid.body_regions(scenario.ego_body)
    with pytest.raises(ReachConfigError, match=r"p_ego = \(18, 7\): expected shape \(n_steps, 150\)"):
        collision_probability(regions, np.zeros((18, 7)), [predictions["bicycle"]])
    with pytest.raises(ReachConfigError, match=r"p_ego = \(5, 150\): expected 18 rows"):
        collision_probability(regions, np.zeros((5, 150)), [predictions["bicycle"]])
    with pytest.raises(ReachConfigError, match=r"p_ego = 'entries'"):
        collision_probability(regions, np.full((18, 150), 0.5), [predictions["bicycle"]])
    with pytest.raises(ReachConfigError, match=r"grid = 'road'"):
        occupancy(predictions["bicycle"], "road")  # type: ignore[arg-type]
    with pytest.raises(ReachConfigError, match=r"grid = 'road'"):
        occupancy(predictions["bicycle"], "road")  # type: ignore[arg-type]
    omap = occupancy_map(scenario.side_car, settings, grid.regions())
    with pytest.raises(ReachConfigError, match=r"prediction = 'bicycle': expected a prediction of 'side_car'"):
        occupancy(predictions["bicycle"], grid, occupancy_map=omap)
    with pytest.raises(ReachConfigError, match=r"occupancy_map.n_regions = 150: expected 429 grid cells"):
        occupancy(predictions["side_car"], RoadGrid.highway(), occupancy_map=omap)
    with pytest.raises(ReachConfigError, match=r"kind = 'never'"):
        omap.apply(predictions["side_car"], "never")  # type: ignore[arg-type]
    with pytest.raises(ReachConfigError, match=r"maps = 1: expected 2 maps"):
        collision_probability(regions, np.zeros((18, 150)), [predictions["bicycle"], predictions["side_car"]], maps=[omap])
    with pytest.raises(ReachConfigError, match=r"regions = 'cells'"):
        occupancy_map(scenario.side_car, settings, "cells")  # type: ignore[arg-type]
