"""Example 2's experiments: realised traffic, the RAU observing it, collisions by exact geometry."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import reach
from rapq_verify.overtaking import (OvertakingConfig, OvertakingModel, _divergence_m, _observed_prediction,
                                    build_overtaking, realise_traffic, run_experiment, run_overtaking)
from rapq_verify.plugins.overtaking import judge_overtaking

from .overtaking_oracle import sample_participant


@pytest.fixture(scope="module")
def model() -> OvertakingModel:
    return build_overtaking(OvertakingConfig())


@pytest.fixture(scope="module")
def clear_model() -> OvertakingModel:
    # the side car turns left and starts far along (already past the junction): a clear way
    return build_overtaking(OvertakingConfig(side_car_initial_s_m=(50.0, 60.0), p_turn_right=0.0, p_turn_left=1.0))


def test_realised_traffic_is_reproducible_and_seeds_differ(model) -> None:
    a, b, c = realise_traffic(model, 7), realise_traffic(model, 7), realise_traffic(model, 8)
    for name in ("s_m", "v_mps", "x_m", "y_m", "heading_rad", "present"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.s_m, c.s_m)
    cfg = model.config
    assert a.s_m.shape == (2, cfg.n_control_steps + 1) and a.times_s[-1] == pytest.approx(cfg.horizon_s)
    assert a.names == ("bicycle", "side_car") and a.hypotheses[0] == "lane"
    # every participant starts in its initial box, never moves backwards, respects its speed range
    for j, p in enumerate(model.scenario.participants):
        assert p.initial_s_m[0] <= a.s_m[j, 0] <= p.initial_s_m[1]
        assert p.initial_v_mps[0] <= a.v_mps[j, 0] <= p.initial_v_mps[1]
        assert np.all(np.diff(a.s_m[j]) >= -1e-12) and np.all(a.v_mps[j] >= 0.0)
    with pytest.raises(Exception, match="seed"):
        realise_traffic(model, -1)


def test_realised_traffic_follows_the_participants_models(model) -> None:
    """Positions at 5 s of 120 experiments' bicycles against 4000 trajectories of the oracle's
    independent sampler of the same model; the side car's path by its weights."""
    draws = [realise_traffic(model, seed) for seed in range(120)]
    i = round(5.0 / model.config.control_dt_s)
    ours = np.array([d.s_m[0, i] for d in draws])
    ref = sample_participant(model.scenario.bicycle, 0, 4000, np.random.default_rng(1), 0.5, 10, 10).s_m[i]
    assert abs(ours.mean() - ref.mean()) <= 4.0 * ref.std() / math.sqrt(ours.size)
    assert 0.75 <= ours.std() / ref.std() <= 1.25
    right = sum(d.hypotheses[1] == "turn_right" for d in draws)
    assert abs(right - 60) <= 4.0 * math.sqrt(120 * 0.25)          # weight 0.5


def test_the_side_cars_paths_part_where_the_left_turn_begins(model) -> None:
    # the left turn (radius 15.5 m) starts 47.5 m along the side road, the right turn at 50 m
    assert 47.5 <= _divergence_m(model.scenario.side_car) <= 49.0
    assert _divergence_m(model.scenario.bicycle) == math.inf


def test_the_rau_predicts_from_what_it_observes(model) -> None:
    traffic = realise_traffic(model, 3)
    cfg = model.config
    for i in (0, 90, 180):
        rau = _observed_prediction(model, traffic, i)
        t = traffic.times_s[i]
        assert rau.t0_s == pytest.approx(t) and rau.lead_time_s[0] == pytest.approx(t)
        # the bicycle observed at s: the chain holds it in its state cell (5 m), so the
        # conservative rear and front enclose its body and are within one cell of it
        s, half = traffic.s_m[0, i], 0.5 * model.scenario.bicycle.body.length_m
        assert rau.lead_rear_m[0] <= s - half and rau.lead_front_m[0] >= s + half
        assert rau.lead_front_m[0] - rau.lead_rear_m[0] <= 5.0 + 2 * half + 1e-9
        assert rau.conflict.shape[0] == math.ceil((cfg.horizon_s + cfg.preview_s - t) / cfg.prediction_dt_s - 1e-9)
    # once past the junction the side car's path is known: one hypothesis keeps all the weight
    late = int(np.argmax(traffic.s_m[1] >= _divergence_m(model.scenario.side_car)))
    assert late > 0
    side_car = _observed_prediction(model, traffic, late).predictions[1]
    assert side_car is not None
    weights = [h.p_weight for h in side_car.hypotheses]
    assert sorted(weights) == [0.0, 1.0]


rect = st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-math.pi, math.pi), st.floats(0.2, 3), st.floats(0.2, 2))


