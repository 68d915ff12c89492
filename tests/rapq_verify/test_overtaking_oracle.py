"""The overtaking oracle (tests/rapq_verify/overtaking_oracle.py), checked by independent means.

- geometry: the separating-axis overlap test against exact convex polygon clipping;
- Monte Carlo collision probability of a fixed ego against participants whose answer is
  known in closed form (constant speed, uniform start, the bicycle's lateral strips);
- the trajectory sampler against :func:`reach.simulate_monte_carlo` (another
  implementation of the same model), binned;
- the ego's candidates: friction circle, the planner's lane-change profile, what counts
  as an overtaking;
- the Wilson bounds solve their defining quadratic; the decision rule on made-up counts
  (and its monotonicity law under dominance, by Hypothesis);
- the oracle on Example 2: a safe overtaking exists without a threat, none when the
  side car comes down the overtaking lane in every window, decisions do not improve with
  more turn weight, reproducible from the seed.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings as hyp_settings, strategies as st

import reach
from rapq_verify.overtaking import LANE_WIDTH_M, OvertakingConfig, _lane_change

from .overtaking_oracle import (
    Counts,
    EgoCandidates,
    OracleSettings,
    OvertakingOracle,
    ParticipantSamples,
    collision_events,
    decide,
    estimate,
    example2_participants,
    rectangles_overlap,
    sample_participant,
    wilson_bounds,
)

CONFIG = OvertakingConfig()
TAU = CONFIG.thresholds.tau_p
PER = round(CONFIG.prediction_dt_s / CONFIG.control_dt_s)
K = CONFIG.n_intervals
WEIGHTS = (0.0, 0.05, 0.1, 0.25, 0.5)
RANK = {"none": 0, "undecided": 1, "exists": 2}
SMALL = OracleSettings(n_samples=2000, start_step_s=0.1)


@pytest.fixture(scope="module")
def oracle() -> OvertakingOracle:
    return OvertakingOracle(CONFIG, SMALL)


@pytest.fixture(scope="module")
def sub_grid(oracle: OvertakingOracle) -> dict[float, tuple]:
    """Far back on the side road (late), coming down the overtaking lane, far down it (past the ego at once)."""
    return {s: oracle.verdicts(s, WEIGHTS) for s in (5.0, 105.0, 185.0)}


# --------------------------------------------------------------------------- geometry


def _corners(x: float, y: float, th: float, hl: float, hw: float) -> np.ndarray:
    u, v = np.array([math.cos(th), math.sin(th)]), np.array([-math.sin(th), math.cos(th)])
    return np.array([[x, y] + a * hl * u + b * hw * v for a, b in ((1, 1), (-1, 1), (-1, -1), (1, -1))])


def _clip_area(subject: np.ndarray, clip: np.ndarray) -> float:
    """Area of the intersection of two convex counter-clockwise polygons (Sutherland-Hodgman)."""
    out = list(subject)
    for i in range(len(clip)):
        a, b = clip[i], clip[(i + 1) % len(clip)]
        edge = b - a
        inp, out = out, []
        if not inp:
            break

        def inside(p: np.ndarray, a: np.ndarray = a, edge: np.ndarray = edge) -> bool:
            return edge[0] * (p[1] - a[1]) - edge[1] * (p[0] - a[0]) >= 0.0

        for j in range(len(inp)):
            p, q = inp[j], inp[(j + 1) % len(inp)]
            if inside(q):
                if not inside(p):
                    out.append(_cross(p, q, a, b))
                out.append(q)
            elif inside(p):
                out.append(_cross(p, q, a, b))
    if len(out) < 3:
        return 0.0
    pts = np.array(out)
    return 0.5 * abs(float(np.dot(pts[:, 0], np.roll(pts[:, 1], -1)) - np.dot(pts[:, 1], np.roll(pts[:, 0], -1))))


def _cross(p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d1, d2 = q - p, b - a
    t = ((a[0] - p[0]) * d2[1] - (a[1] - p[1]) * d2[0]) / (d1[0] * d2[1] - d1[1] * d2[0])
    return p + t * d1


def test_separating_axis_test_agrees_with_polygon_clipping() -> None:
    rng = np.random.default_rng(7)
    n = 3000
    a = np.column_stack([np.zeros(n), np.zeros(n), rng.uniform(-np.pi, np.pi, n)])
    b = np.column_stack([rng.uniform(-3.5, 3.5, n), rng.uniform(-3.5, 3.5, n), rng.uniform(-np.pi, np.pi, n)])
    got = rectangles_overlap(a[:, 0], a[:, 1], a[:, 2], 1.75, 1.0, b[:, 0], b[:, 1], b[:, 2], 1.0, 0.5)
    area = np.array([_clip_area(_corners(a[i, 0], a[i, 1], a[i, 2], 1.75, 1.0), _corners(b[i, 0], b[i, 1], b[i, 2], 1.0, 0.5)) for i in range(n)])
    decided = (area > 1e-6) | (area == 0.0)           # leave out slivers at the tolerance of the clipper
    assert decided.mean() > 0.99 and 0.2 < got.mean() < 0.8
    np.testing.assert_array_equal(got[decided], area[decided] > 0.0)


def test_touching_rectangles_do_not_overlap() -> None:
    assert not rectangles_overlap(np.array(0.0), np.array(0.0), np.array(0.0), 1.0, 1.0,
                                  np.array(2.0), np.array(0.0), np.array(0.0), 1.0, 1.0)
    assert rectangles_overlap(np.array(0.0), np.array(0.0), np.array(0.0), 1.0, 1.0,
                              np.array(1.999), np.array(0.0), np.array(0.0), 1.0, 1.0)


def _first(samples: ParticipantSamples, n: int) -> ParticipantSamples:
    cut = {name: getattr(samples, name)[..., :n] for name in ("s_m", "v_mps", "d_m", "x_m", "y_m", "heading_rad",
                                                               "present")}
    return dataclasses.replace(samples, **cut)


@pytest.mark.parametrize("who", ["bicycle", "turn_right", "turn_left"])
def test_pruned_collision_search_equals_brute_force(oracle: OvertakingOracle, who: str) -> None:
    """The broad phase and the shared-pose grouping change nothing: every pair at every instant."""
    ego = oracle.ego.select(np.arange(0, oracle.ego.n, 7))
    full = oracle.bicycle_samples[0] if who == "bicycle" else oracle.side_car_samples(105.0, who, 0)
    other = _first(full, 400)
    got = collision_events(ego, other, PER, K)
    hit = rectangles_overlap(ego.x_m.T[:, :, None], ego.y_m.T[:, :, None], ego.heading_rad.T[:, :, None],
                             ego.half_length_m, ego.half_width_m, other.x_m[:, None, :], other.y_m[:, None, :],
                             other.heading_rad[:, None, :], other.half_length_m, other.half_width_m)
    hit &= other.present[:, None, :]                                   # (instant, candidate, sample)
    expected = np.stack([hit[k * PER:(k + 1) * PER + 1].any(axis=0) for k in range(K)], axis=1)
    np.testing.assert_array_equal(got, expected)
    if who != "turn_left":
        assert expected.sum() > 20                                     # the comparison is not between zeros


# --------------------------------------------------------------------------- Monte Carlo against exact answers


def _stationary_ego(y_m: float, d_m: float) -> EgoCandidates:
    n_t = CONFIG.n_control_steps + 1
    full = np.full((1, n_t), 1.0)
    return EgoCandidates(start_s=np.array([np.inf]), gap_m=np.array([0.0]), return_s=np.array([np.inf]),
                         overtakes=np.array([False]), times_s=np.asarray(CONFIG.control_dt_s * np.arange(n_t), dtype=np.float64),
                         s_m=y_m * full, d_m=d_m * full, speed_mps=0.0 * full, d_rate_mps=0.0 * full,
                         a_lat_mps2=0.0 * full, a_tan_mps2=0.0 * full, x_m=(1.75 - d_m) * full, y_m=y_m * full,
                         heading_rad=np.pi / 2 * full, half_length_m=1.75, half_width_m=1.0)


def _cruiser(strips: reach.LateralStrips) -> reach.Participant:
    """A 2 m x 1 m road user along the ego lane at exactly 5 m/s from s0 ~ U[0, 10] m.

    At its speed cap every accelerating input gives zero acceleration, and the driver
    almost surely keeps the top input cell (priority 1 - 1e-12).
    """
    path = reach.Path.from_pieces((1.75, 0.0), math.pi / 2, [reach.Line(201.0)])
    driver = reach.DriverModel(p_free=(1e-12, 0.0, 0.0, 0.0, 0.0, 1.0 - 1e-12))
    return reach.Participant(name="cruiser", model=reach.AlthoffLongitudinalModel(2.5, 2.5, v_max_mps=5.0),
                             body=reach.Body(2.0, 1.0), strips=strips,
                             hypotheses=(reach.PathHypothesis("lane", path),), initial_s_m=(0.0, 10.0),
                             initial_v_mps=(5.0, 5.0), driver=driver)


def _exact_longitudinal(k: int) -> float:
    """P(the cruiser meets the ego at rest at y = 50 m in [k T, (k + 1) T]).

    The bodies overlap while the cruiser's centre is in (50 - 2.75, 50 + 2.75); in the
    interval it covers [s0 + 2.5 k, s0 + 2.5 (k + 1)], so s0 must lie in
    (44.75 - 2.5 k, 52.75 - 2.5 k), intersected with [0, 10]. The sampled instants are
    0.25 m apart, less than the 5.5 m overlap, so the sampled event is the same.
    """
    lo, hi = max(44.75 - 2.5 * k, 0.0), min(52.75 - 2.5 * k, 10.0)
    return max(hi - lo, 0.0) / 10.0


@pytest.mark.parametrize(("strips", "ego_d_m", "lateral"), [
    (reach.LateralStrips(0.5, (1.0,)), 0.0, 1.0),
    # the bicycle's strips: centre in [-1.75, -0.25] m with weights 3:2:1 (right edge first);
    # an ego at d = 1 m meets a 1 m wide body iff its centre is above -0.5 m: (1/6) * (0.25 / 0.5)
    (reach.LateralStrips.bicycle(), 1.0, 1.0 / 12.0),
])
def test_collision_probability_of_a_fixed_ego_matches_the_exact_answer(strips, ego_d_m: float, lateral: float) -> None:
    n = 10_000
    samples = sample_participant(_cruiser(strips), 0, n, np.random.default_rng(11), CONFIG.prediction_dt_s, K, PER)
    np.testing.assert_allclose(samples.v_mps, 5.0)
    events = collision_events(_stationary_ego(50.0, ego_d_m), samples, PER, K)
    counts = events[0].sum(axis=1)
    exact = np.array([_exact_longitudinal(k) for k in range(K)]) * lateral
    assert exact.max() > 0.05 and (exact == 0.0).sum() >= 10
    lo, hi = wilson_bounds(counts, n, 4.0)
    assert np.all((lo <= exact) & (exact <= hi)), (counts / n, exact)
    assert np.all(counts[exact == 0.0] == 0)


def test_sampler_agrees_with_reach_monte_carlo() -> None:
    """The same model, two implementations: binned positions agree to sampling noise (side car's curves, braking)."""
    _, car = example2_participants(CONFIG)
    right = dataclasses.replace(car, hypotheses=(dataclasses.replace(car.hypotheses[0], p_weight=1.0),))
    settings = reach.PredictionSettings(dt_s=CONFIG.prediction_dt_s, n_steps=K)
    n = 20_000
    ours = sample_participant(right, 0, n, np.random.default_rng(3), CONFIG.prediction_dt_s, K, PER, settings)
    part = settings.partition
    at_steps = ours.s_m[::PER]
    cells = np.where(ours.present[::PER], part.cell_of(at_steps, ours.v_mps[::PER]), part.outside)
    hist = np.stack([np.bincount(c, minlength=part.n_cells + 1) / n for c in cells])
    ref = [reach.simulate_monte_carlo(right, settings, n, seed).hypotheses[0].p_state_time for seed in (1, 2)]

    def positions(p: np.ndarray) -> np.ndarray:   # 10 m position bins and the outside cell
        inside = part.position_marginal(p)
        return np.concatenate([inside.reshape(len(p), -1, 2).sum(axis=2), p[:, -1:]], axis=1)

    noise = np.abs(positions(ref[0]) - positions(ref[1])).sum(axis=1)
    ours_l1 = np.abs(positions(hist) - positions(ref[0])).sum(axis=1)
    assert noise.max() < 0.06
    assert ours_l1.max() <= 2.0 * noise.max() + 0.01, (ours_l1.max(), noise.max())
    # and the speed cells: distribution per step (the side car reaches its 20 m/s cap)
    def speeds(p: np.ndarray) -> np.ndarray:
        return p[:, :-1].reshape(len(p), part.n_s, part.n_v).sum(axis=1)

    assert np.abs(speeds(hist) - speeds(ref[0])).sum(axis=1).max() <= 2.0 * np.abs(
        speeds(ref[0]) - speeds(ref[1])).sum(axis=1).max() + 0.01


# --------------------------------------------------------------------------- the ego's candidates


def test_candidates_follow_the_papers_ego_model_and_the_planners_lane_change(oracle: OvertakingOracle) -> None:
    every = oracle.all_candidates
    total = np.hypot(every.a_lat_mps2, every.a_tan_mps2)
    assert total.max() <= 5.0 + 1e-9                      # friction circle, incl. the lane change's a_N
    assert every.speed_mps.max() <= 20.0 and every.speed_mps.min() >= 0.0
    assert np.all((every.d_m >= -1e-12) & (every.d_m <= LANE_WIDTH_M + 1e-12))
    t = every.times_s
    for c in range(0, every.n, 37):
        t0 = every.start_s[c]
        out = [_lane_change(0.0, LANE_WIDTH_M, tau, CONFIG.lane_change_s) for tau in t - t0]
        back = [_lane_change(LANE_WIDTH_M, 0.0, tau, CONFIG.lane_change_s) for tau in t - every.return_s[c]]
        d_expected = np.where(t < every.return_s[c], [o[0] for o in out], [b[0] for b in back])
        a_expected = np.where(t < every.return_s[c], [o[1] for o in out], [b[1] for b in back])
        np.testing.assert_allclose(every.d_m[c], d_expected, atol=1e-12)
        np.testing.assert_allclose(every.a_lat_mps2[c], a_expected, atol=1e-12)
    # the body points where the ego goes (central differences of its path)
    motion = np.arctan2(every.y_m[:, 2:] - every.y_m[:, :-2], every.x_m[:, 2:] - every.x_m[:, :-2])
    np.testing.assert_allclose(every.heading_rad[:, 1:-1], motion, atol=1e-2)  # O(dt) where a_N jumps
    assert np.abs(every.heading_rad - np.pi / 2).max() > 0.1
    # before t0 every candidate is the same (following) trajectory
    late = every.start_s == every.start_s.max()
    i0 = round(every.start_s.max() / CONFIG.control_dt_s)
    assert np.ptp(every.s_m[late, : i0 + 1], axis=0).max() == 0.0


def test_what_counts_as_an_overtaking(oracle: OvertakingOracle) -> None:
    ego, every = oracle.ego, oracle.all_candidates
    assert 0 < ego.n < every.n and np.all(ego.overtakes)
    bicycle = oracle.bicycle_samples[0]
    front = np.quantile(bicycle.s_m[-1], 1.0 - CONFIG.p_lead_quantile) + bicycle.half_length_m
    np.testing.assert_allclose(ego.d_m[:, -1], 0.0, atol=1e-12)
    assert np.all(ego.return_s + CONFIG.lane_change_s <= CONFIG.horizon_s + 1e-9)
    assert np.all(ego.s_m[:, -1] - ego.half_length_m >= front)
    # most bicycle trajectories are behind the ego's rear at the end
    assert (bicycle.s_m[-1][None, :] + bicycle.half_length_m <= (ego.s_m[:, -1] - ego.half_length_m)[:, None]).mean() > 0.99
    rejected = ~every.overtakes
    assert np.all((every.return_s[rejected] + CONFIG.lane_change_s > CONFIG.horizon_s + 1e-9)
                  | (every.s_m[rejected, -1] - every.half_length_m < front))


def test_following_the_bicycle_never_collides(oracle: OvertakingOracle) -> None:
    """Before its lane change the ego keeps to the safe-speed law behind the bicycle's 1% rear."""
    for events in oracle.bicycle_events:
        for c in range(oracle.ego.n):
            k0 = int(oracle.ego.start_s[c] // CONFIG.prediction_dt_s)
            assert not events[c, :k0].any()


# --------------------------------------------------------------------------- bounds and the decision rule


@pytest.mark.parametrize(("k", "n", "z"), [(0, 100, 3.0), (1, 100, 3.0), (40, 4000, 3.0), (500, 1000, 2.0), (7, 7, 1.0)])
def test_wilson_bounds_solve_their_quadratic(k: int, n: int, z: float) -> None:
    lo, hi = (float(x) for x in wilson_bounds(k, n, z))
    p_hat = k / n
    for p in (lo, hi):
        if 0.0 < p < 1.0:
            assert (p_hat - p) ** 2 == pytest.approx(z * z * p * (1.0 - p) / n, rel=1e-9)
    assert 0.0 <= lo <= p_hat <= hi <= 1.0
    assert (lo == 0.0) == (k == 0) and (hi == 1.0) == (k == n)


def _counts(right: np.ndarray, left: np.ndarray, n: int) -> Counts:
    return Counts(np.asarray(right), np.asarray(left), n)


def test_decision_rule_on_made_up_counts() -> None:
    n, z = 4000, 3.0
    zero = np.zeros((3, K), dtype=int)
    many = np.full((3, K), 200)
    # nobody collides: exists; every candidate hits 5% of the right-turners: none at w = 0.5
    assert decide(_counts(zero, zero, n), _counts(zero, zero, n), 0.5, TAU, z).decision == "exists"
    assert decide(_counts(many, zero, n), _counts(many, zero, n), 0.5, TAU, z).decision == "none"
    assert decide(_counts(many, zero, n), _counts(many, zero, n), 0.0, TAU, z).decision == "exists"
    # an estimate of tau_p itself: the bounds straddle it
    edge = np.full((3, K), 40)
    assert decide(_counts(edge, edge, n), _counts(edge, edge, n), 0.5, TAU, z).decision == "undecided"
    # safe on A only is not enough (set B confirms), unsafe on A only neither
    assert decide(_counts(zero, zero, n), _counts(many, many, n), 0.5, TAU, z).decision == "undecided"
    # the best candidate is a safe one, the earliest among equals
    mixed = np.array([many[0], zero[0], zero[0]])
    d = decide(_counts(mixed, mixed, n), _counts(mixed, mixed, n), 0.5, TAU, z, np.array([0.0, 2.0, 1.0]))
    assert (d.decision, d.best, d.safe.tolist()) == ("exists", 2, [False, True, True])
    assert decide(_counts(zero[:0], zero[:0], n), _counts(zero[:0], zero[:0], n), 0.5, TAU, z).decision == "none"


@hyp_settings(derandomize=True, deadline=None, max_examples=200)
@given(seed=st.integers(0, 2**32 - 1), w1=st.floats(0.0, 1.0), w2=st.floats(0.0, 1.0))
def test_decision_does_not_improve_with_the_weight_of_the_more_dangerous_turn(seed: int, w1: float, w2: float) -> None:
    """Law: when the right turn collides at least as often as the left for every candidate and interval
    (on both sets), a larger right-turn weight never gives a better decision."""
    rng = np.random.default_rng(seed)
    n = 500
    lo_w, hi_w = sorted((w1, w2))

    def sample() -> Counts:
        left = rng.binomial(n, rng.choice([0.0, 0.002, 0.01, 0.03], size=(4, 3)))
        right = np.minimum(left + rng.binomial(n, rng.choice([0.0, 0.005, 0.02], size=(4, 3))), n)
        return _counts(right, left, n)

    a, b = sample(), sample()
    low, high = decide(a, b, lo_w, TAU, 3.0), decide(a, b, hi_w, TAU, 3.0)
    assert RANK[high.decision] <= RANK[low.decision]
    p_lo = estimate(a, lo_w, 3.0)
    p_hi = estimate(a, hi_w, 3.0)
    assert all(np.all(x <= y + 1e-15) for x, y in zip(p_lo, p_hi, strict=True))


# --------------------------------------------------------------------------- the oracle on Example 2


def test_a_safe_overtaking_exists_without_a_threat(sub_grid: dict) -> None:
    """No right-turner (weight 0), or a side car already far down the overtaking lane (180-190 m along
    its path, it passes the ego in the first second whichever way it is weighted): overtaking is safe."""
    for v in (sub_grid[5.0][0], *sub_grid[185.0]):
        assert v.decision == "exists", v
        assert v.p_upper <= TAU and max(v.p_upper_interval) == v.p_upper and v.n_safe >= 1
        assert v.start_s in v.safe_starts_s
        assert v.start_s is not None and 0.0 <= v.start_s <= CONFIG.horizon_s - 2 * CONFIG.lane_change_s
        assert v.return_s + CONFIG.lane_change_s <= CONFIG.horizon_s + 1e-9
        assert len(v.p_interval) == K and v.n_samples == SMALL.n_samples
    # with nobody turning into the overtaking lane, an overtaking begun at once is safe
    assert sub_grid[185.0][0].safe_starts_s[0] == 0.0


def test_no_safe_overtaking_when_the_side_car_comes_down_the_overtaking_lane(sub_grid: dict,
                                                                            oracle: OvertakingOracle) -> None:
    """Side car at 100-110 m along its path (already turned, heading south at 10-12 m/s): with
    weight 0.5 it meets every overtaking the ego can still finish in the run."""
    v = sub_grid[105.0][-1]
    assert v.turn_weight == 0.5 and v.decision == "none"
    assert v.p_lower > TAU and v.n_safe == 0
    # independent of the decision rule: on set B every candidate's worst interval is far above tau_p
    b = oracle.counts(105.0, 1)
    p, _, _ = estimate(b, 0.5, 3.0)
    assert p.max(axis=1).min() > 5 * TAU
    # the threat is the right turn: without it an overtaking is safe at the same timing
    assert sub_grid[105.0][0].decision == "exists"


def test_more_turn_weight_gives_no_more_safe_variants(sub_grid: dict) -> None:
    for position, verdicts in sub_grid.items():
        ranks = [RANK[v.decision] for v in verdicts]
        assert ranks == sorted(ranks, reverse=True), (position, [v.decision for v in verdicts])
        assert [v.turn_weight for v in verdicts] == list(WEIGHTS)
    # the grid is informative: both answers occur
    decisions = {v.decision for vs in sub_grid.values() for v in vs}
    assert {"exists", "none"} <= decisions


def test_reproducible_from_the_seed() -> None:
    tiny = OracleSettings(n_samples=300, start_step_s=0.5, return_gaps_m=(-14.0, -8.0))
    a = OvertakingOracle(CONFIG, tiny).verdicts(105.0, (0.0, 0.5))
    b = OvertakingOracle(CONFIG, tiny).verdicts(105.0, (0.0, 0.5))
    c = OvertakingOracle(CONFIG, dataclasses.replace(tiny, seed=tiny.seed + 1)).verdicts(105.0, (0.0, 0.5))
    assert a == b
    assert [v.p_interval for v in a] != [v.p_interval for v in c]

