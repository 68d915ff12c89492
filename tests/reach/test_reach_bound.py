"""Sound upper bounds (reach.bound) and the ego footprint (reach.footprint) against independent references."""

from __future__ import annotations

import dataclasses
from typing import Literal, TypeGuard

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings as hyp_settings, strategies as st

from reach import (
    Arc,
    Body,
    EgoTrajectory,
    Line,
    Participant,
    Path,
    PathHypothesis,
    PredictionSettings,
    ReachConfigError,
    StatePartition,
    TubeSettings,
    build_participant_chains,
    collision_estimate,
    collision_upper_bound,
    contact_table,
    monte_carlo_collision,
    reach_tube,
    rectangles_overlap,
    t_intersection,
)
from reach.bound import _InputSplits

Turn = Literal["left", "right"]
"""Direction of a path's arc (:class:`reach.Arc`)."""

COARSE = TubeSettings(n_input_splits=4, initial_splits=(10, 4), s_quantum_m=1.0, v_quantum_mps=0.25, prune_below=1e-8)


def _is_turn(turn: str) -> TypeGuard[Turn]:
    return turn in ("left", "right")


def _curved_path(straight_m: float, radius_m: float, angle_rad: float, turn: str) -> Path:
    # a plain str: the property test below draws it; its source stays as it is, since hypothesis
    # derives the derandomized examples from a digest of the test function's source
    assert _is_turn(turn), turn
    arc = Arc(radius_m, angle_rad, turn)
    return Path.from_pieces((0.0, 0.0), 0.0, [Line(straight_m), arc, Line(220.0 - straight_m - arc.length_m)])


def test_speed_limit_range_matches_dense_sampling() -> None:
    scene = t_intersection()
    driver = scene.side_car.driver
    rng = np.random.default_rng(3)
    for h in scene.side_car.hypotheses:
        lo = rng.uniform(0.0, 180.0, 300)
        hi = lo + rng.uniform(0.0, 12.0, 300)
        v_min, v_max = driver.speed_limit_range_mps(h.path, lo, hi)
        for i in range(lo.size):
            dense = driver.speed_limits_mps(h.path, np.linspace(lo[i], hi[i], 4001))
            assert np.all(v_min[:, i] <= dense.min(axis=1) + 1e-9)
            assert np.all(v_max[:, i] >= dense.max(axis=1) - 1e-9)
            # exact, not merely conservative: attained up to the sampling resolution
            finite = np.isfinite(dense.min(axis=1))
            assert np.allclose(v_min[finite, i], dense.min(axis=1)[finite], atol=1e-2)


def test_whole_cell_gamma_covers_the_support_of_every_state_on_a_curve() -> None:
    scene = t_intersection()
    car = scene.side_car
    settings = PredictionSettings()
    part, inputs = settings.partition, settings.inputs
    rng = np.random.default_rng(5)
    s_lo, s_hi, v_lo, v_hi = part.bounds()
    n_pts = 40
    s = rng.uniform(s_lo[:, None], s_hi[:, None], (part.n_cells, n_pts))
    v = rng.uniform(v_lo[:, None], v_hi[:, None], (part.n_cells, n_pts))
    free, restricted = car.driver.free_and_restricted(inputs)
    misses = {}
    for h in car.hypotheses:
        p_r = car.driver.p_restricted(h.path, s, v)  # at continuous states
        state_support = ((1.0 - p_r)[..., None, None] * free + p_r[..., None, None] * restricted) > 0.0
        for evaluate in ("bound", "centre"):
            gamma = car.driver.input_matrices(h.path, part, inputs, evaluate)[:-1] > 0.0
            misses[(h.name, evaluate)] = int((state_support & ~gamma[:, None]).sum())
    assert all(misses[(h.name, "bound")] == 0 for h in car.hypotheses), misses
    assert sum(misses[(h.name, "centre")] for h in car.hypotheses) > 0, "the centre evaluation should miss states"


