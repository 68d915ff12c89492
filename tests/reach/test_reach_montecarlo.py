"""reach.montecarlo: the chain agrees with Monte Carlo of the same model, better on finer cells.

Stated tolerances (1e5 samples, seed 2026, the T-intersection participants, 18 steps of 0.5 s),
as the L1 distance per step between the joint (hypothesis, state cell) interval distributions:

==========  =========================  ==================  =====================
resolution  participant                joint L1, max/step  10 m position L1, max
==========  =========================  ==================  =====================
1.25 m x    bicycle                    <= 0.45             <= 0.20
0.5 m/s     side-road car (2 paths)    <= 0.20             <= 0.08
==========  =========================  ==================  =====================

On the default 5 m x 2 m cells the Markov abstraction diffuses the position much more
(measured in bench/reach_bench.py); the sampling noise of the reference is far smaller than
either disagreement (test below).
"""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import pytest

from reach import PredictionSettings, ReachConfigError, StatePartition, l1_disagreement, predict, simulate_monte_carlo

from .reach_helpers import coarse_positions, refined

N_SAMPLES = 100_000
SEED = 2026
RESOLUTIONS = [(10.0, 4.0), (5.0, 2.0), (2.5, 1.0), (1.25, 0.5)]
TOLERANCE = {"bicycle": (0.45, 0.20), "side_car": (0.20, 0.08)}


@pytest.fixture(scope="module")
def runs(scenario):
    """(chain, Monte Carlo) per participant and resolution."""
    out = {}
    for part in scenario.participants:
        for ds, dv in RESOLUTIONS:
            settings = refined(ds, dv)
            out[(part.name, ds)] = (predict(part, settings), simulate_monte_carlo(part, settings, N_SAMPLES, SEED))
    return out


def coarse_joint(prediction) -> np.ndarray:
    part = prediction.settings.partition
    return np.concatenate([h.p_weight * coarse_positions(h.p_state_interval, part) for h in prediction.hypotheses], axis=1)


@pytest.mark.parametrize("name", ["bicycle", "side_car"])
def test_chain_agrees_with_monte_carlo_on_fine_cells(runs, name: str) -> None:
    chain, mc = runs[(name, 1.25)]
    assert mc.n_samples >= 100_000 and mc.seed == SEED
    joint_tol, position_tol = TOLERANCE[name]
    assert np.all(l1_disagreement(chain, mc, "interval") <= joint_tol)
    assert np.all(l1_disagreement(chain, mc, "time") <= joint_tol)
    assert np.all(np.abs(coarse_joint(chain) - coarse_joint(mc)).sum(axis=1) <= position_tol)


@pytest.mark.parametrize("name", ["bicycle", "side_car"])
def test_disagreement_shrinks_as_cells_are_refined(runs, name: str) -> None:
    mean_l1 = [float(l1_disagreement(*runs[(name, ds)]).mean()) for ds, _ in RESOLUTIONS]
    # each halving of both cell sizes removes at least 10 % of the disagreement (measured: 14-60 %)
    assert all(b <= 0.9 * a for a, b in pairwise(mean_l1)), mean_l1
    position_l1 = [float(np.abs(coarse_joint(c) - coarse_joint(m)).sum(axis=1).mean()) for c, m in
                   (runs[(name, ds)] for ds, _ in RESOLUTIONS)]
    assert all(b < a for a, b in pairwise(position_l1)), position_l1


def test_side_car_hypotheses_are_sampled_by_weight(runs, scenario) -> None:
    _, mc = runs[("side_car", 5.0)]
    weights = [h.p_weight for h in mc.hypotheses]
    np.testing.assert_allclose(weights, [0.6, 0.4], atol=0.005)
    assert sum(weights) == pytest.approx(1.0)


def test_sampling_noise_is_far_below_the_abstraction_error(runs, scenario) -> None:
    settings = PredictionSettings()
    chain, mc = runs[("side_car", 5.0)]
    other = simulate_monte_carlo(scenario.side_car, settings, N_SAMPLES, SEED + 1)
    noise = l1_disagreement(mc, other)
    assert noise.max() <= 0.05
    assert l1_disagreement(chain, mc)[3:].min() >= 5.0 * noise.max()


def test_monte_carlo_distributions_are_probabilities(runs) -> None:
    for _, mc in runs.values():
        for h in mc.hypotheses:
            np.testing.assert_allclose(h.p_state_time.sum(axis=1), 1.0, atol=1e-12)
            np.testing.assert_allclose(h.p_state_interval.sum(axis=1), 1.0, atol=1e-12)
            assert np.all(h.p_state_time >= 0.0) and np.all(h.p_state_time <= 1.0)
            assert np.all(h.pruned_mass == 0.0)


def test_same_seed_same_result_other_seed_other_result(scenario) -> None:
    settings = PredictionSettings(n_steps=4)
    a = simulate_monte_carlo(scenario.side_car, settings, 2000, 11)
    b = simulate_monte_carlo(scenario.side_car, settings, 2000, 11)
    c = simulate_monte_carlo(scenario.side_car, settings, 2000, 12)
    np.testing.assert_array_equal(a.joint("interval"), b.joint("interval"))
    np.testing.assert_array_equal(a.joint("time"), b.joint("time"))
    assert not np.array_equal(a.joint("interval"), c.joint("interval"))


def test_bad_monte_carlo_inputs_are_rejected(scenario) -> None:
    settings = PredictionSettings(n_steps=2)
    with pytest.raises(ReachConfigError, match=r"n_samples = 0: expected an integer >= 1"):
        simulate_monte_carlo(scenario.bicycle, settings, 0, 1)
    with pytest.raises(ReachConfigError, match=r"seed = 1.5: expected an integer"):
        simulate_monte_carlo(scenario.bicycle, settings, 10, 1.5)  # type: ignore[arg-type]
    chain = predict(scenario.bicycle, settings)
    other = predict(scenario.bicycle, PredictionSettings(n_steps=2, partition=StatePartition(ds_m=2.5, dv_mps=1.0)))
    with pytest.raises(ReachConfigError, match=r"expected a prediction on the same partition"):
        l1_disagreement(chain, other)


@pytest.mark.parametrize("who", ["bicycle", "highway_car"])
def test_overapprox_chain_support_contains_every_simulated_cell(request, scenario, who: str) -> None:
    """Sound for occupancy: every cell a Monte Carlo trajectory visits has positive over-approximated probability.

    (Paths without curves: there the driver's Gamma is the same at every state of a cell.)
    """
    part = scenario.bicycle if who == "bicycle" else request.getfixturevalue("highway_car")
    over = PredictionSettings(method="overapprox", prune_below=0.0)
    sim = PredictionSettings(prune_below=0.0)
    chain_over, chain_sim = predict(part, over), predict(part, sim)
    mc = simulate_monte_carlo(part, sim, N_SAMPLES, SEED)
    for kind in ("time", "interval"):
        support = chain_over.joint(kind) > 0.0
        assert np.all(support[mc.joint(kind) > 0.0])
        assert np.all(support[chain_sim.joint(kind) > 0.0])
        assert support.sum() > (chain_sim.joint(kind) > 0.0).sum()  # and strictly larger
    for h in chain_over.hypotheses:
        np.testing.assert_allclose(h.p_state_time.sum(axis=1), 1.0, atol=1e-12)
