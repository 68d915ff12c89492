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


def test_other_bad_prediction_inputs_are_rejected(settings, highway_car) -> None:
    with pytest.raises(ReachConfigError, match=r"p_input0 = .*sum = 0.5"):
        dataclasses.replace(highway_car, p_input0=(0.5, 0.0, 0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ReachConfigError, match=r"hypotheses = \(\)"):
        dataclasses.replace(highway_car, hypotheses=())
    other_spec = build_transition_matrices(PredictionSettings(dt_s=0.25).transition_spec(highway_car.model))
    with pytest.raises(ReachConfigError, match=r"matrices.spec = .*expected the transition spec of these settings"):
        build_participant_chains(highway_car, settings, other_spec)