def test_quantile_pieces_contain_the_next_input_cell_of_every_state() -> None:
    driver = t_intersection().side_car.driver
    free, restricted = driver.free_and_restricted(PredictionSettings().inputs)
    splits = _InputSplits.build(free, restricted)
    n_u = free.shape[0]
    used = splits.mass.sum(axis=1) > 0
    assert np.allclose(splits.mass.sum(axis=1)[used], 1.0)
    rng = np.random.default_rng(11)
    for _ in range(3000):
        a_lo, a_hi = np.sort(rng.integers(0, n_u, 2))
        status = int(rng.integers(0, 3))
        a = int(rng.integers(a_lo, a_hi + 1))
        restricted_now = {0: False, 1: True, 2: bool(rng.random() < 0.5)}[status]
        column = restricted[:, a] if restricted_now else free[:, a]
        q = rng.random()
        b = min(int(np.searchsorted(np.cumsum(column), q, side="right")), n_u - 1)
        combo = _InputSplits.combo(a_lo, a_hi, status, n_u)
        cuts = np.concatenate([[0.0], np.cumsum(splits.mass[combo])])
        piece = min(int(np.searchsorted(cuts, q, side="right")) - 1, splits.mass.shape[1] - 1)
        assert splits.b_lo[combo, piece] <= b <= splits.b_hi[combo, piece]
        if a_lo == a_hi and status != 2:  # one known column: the coupling is exact
            assert splits.b_lo[combo, piece] == splits.b_hi[combo, piece]


def test_tube_weights_never_exceed_one_and_conserve_mass_on_a_straight_path() -> None:
    scene = t_intersection()
    tube = reach_tube(scene.bicycle, PredictionSettings(n_steps=8), COARSE)
    for h in tube.hypotheses:
        totals = np.array([w.sum() for w in h.weight])
        assert np.all(totals <= 1.0 + 1e-9)
        assert np.allclose(totals + h.pruned_mass, 1.0, atol=1e-9)  # nothing leaves the range within 8 steps


@hyp_settings(max_examples=40, deadline=None, derandomize=True)
@given(
    cx=st.floats(-3.0, 3.0), cy=st.floats(-3.0, 3.0), ha=st.floats(-np.pi, np.pi), hb=st.floats(-np.pi, np.pi),
    la=st.floats(0.3, 3.0), wa=st.floats(0.3, 2.0), lb=st.floats(0.3, 3.0), wb=st.floats(0.3, 2.0),
)
def test_rectangle_overlap_agrees_with_point_sampling(cx, cy, ha, hb, la, wa, lb, wb) -> None:
    """Sampled points of ``a`` inside ``b`` prove overlap; the separating-axis test must then say so, and vice versa
    (up to a sampling resolution: a thin sliver may be missed by the samples)."""
    g = np.linspace(-1.0, 1.0, 61)
    u, w = np.meshgrid(g * la, g * wa)
    px = u * np.cos(ha) - w * np.sin(ha)
    py = u * np.sin(ha) + w * np.cos(ha)
    rx = (px - cx) * np.cos(hb) + (py - cy) * np.sin(hb)
    ry = -(px - cx) * np.sin(hb) + (py - cy) * np.cos(hb)
    inside = (np.abs(rx) < lb) & (np.abs(ry) < wb)
    sat = bool(rectangles_overlap(0.0, 0.0, ha, (la, wa), cx, cy, hb, (lb, wb)))
    if inside.any():
        assert sat
    # shrunk copies that still overlap under SAT must show sampled overlap of the originals
    if bool(rectangles_overlap(0.0, 0.0, ha, (0.9 * la, 0.9 * wa), cx, cy, hb, (0.9 * lb, 0.9 * wb))):
        assert inside.any()