def _rectangles_overlap(a, b):
    """reach.rectangles_overlap on (x, y, heading, half_length, half_width) tuples, as the experiments call it."""
    return reach.rectangles_overlap(a[0], a[1], a[2], (a[3], a[4]), b[0], b[1], b[2], (b[3], b[4]))


@settings(derandomize=True, deadline=None, max_examples=300)
@given(a=rect, b=rect)
def test_rectangle_overlap_agrees_with_point_sampling(a, b) -> None:
    def inside(r, x, y):
        c, s = math.cos(r[2]), math.sin(r[2])
        u, v = (x - r[0]) * c + (y - r[1]) * s, -(x - r[0]) * s + (y - r[1]) * c
        return (np.abs(u) < r[3]) & (np.abs(v) < r[4])

    g = np.linspace(-0.999, 0.999, 60)
    uu, vv = np.meshgrid(g * a[3], g * a[4])
    c, s = math.cos(a[2]), math.sin(a[2])
    x, y = a[0] + uu * c - vv * s, a[1] + uu * s + vv * c
    hit = bool(inside(b, x, y).any())
    overlap = bool(_rectangles_overlap(tuple(np.array(v) for v in a), tuple(np.array(v) for v in b)))
    assert overlap or not hit                         # a sampled common point: the SAT must see it
    if overlap and not hit:                           # only a sliver thinner than the sampling can be missed
        assert _rectangles_overlap(tuple(np.array(v) for v in a),
                                   tuple(np.array(v) for v in (b[0], b[1], b[2], b[3] + 0.15, b[4] + 0.15)))


def test_experiments_are_reproducible_and_overtake_where_the_way_is_clear(clear_model) -> None:
    runs = [run_experiment(clear_model, seed) for seed in (0, 1, 2)]
    again = run_experiment(clear_model, 1)
    np.testing.assert_array_equal(runs[1].s_m, again.s_m)
    np.testing.assert_array_equal(runs[1].d_m, again.d_m)
    for run in runs:
        assert run.collision_s is None and run.collided_with is None
        assert run.overtakes and run.progress_m > 150.0
        assert np.all((run.d_m >= -0.15) & (run.d_m <= 3.5 + 0.15))   # tracked: centimetres of overshoot


def test_a_colliding_experiment_is_a_violation_with_its_witness(model) -> None:
    result = run_overtaking(model, seeds=(0,))
    assert judge_overtaking(result).status == "verified"
    crash = dataclasses.replace(result.experiments[0], collision_s=4.0, collided_with="bicycle")
    judged = judge_overtaking(dataclasses.replace(result, experiments=(crash,)))
    assert judged.status == "violated" and "experiment 0 collides with the bicycle at t = 4.00 s" in judged.summary
    assert judged.witness is not None
    assert judged.witness["experiment_seed"] == 0 and judged.witness["time_s"] == 4.0
    with pytest.raises(Exception, match="seeds"):
        run_overtaking(model, seeds=(-1,))


def test_memoised_predictions_are_fresh_propagations_bit_for_bit(model) -> None:
    """An observed participant's prediction from the memo (a slice of one propagation over the
    whole window) is what reach.predict and the conflict map give afresh; a second observation
    in the same cell is served from the memo."""
    import dataclasses as dc

    from rapq_verify.overtaking import _participant_prediction
    bicycle = model.scenario.participants[0]
    for s_m, n_steps in ((47.3, 7), (47.3, 3), (61.0, 12)):
        observed = dc.replace(bicycle, initial_s_m=(s_m - 1e-6, s_m + 1e-6), initial_v_mps=(6.1 - 1e-6, 6.1 + 1e-6))
        settings = dc.replace(model.settings, n_steps=n_steps)
        got, conflict = _participant_prediction(model, 0, observed, settings)
        fresh = reach.predict(observed, settings, model.chains[0])
        for a, b in zip(got.hypotheses, fresh.hypotheses, strict=True):
            np.testing.assert_array_equal(a.p_state_time, b.p_state_time)
            np.testing.assert_array_equal(a.p_state_interval, b.p_state_interval)
            np.testing.assert_array_equal(a.pruned_mass, b.pruned_mass)
        np.testing.assert_array_equal(conflict, model.conflict_maps[0].apply(fresh))
    size = len(model.memo)
    nearby = dc.replace(bicycle, initial_s_m=(47.4 - 1e-6, 47.4 + 1e-6), initial_v_mps=(6.2 - 1e-6, 6.2 + 1e-6))
    _participant_prediction(model, 0, nearby, dc.replace(model.settings, n_steps=5))
    assert len(model.memo) == size          # the same state cell: no new propagation
