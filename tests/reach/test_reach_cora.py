"""The CORA convention option: each of CORA's Markov-chain conventions in effect."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from reach import (
    AlthoffLongitudinalModel,
    PredictionSettings,
    ReachConfigError,
    StatePartition,
    TransitionSpec,
    build_instant_matrices,
    build_participant_chains,
    build_transition_matrices,
    predict,
    simulate_monte_carlo,
    t_intersection,
)
from reach.transitions import Conventions

CAR = AlthoffLongitudinalModel.car()


def test_time_interval_uses_the_instants_after_zero() -> None:
    cases: tuple[tuple[Conventions, int], ...] = (("default", 0), ("cora", 1))  # (conventions, first instant)
    for conventions, first in cases:
        spec = TransitionSpec(CAR, conventions=conventions)
        built = build_transition_matrices(spec)
        instants = build_instant_matrices(spec)
        for a in range(spec.inputs.n_u):
            mean = sum(instants[j][a] for j in range(first, spec.n_substeps + 1)) / (spec.n_substeps + 1 - first)
            assert abs(mean - built.phi_interval[a]).max() < 1e-12
    default = build_transition_matrices(TransitionSpec(CAR)).phi_interval[3]
    cora = build_transition_matrices(TransitionSpec(CAR, conventions="cora")).phi_interval[3]
    assert abs(default - cora).max() > 0.05  # the start cell's weight 1/6 moves to later instants


def test_cells_are_closed_above_with_cora() -> None:
    part = StatePartition()
    edges = np.array([0.0, 5.0, 10.0, 199.99, 200.0])
    v = np.full(edges.shape, 3.0)
    floor_cells = part.cell_of(edges, v) // part.n_v
    ceil_cells = np.where(part.cell_of(edges, v, upper_closed=True) == part.outside, -1,
                          part.cell_of(edges, v, upper_closed=True) // part.n_v)
    assert floor_cells.tolist() == [0, 1, 2, 39, part.outside // part.n_v]
    assert ceil_cells.tolist() == [-1, 0, 1, 39, 39]  # (lo, hi]: 0 m is outside, 200 m is the last cell
    assert part.cell_of(4.0, np.array([2.0, 0.0]), upper_closed=True).tolist() == [0, 0]  # speed 2 in (0, 2]


def test_cora_scenario_starts_in_input_cell_four_and_the_bicycle_brakes_with_seven() -> None:
    scene = t_intersection(conventions="cora")
    settings = PredictionSettings(conventions="cora")
    for p in scene.participants:
        p0 = p.initial_distribution(settings).reshape(settings.inputs.n_u, -1).sum(axis=1)
        assert p0.tolist() == [0.0, 0.0, 0.0, 1.0, 0.0, 0.0]
    bike = scene.bicycle.model
    (s,), (v,) = bike.trajectory(0.0, 7.0, -1.0, [1.0])
    assert v == pytest.approx(0.0) and s == pytest.approx(3.5)  # 7 m/s^2: stops after 1 s
    _, (v_up,) = bike.trajectory(0.0, 1.0, 1.0, [0.5])
    assert v_up == pytest.approx(2.25)  # accelerates with 2.5 m/s^2 as before
    assert t_intersection().bicycle.model.braking_gain_mps2 == 2.5
    with pytest.raises(ReachConfigError, match="conventions"):
        t_intersection(conventions="CORA")
    with pytest.raises(ReachConfigError, match="conventions"):
        TransitionSpec(CAR, conventions="matlab")  # type: ignore[arg-type]  # unknown conventions on purpose: they must be refused


def test_cora_pruning_matches_an_independent_dense_loop() -> None:
    scene = t_intersection(conventions="cora")
    settings = PredictionSettings(conventions="cora", n_steps=8)
    car = scene.side_car
    chains = build_participant_chains(car, settings)
    pred = predict(car, settings, chains)
    n_u, n = settings.inputs.n_u, settings.partition.n_cells + 1
    threshold = 10.0 / (n_u * n)
    assert settings.cora_prune_threshold == threshold
    for h, c in zip(pred.hypotheses, chains, strict=True):
        p = car.initial_distribution(settings).reshape(n_u, n)
        phi = [m.toarray() for m in c.matrices.phi_time]
        total_pruned = 0.0
        for k in range(settings.n_steps):
            q = np.stack([phi[a] @ p[a] for a in range(n_u)])
            small = q <= threshold
            total_pruned += q[small].sum()
            q[small] = 0.0
            p = np.einsum("iab,bi->ai", c.gamma, q)  # Gamma of every state cell mixes its inputs
            assert np.allclose(p.sum(axis=0), h.p_state_time[k + 1], atol=1e-12)
        assert h.pruned_mass.sum() == pytest.approx(total_pruned, abs=1e-12)
        assert h.pruned_mass.sum() > 0.0  # the threshold removes mass
        sums = h.p_state_time.sum(axis=1) + np.concatenate([[0.0], np.cumsum(h.pruned_mass)])
        assert np.allclose(sums, 1.0, atol=1e-9)


def test_monte_carlo_follows_the_same_conventions() -> None:
    scene = t_intersection(conventions="cora")
    settings = PredictionSettings(conventions="cora", n_steps=4)
    mc = simulate_monte_carlo(scene.bicycle, settings, 20_000, 5)
    chain = predict(scene.bicycle, settings)
    err = np.abs(mc.joint("interval") - chain.joint("interval")).sum(axis=1)
    default = PredictionSettings(n_steps=4)
    mc_default = simulate_monte_carlo(t_intersection(conventions="cora").bicycle, default, 20_000, 5)
    err_mixed = np.abs(mc_default.joint("interval") - chain.joint("interval")).sum(axis=1)
    assert err.mean() < err_mixed.mean()  # the chain matches Monte Carlo of its own conventions better
    assert sp.issparse(build_transition_matrices(settings.transition_spec(scene.bicycle.model)).phi_time[0])