def test_contact_table_is_conservative_for_random_bodies_in_each_bin() -> None:
    scene = t_intersection()
    car = scene.side_car
    settings = PredictionSettings()
    tube = reach_tube(car, settings, COARSE)
    t = np.linspace(0.0, 9.0, 91)
    ego = EgoTrajectory.along_path(scene.ego_path, t, 16.0 * t, scene.ego_body)
    rng = np.random.default_rng(2)
    edges = tube.bin_edges_m
    d_lo, d_hi, p_sub = tube.lateral_cells()
    assert d_lo.size == car.strips.n_strips * tube.tube_settings.lateral_splits and np.isclose(p_sub.sum(), 1.0)
    from reach.footprint import _hits, prediction_instants_s

    n_collisions = 0
    for h in car.hypotheses:
        table = contact_table(tube, h.path, ego)
        if not table.any():
            continue
        flagged = np.flatnonzero(table.any(axis=(0, 2)))
        b = rng.integers(max(flagged.min() - 8, 0), min(flagged.max() + 9, edges.size - 1), 4000)  # near the conflict
        k = rng.integers(0, d_lo.size, 4000)
        s = rng.uniform(edges[b], edges[b + 1])
        d = rng.uniform(d_lo[k], d_hi[k])
        exact = _hits(car, h.path, ego, prediction_instants_s(settings), s, d, 0.0)  # (n_instants, 4000)
        n_collisions += int(exact.sum())
        assert not np.any(exact & ~table[:, b, k])
    assert n_collisions > 100, "the samples should contain collisions for the test to be meaningful"


def _participant(path: Path, v0: float, car: Participant) -> Participant:
    return dataclasses.replace(car, hypotheses=(PathHypothesis("h", path, 1.0),), initial_s_m=(10.0, 16.0),
                               initial_v_mps=(v0, v0 + 2.0))


def _crossing_case(
    curved: bool, straight_m: float, radius_m: float, turn: Turn, v0: float, ego_speed: float, crossing_s: float,
    ego_angle: float,
) -> tuple[Participant, PredictionSettings, EgoTrajectory]:
    """A car on a straight or curved path; the ego crosses it at ``crossing_s`` after 2.5 s (10 steps)."""
    path = (_curved_path(straight_m, radius_m, np.pi / 2, turn) if curved
            else Path.from_pieces((0.0, 0.0), 0.0, [Line(221.0)]))
    participant = _participant(path, v0, t_intersection().side_car)
    settings = PredictionSettings(n_steps=10)
    xy, heading = path.pose(crossing_s)
    direction = float(heading) + ego_angle
    t = np.linspace(0.0, settings.n_steps * settings.dt_s, 51)
    along = ego_speed * (t - 2.5)
    ego = EgoTrajectory(t, xy[0] + along * np.cos(direction), xy[1] + along * np.sin(direction),
                        np.full(t.shape, direction), Body(4.0, 2.0))
    return participant, settings, ego


@hyp_settings(max_examples=6, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow],
              phases=[Phase.explicit, Phase.generate])  # no shrinking: a failure shows its example at once
