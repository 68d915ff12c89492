"""reach.prediction: mass conservation, probabilities in [0, 1], occupancy, collision probability, bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings as hsettings, strategies as st

from reach import (
    AlthoffLongitudinalModel,
    LateralStrips,
    Line,
    Participant,
    Path,
    PathHypothesis,
    PredictionSettings,
    ReachConfigError,
    RoadGrid,
    Body,
    build_participant_chains,
    build_transition_matrices,
    collision_probability,
    occupancy,
    predict,
)

PROPS = hsettings(derandomize=True, deadline=None, max_examples=15)
SHORT = PredictionSettings(n_steps=6)
CAR_MATRICES = build_transition_matrices(SHORT.transition_spec(AlthoffLongitudinalModel.car()))


@pytest.fixture(scope="module")
def predictions(scenario, settings):
    return {p.name: predict(p, settings) for p in scenario.participants}


def check_mass(prediction) -> None:
    for h in prediction.hypotheses:
        cumulative = np.concatenate([[0.0], np.cumsum(h.pruned_mass)])
        np.testing.assert_allclose(h.p_state_time.sum(axis=1) + cumulative, 1.0, atol=1e-12)
        np.testing.assert_allclose(h.p_state_interval.sum(axis=1) + cumulative[:-1], 1.0, atol=1e-12)
        for p in (h.p_state_time, h.p_state_interval, h.pruned_mass):
            assert np.all(p >= 0.0) and np.all(p <= 1.0)
        assert np.all(np.diff(h.p_outside_time) >= -1e-15)  # outside is absorbing


@pytest.mark.parametrize("name", ["bicycle", "side_car"])
def test_mass_is_conserved_with_outside_cell(predictions, name: str) -> None:
    pred = predictions[name]
    check_mass(pred)
    assert pred.hypotheses[0].p_state_time.shape == (19, 401)
    assert pred.hypotheses[0].p_state_interval.shape == (18, 401)


def test_mass_is_conserved_with_heavy_pruning(scenario) -> None:
    pruning = PredictionSettings(prune_below=1e-3)
    pred = predict(scenario.side_car, pruning)
    check_mass(pred)
    assert all(h.pruned_mass.sum() > 1e-3 for h in pred.hypotheses)  # pruning did remove mass


def test_car_leaves_through_the_outside_cell(highway_car) -> None:
    fast = dataclasses.replace(highway_car, initial_s_m=(180.0, 190.0), initial_v_mps=(15.0, 18.0))
    pred = predict(fast, PredictionSettings())
    out = pred.hypotheses[0].p_outside_time
    assert out[0] == 0.0 and out[-1] > 0.999  # only full braking keeps it inside
    check_mass(pred)


@PROPS
@given(st.floats(0.0, 150.0), st.floats(0.0, 20.0), st.floats(0.0, 18.0), st.floats(0.0, 2.0), st.floats(0.05, 0.95))
def test_random_participants_keep_probabilities_and_mass(s0: float, ds: float, v0: float, dv: float, w: float) -> None:
    path = Path.from_pieces((0.0, 0.0), 0.0, [Line(201.0)])
    other = Path.from_pieces((0.0, 0.0), 1.0, [Line(201.0)])
    part = Participant(
        "p", AlthoffLongitudinalModel.car(), Body(4.0, 2.0), LateralStrips.car(),
        (PathHypothesis("a", path, w), PathHypothesis("b", other, 1.0 - w)), (s0, s0 + ds), (v0, v0 + dv),
    )
    chains = build_participant_chains(part, SHORT, CAR_MATRICES)
    pred = predict(part, SHORT, chains)
    check_mass(pred)
    occ = occupancy(pred, RoadGrid((-10.0, 230.0), (-12.0, 12.0), 4.0, 2.0))
    assert np.all(occ.p_cell >= 0.0) and np.all(occ.p_cell <= 1.0)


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


def test_hypothesis_weights_not_summing_to_one_are_rejected(scenario) -> None:
    from reach import t_intersection

    with pytest.raises(ReachConfigError, match=r"hypotheses.p_weight = \[0.5, 0.6\]: .*sum = 1.1"):
        t_intersection(p_turn_right=0.5, p_turn_left=0.6)
    with pytest.raises(ReachConfigError, match=r"hypotheses.p_weight = \[1.2, -0.2\]: expected entries in \[0, 1\]"):
        t_intersection(p_turn_right=1.2, p_turn_left=-0.2)


def test_negative_initial_speed_is_rejected(highway_car) -> None:
    with pytest.raises(ReachConfigError, match=r"initial_v_mps = \(-1.0, 2.0\): expected speeds >= 0"):
        dataclasses.replace(highway_car, initial_v_mps=(-1.0, 2.0))
    with pytest.raises(ReachConfigError, match=r"initial_v_mps = \(15.0, 25.0\): expected speeds within"):
        predict(dataclasses.replace(highway_car, initial_v_mps=(15.0, 25.0)), PredictionSettings())


def test_path_shorter_than_one_cell_is_rejected(highway_car) -> None:
    short = Path.from_pieces((0.0, 0.0), 0.0, [Line(3.0)])
    part = dataclasses.replace(highway_car, hypotheses=(PathHypothesis("short", short),), initial_s_m=(0.0, 1.0))
    with pytest.raises(ReachConfigError, match=r"hypotheses\['short'\].path.length_m = 3.0: expected >= one position cell \(ds_m = 5 m\)"):
        predict(part, PredictionSettings())
    medium = Path.from_pieces((0.0, 0.0), 0.0, [Line(120.0)])
    part = dataclasses.replace(highway_car, hypotheses=(PathHypothesis("medium", medium),))
    with pytest.raises(ReachConfigError, match=r"path.length_m = 120.0: expected >= the partition's position range end 200 m"):
        predict(part, PredictionSettings())


def test_non_positive_time_step_is_rejected_in_settings() -> None:
    with pytest.raises(ReachConfigError, match=r"dt_s = 0.0: expected > 0"):
        PredictionSettings(dt_s=0.0)
    with pytest.raises(ReachConfigError, match=r"dt_s = -0.5: expected > 0"):
        PredictionSettings(dt_s=-0.5)


def test_other_bad_prediction_inputs_are_rejected(scenario, settings, predictions, highway_car) -> None:
    with pytest.raises(ReachConfigError, match=r"p_input0 = .*sum = 0.5"):
        dataclasses.replace(highway_car, p_input0=(0.5, 0.0, 0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ReachConfigError, match=r"hypotheses = \(\)"):
        dataclasses.replace(highway_car, hypotheses=())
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
    other_spec = build_transition_matrices(PredictionSettings(dt_s=0.25).transition_spec(highway_car.model))
    with pytest.raises(ReachConfigError, match=r"matrices.spec = .*expected the transition spec of these settings"):
        build_participant_chains(highway_car, settings, other_spec)
