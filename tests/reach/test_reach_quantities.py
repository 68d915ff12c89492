"""The named collision quantities (reach.quantities): kinds, soundness flags, verdict basis, validation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from reach import (
    ESTIMATE_KIND,
    UPPER_BOUND_KIND,
    CollisionQuantities,
    EgoTrajectory,
    FootprintCollision,
    IntervalQuantity,
    PredictionSettings,
    ReachConfigError,
    TubeSettings,
    build_participant_chains,
    collision_quantities,
    footprint_collision,
    reach_tube,
    t_intersection,
)


def _result(estimate: np.ndarray, upper: np.ndarray) -> FootprintCollision:
    n = estimate.shape[1]
    pad = lambda a: np.concatenate([a, a[:, -1:]], axis=1)  # noqa: E731  time points: one more than intervals
    return FootprintCollision(("bicycle", "side_car"), pad(estimate), pad(upper), estimate, upper[:, :n])


def test_each_quantity_says_what_it_is_and_whether_it_is_sound() -> None:
    est = np.array([[0.0, 0.01, 0.02], [0.05, 0.1, 0.0]])
    ub = np.array([[0.01, 0.05, 0.1], [0.2, 0.3, 0.01]])
    q = collision_quantities(_result(est, ub))
    assert (q.estimate.name, q.estimate.kind, q.estimate.sound) == ("estimate", ESTIMATE_KIND, False)
    assert (q.upper_bound.name, q.upper_bound.kind, q.upper_bound.sound) == ("upper_bound", UPPER_BOUND_KIND, True)
    assert "converges to Monte Carlo" in ESTIMATE_KIND and "tested" in ESTIMATE_KIND
    assert q.quantity() is q.upper_bound  # "verified" rests on the upper bound by default
    assert np.allclose(q.upper_bound.interval_sum, ub.sum(axis=1))
    assert np.allclose(q.upper_bound.any_participant(), [0.21, 0.35, 0.11])
    # a verdict names its basis: the estimate may pass where the bound does not
    assert q.below(0.15, basis="estimate") and not q.below(0.15)
    assert q.below(0.35) and not q.below(0.34)
    record = json.loads(json.dumps(q.as_dict()))
    assert record["upper_bound"]["kind"] == UPPER_BOUND_KIND and record["upper_bound"]["sound"] is True
    assert record["estimate"]["per_interval"] == est.tolist()
    assert len(record["estimate"]["per_time"][0]) == est.shape[1] + 1


def test_union_bound_is_capped_at_one() -> None:
    ub = np.array([[0.8, 0.1], [0.7, 0.2]])
    q = collision_quantities(_result(np.zeros((2, 2)), ub))
    assert np.allclose(q.upper_bound.any_participant(), [1.0, 0.3])


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: IntervalQuantity("mean", ("a",), np.zeros((1, 2)), np.zeros((1, 3))), "name"),  # type: ignore[arg-type]  # refused on purpose
        (lambda: IntervalQuantity("estimate", ("a",), np.zeros((2, 2)), np.zeros((2, 3))), "per_interval"),
        (lambda: IntervalQuantity("estimate", ("a",), np.full((1, 2), 1.5), np.zeros((1, 3))), "per_interval"),
        (lambda: IntervalQuantity("estimate", ("a",), np.zeros((1, 2)), np.zeros((1, 2))), "per_time"),
        (lambda: CollisionQuantities(IntervalQuantity("upper_bound", ("a",), np.zeros((1, 2)), np.zeros((1, 3))),
                                     IntervalQuantity("upper_bound", ("a",), np.zeros((1, 2)), np.zeros((1, 3)))),
         "estimate"),
        (lambda: CollisionQuantities(IntervalQuantity("estimate", ("a",), np.zeros((1, 2)), np.zeros((1, 3))),
                                     IntervalQuantity("upper_bound", ("b",), np.zeros((1, 2)), np.zeros((1, 3)))),
         "upper_bound"),
        (lambda: collision_quantities(_result(np.zeros((2, 2)), np.zeros((2, 2)))).below(2.0), "threshold"),
        (lambda: collision_quantities(_result(np.zeros((2, 2)), np.zeros((2, 2)))).quantity("mean"), "basis"),  # type: ignore[arg-type]  # refused on purpose
        (lambda: collision_quantities("not a result"), "result"),  # type: ignore[arg-type]  # refused on purpose
    ],
)
def test_bad_input_names_the_field(make, field: str) -> None:
    with pytest.raises(ReachConfigError, match=field):
        make()


def test_quantities_of_a_real_prediction_are_read_only_and_the_bound_covers_the_estimate_here() -> None:
    scene = t_intersection()
    settings = PredictionSettings(n_steps=6)
    t = np.linspace(0.0, 3.0, 31)
    bicycle = scene.bicycle
    # the ego follows the bicycle's path at its right edge, among the bicycles
    ego = EgoTrajectory.along_path(bicycle.hypotheses[0].path, t, 40.0 + 5.0 * t, scene.ego_body, d_m=-1.0)
    tube = reach_tube(bicycle, settings, TubeSettings(initial_splits=(4, 2)))
    result = footprint_collision([bicycle], settings, [build_participant_chains(bicycle, settings)], [tube], ego)
    q = collision_quantities(result)
    assert q.estimate.per_interval.shape == (1, settings.n_steps)
    assert q.upper_bound.per_time.shape == (1, settings.n_steps + 1)
    with pytest.raises(ValueError):
        q.upper_bound.per_interval[0, 0] = 1.0
    # both quantities see the conflict, the bound above the estimate
    assert q.estimate.interval_sum[0] > 0.0
    assert np.all(q.upper_bound.per_interval >= q.estimate.per_interval - 1e-12)