@given(
    curved=st.booleans(),
    straight_m=st.floats(25.0, 60.0),
    radius_m=st.floats(8.0, 25.0),
    turn=st.sampled_from(["left", "right"]),
    v0=st.floats(4.0, 14.0),
    ego_speed=st.floats(6.0, 18.0),
    crossing_s=st.floats(30.0, 70.0),
    ego_angle=st.floats(0.3, 2.8),
)
def test_upper_bound_is_above_the_monte_carlo_confidence_limit(
    curved: bool, straight_m: float, radius_m: float, turn: str, v0: float, ego_speed: float, crossing_s: float,
    ego_angle: float,
) -> None:
    """Random straight and curved paths, initial speeds and ego plans: ``upper_bound >= UCL_99.9%`` everywhere.

    The estimate's L1 over the intervals shrinks under refinement (10 m x 4 m/s, 5 m x 2 m/s,
    2.5 m x 1 m/s; each step may lose 0.01 to the reference's own noise), falls on the finest
    cells to at most 60% of its value on the coarsest (+ 0.01), and is there within the
    stated tolerance ``0.1 + 15%`` of the Monte Carlo interval sum.
    """
    path = (_curved_path(straight_m, radius_m, np.pi / 2, turn) if curved
            else Path.from_pieces((0.0, 0.0), 0.0, [Line(221.0)]))
    participant = _participant(path, v0, t_intersection().side_car)
    settings = PredictionSettings(n_steps=10)
    # the ego crosses the participant's path at arc length crossing_s, arriving there after 2.5 s
    xy, heading = path.pose(crossing_s)
    direction = float(heading) + ego_angle
    t = np.linspace(0.0, settings.n_steps * settings.dt_s, 51)
    along = ego_speed * (t - 2.5)
    ego = EgoTrajectory(t, xy[0] + along * np.cos(direction), xy[1] + along * np.sin(direction),
                        np.full(t.shape, direction), Body(4.0, 2.0))
    tube = reach_tube(participant, settings, COARSE)
    ub_time, ub_interval = collision_upper_bound(tube, ego)
    mc = monte_carlo_collision(participant, settings, ego, 4000, 17)
    assert np.all(ub_interval >= mc.interval_upper_confidence(0.999) - 1e-12), (ub_interval, mc.interval)
    assert np.all(ub_time >= mc.per_instant[:: settings.n_substeps])
    errors = []
    for ds, dv in ((10.0, 4.0), (5.0, 2.0), (2.5, 1.0)):
        fine = dataclasses.replace(settings, partition=StatePartition(ds_m=ds, dv_mps=dv))
        est = collision_estimate(participant, fine, build_participant_chains(participant, fine), ego)[1]
        errors.append(float(np.abs(est - mc.interval).sum()))
    noise = 0.01  # Monte Carlo noise of the 4000-sample reference on an L1 over the intervals
    assert errors[1] <= errors[0] + noise and errors[2] <= errors[1] + noise, errors
    assert errors[2] <= 0.6 * errors[0] + noise, errors
    assert errors[2] <= 0.1 + 0.15 * float(mc.interval.sum()), errors


def test_the_coverage_check_rejects_an_unsound_time_interval_treatment() -> None:
    """The check of the Hypothesis test can fail: taking each interval's start instant for the
    whole interval (a time-point set instead of the interval's sweep) falls below the Monte
    Carlo 99.9% limit on a crossing where the sound bound stays above it."""
    participant, settings, ego = _crossing_case(False, 40.0, 10.0, "left", 8.0, 12.0, 50.0, 1.57)
    tube = reach_tube(participant, settings, COARSE)
    ub_time, ub_interval = collision_upper_bound(tube, ego)
    ucl = monte_carlo_collision(participant, settings, ego, 4000, 17).interval_upper_confidence(0.999)
    assert np.all(ub_interval >= ucl - 1e-12)
    assert np.any(ub_time[:-1] < ucl - 1e-12), "the start-instant variant should miss part of some interval"


def test_both_couplings_cover_monte_carlo_on_a_curve_and_only_per_cell_duplicates_weight() -> None:
    """A car that brakes for a curve straddles the speed limit: ``per_cell`` takes the elementwise
    maximum of the free and restricted columns there (weights above 1), ``quantile`` never
    duplicates weight; both stay above the Monte Carlo 99.9% limit in every interval."""
    participant, settings, ego = _crossing_case(True, 30.0, 12.0, "right", 10.0, 10.0, 40.0, 1.2)
    mc = monte_carlo_collision(participant, settings, ego, 4000, 17)
    assert mc.interval.sum() > 0.1  # a real conflict
    ucl = mc.interval_upper_confidence(0.999)
    heaviest = {}
    for coupling in ("per_cell", "quantile"):
        tube = reach_tube(participant, settings, dataclasses.replace(COARSE, coupling=coupling))
        ub = collision_upper_bound(tube, ego)[1]
        assert np.all(ub >= ucl - 1e-12), (coupling, ub, mc.interval)
        heaviest[coupling] = max(float(w.sum()) for w in tube.hypotheses[0].weight)
    assert heaviest["quantile"] <= 1.0 + 1e-9 < heaviest["per_cell"], heaviest


def test_tube_settings_reject_an_unknown_coupling() -> None:
    with pytest.raises(ReachConfigError, match="coupling"):
        TubeSettings(coupling="centre")  # type: ignore[arg-type]  # an unknown coupling on purpose: it must be refused
    with pytest.raises(ReachConfigError, match="lateral_splits"):
        TubeSettings(lateral_splits=0)


@pytest.fixture(scope="module")
def side_car_at_16_mps():
    scene = t_intersection()
    settings = PredictionSettings()
    t = np.linspace(0.0, 9.0, 91)
    ego = EgoTrajectory.along_path(scene.ego_path, t, 16.0 * t, scene.ego_body)
    mc = monte_carlo_collision(scene.side_car, settings, ego, 40_000, 2026)
    return scene, settings, ego, mc


def test_side_car_estimate_is_within_25_percent_of_monte_carlo(side_car_at_16_mps) -> None:
    scene, settings, ego, mc = side_car_at_16_mps
    chains = build_participant_chains(scene.side_car, settings)
    est_time, est = collision_estimate(scene.side_car, settings, chains, ego)
    assert mc.interval.sum() > 0.05  # the Monte Carlo reference sees the conflict
    assert abs(est.sum() - mc.interval.sum()) <= 0.25 * mc.interval.sum()
    assert est_time.shape == (settings.n_steps + 1,) and est.shape == (settings.n_steps,)


def test_side_car_estimate_converges_under_refinement(side_car_at_16_mps) -> None:
    scene, settings, ego, mc = side_car_at_16_mps
    errors = []
    for ds, dv in ((10.0, 4.0), (5.0, 2.0)):
        fine = dataclasses.replace(settings, partition=StatePartition(ds_m=ds, dv_mps=dv))
        est = collision_estimate(scene.side_car, fine, build_participant_chains(scene.side_car, fine), ego)[1]
        errors.append(float(np.abs(est - mc.interval).sum()))
    assert errors[1] < errors[0]


def test_side_car_upper_bound_is_above_monte_carlo(side_car_at_16_mps) -> None:
    scene, settings, ego, mc = side_car_at_16_mps
    tube = reach_tube(scene.side_car, settings, COARSE)
    _, ub = collision_upper_bound(tube, ego)
    assert np.all(ub >= mc.interval_upper_confidence(0.999) - 1e-12)
    assert ub.sum() > mc.interval.sum()


def test_gamma_evaluation_defaults_by_method_and_rejects_unknown_names() -> None:
    assert PredictionSettings().gamma_evaluation_used == "centre"
    assert PredictionSettings(method="overapprox").gamma_evaluation_used == "bound"
    assert PredictionSettings(gamma_evaluation="mean").gamma_evaluation_used == "mean"
    with pytest.raises(ReachConfigError, match="gamma_evaluation"):
        PredictionSettings(gamma_evaluation="corner")  # type: ignore[arg-type]  # an unknown name on purpose: it must be refused
    car = t_intersection().side_car
    settings = PredictionSettings()
    path = car.hypotheses[0].path
    with pytest.raises(ReachConfigError, match="evaluate"):
        car.driver.input_matrices(path, settings.partition, settings.inputs, "corner")  # type: ignore[arg-type]  # refused on purpose
    # the mean lies between the whole-cell extremes of the restriction, cell by cell
    free, restricted = car.driver.free_and_restricted(settings.inputs)
    mean = car.driver.input_matrices(path, settings.partition, settings.inputs, "mean")[:-1]
    s_lo, s_hi, v_lo, v_hi = settings.partition.bounds()
    p_min, p_max = car.driver.p_restricted_range(path, s_lo, s_hi, v_lo, v_hi)
    for p_r, sign in ((p_min, 1.0), (p_max, -1.0)):
        bound = (1.0 - p_r)[:, None, None] * free + p_r[:, None, None] * restricted
        # Gamma is affine in p_r: mean(p_r) in [p_min, p_max] elementwise along (restricted - free)
        assert np.all(sign * ((mean - bound) * (restricted - free)[None]) >= -1e-12)
