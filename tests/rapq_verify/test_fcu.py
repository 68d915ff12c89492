"""FCU: FCL collision queries against an exact separating-axis test, witnesses, errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, strategies as st

from rapq_verify.errors import ConfigError
from rapq_verify.fcu import (FeasibilityChecker, Footprints, RiskSet, _candidate_pairs, _candidates, _classify,
                              _RiskIndex, overlaps_exact)

from .models import PROPERTY
from .oracles import fresh_fcl_pairs


def _risk(boxes, p=None, t=None):
    boxes = np.asarray(boxes, dtype=float).reshape(-1, 4)
    n = boxes.shape[0]
    t = np.array([[0.0, 10.0]] * n) if t is None else np.asarray(t, dtype=float)
    return RiskSet(t_start_s=t[:, 0], t_end_s=t[:, 1], x_min_m=boxes[:, 0], x_max_m=boxes[:, 1],
                   y_min_m=boxes[:, 2], y_max_m=boxes[:, 3],
                   p_collision=np.full(n, 0.5) if p is None else p, cells=np.arange(2 * n).reshape(n, 2))


def _grown(fp: Footprints, risk: RiskSet, eps: float):
    f = Footprints(fp.t_s, fp.x_m, fp.y_m, fp.yaw_rad, fp.length_m + 2 * eps, fp.width_m + 2 * eps)
    return overlaps_exact(f, risk)


@PROPERTY
@given(data=st.data(), n_f=st.integers(1, 6), n_b=st.integers(1, 6))
def test_fcl_agrees_with_the_separating_axis_test(data, n_f, n_b) -> None:
    coords = st.floats(-20, 20)
    xs = np.array(data.draw(st.lists(coords, min_size=n_f, max_size=n_f)))
    ys = np.array(data.draw(st.lists(coords, min_size=n_f, max_size=n_f)))
    yaw = np.array(data.draw(st.lists(st.floats(-np.pi, np.pi), min_size=n_f, max_size=n_f)))
    size = st.floats(0.2, 8.0)
    fp = Footprints(t_s=np.array(data.draw(st.lists(st.floats(0, 5), min_size=n_f, max_size=n_f))), x_m=xs, y_m=ys,
                    yaw_rad=yaw, length_m=np.array(data.draw(st.lists(size, min_size=n_f, max_size=n_f))),
                    width_m=np.array(data.draw(st.lists(size, min_size=n_f, max_size=n_f))))
    lo = np.array(data.draw(st.lists(st.tuples(coords, coords), min_size=n_b, max_size=n_b)))
    ext = np.array(data.draw(st.lists(st.tuples(size, size), min_size=n_b, max_size=n_b)))
    t0 = np.array(data.draw(st.lists(st.floats(0, 5), min_size=n_b, max_size=n_b)))
    dt = np.array(data.draw(st.lists(st.floats(0.05, 3), min_size=n_b, max_size=n_b)))
    risk = RiskSet(t_start_s=t0, t_end_s=t0 + dt, x_min_m=lo[:, 0], x_max_m=lo[:, 0] + ext[:, 0],
                   y_min_m=lo[:, 1], y_max_m=lo[:, 1] + ext[:, 1], p_collision=np.full(n_b, 0.3),
                   cells=np.zeros((n_b, 2), dtype=int))
    exact = overlaps_exact(fp, risk)
    # skip configurations within 1e-6 m of touching, where either answer is right
    assume(np.array_equal(_grown(fp, risk, 1e-6), _grown(fp, risk, -1e-6)))
    t_margin = np.abs(fp.t_s[:, None] - np.concatenate([risk.t_start_s, risk.t_end_s])[None, :]).min()
    assume(t_margin > 1e-6)
    got = np.zeros_like(exact)
    result = FeasibilityChecker(p_threshold=0.2).check(fp, risk)
    got[result.pairs[:, 0], result.pairs[:, 1]] = True
    assert np.array_equal(got, exact)
    assert result.feasible == (not exact.any())


def test_witness_is_the_earliest_violation_above_the_threshold() -> None:
    # a straight drive at 10 m/s; three cells on its way, valid at different times
    t = np.linspace(0, 3, 31)
    fp = Footprints(t_s=t, x_m=10 * t, y_m=np.zeros_like(t), yaw_rad=np.zeros_like(t), length_m=3.5, width_m=2.0)  # type: ignore[arg-type]  # Footprints converts one size (or lists) to the arrays its fields are typed as
    risk = _risk([[4, 6, -1, 1], [14, 16, -1, 1], [24, 26, -1, 1]], p=np.array([0.05, 0.6, 0.9]),
                 t=[[0.0, 1.0], [1.2, 2.0], [2.0, 3.0]])
    res = FeasibilityChecker(p_threshold=0.1).check(fp, risk)
    assert not res.feasible and res.p_violation == pytest.approx(0.9)
    w = res.witness
    assert w is not None
    # box 0 is met first (t ~ 0.3-0.9 s) but below threshold; box 1 needs t in [1.2, 2.0] and x in [14 - 1.75, 16 + 1.75]
    assert w.box_index == 1 and w.cell == (2, 3) and w.p_collision == pytest.approx(0.6)
    assert w.time_s == pytest.approx(1.3) and w.ego_xy_m == pytest.approx((13.0, 0.0))
    assert res.n_overlaps == overlaps_exact(fp, risk).sum()
    # a cell valid only before the ego arrives is no obstacle
    late = FeasibilityChecker(p_threshold=0.1).check(fp, _risk([[24, 26, -1, 1]], t=[[0.0, 1.0]]))
    assert late.feasible and late.n_overlaps == 0 and late.witness is None


def test_checker_reuses_objects_between_checks() -> None:
    checker = FeasibilityChecker()
    t = np.linspace(0, 1, 5)
    fp = Footprints(t, 10 * t, 0 * t, 0 * t, 3.5, 2.0)  # type: ignore[arg-type]  # Footprints converts one size (or lists) to the arrays its fields are typed as
    near = _risk([[4, 6, -1, 1], [6.75 + 1e-4, 6.9, -1, 1]])       # the second box is 0.1 mm from footprint 2: FCL
    a = checker.check(fp, near)
    kept = dict(checker._index(near).objects)
    feet = {k: list(v) for k, v in checker._foot_pool.items()}
    b = checker.check(fp, _risk([[40, 60, -1, 1]]))
    c = checker.check(fp, near)
    assert not a.feasible and b.feasible and not c.feasible and np.array_equal(a.pairs, c.pairs)
    assert kept and all(checker._index(near).objects[i] is o for i, o in kept.items())    # the same R_h: its objects
    assert feet and all(checker._foot_pool[k][0] is v[0] for k, v in feet.items())       # footprints moved, not made
    assert checker.check(Footprints([], [], [], [], 1.0, 1.0), RiskSet.empty()).feasible  # type: ignore[arg-type]  # Footprints converts one size (or lists) to the arrays its fields are typed as


@PROPERTY
@given(seed=st.integers(0, 2**32 - 1), n_f=st.integers(1, 60), n_b=st.integers(1, 120),
       gap=st.sampled_from([0.0, 1e-7, 1e-5, 5e-4, 1e-3, 2e-3]))
def test_the_pre_filter_never_decides_against_the_exact_test(seed, n_f, n_b, gap) -> None:
    # pairs the numpy pre-filter decides without FCL: "apart" ones do not overlap by the exact
    # separating-axis test, "in contact" ones do, and FCL (fresh objects, no pre-filter) agrees on
    # both; boxes are placed at ``gap`` from a footprint's extent, where the answer is closest
    rng = np.random.default_rng(seed)
    fp, risk = _drive(rng, n_f, n_b)
    k = rng.integers(0, n_f, n_b)
    yaw = fp.yaw_rad[k]
    reach = fp.length_m[k] / 2 * np.abs(np.cos(yaw)) + fp.width_m[k] / 2 * np.abs(np.sin(yaw))
    side = rng.choice([-1.0, 1.0], n_b) * (gap + rng.choice([-1.0, 1.0], n_b) * gap)
    x0 = fp.x_m[k] + np.where(side >= 0, reach + side, -reach + side - 3.5)
    risk = RiskSet(t_start_s=fp.t_s[k] - rng.choice([0.0, 1e-7, 0.1], n_b), t_end_s=fp.t_s[k] + 0.1,
                   x_min_m=x0, x_max_m=x0 + 3.5, y_min_m=fp.y_m[k] - 1.0, y_max_m=fp.y_m[k] + 1.0,
                   p_collision=risk.p_collision, cells=risk.cells)
    f, b = _candidate_pairs(fp, risk)
    near, sure = _classify(fp, _RiskIndex(risk), f, b)
    exact = overlaps_exact(fp, risk)[f, b]
    assert not np.any(sure & ~exact) and not np.any(exact & ~near)
    oracle = fresh_fcl_pairs(fp, risk)
    fcl_says = np.array([(int(i), int(j)) in oracle for i, j in zip(f, b, strict=True)], dtype=bool)
    assert not np.any(sure & ~fcl_says) and not np.any(fcl_says & ~near)
    got = FeasibilityChecker(p_threshold=0.3).check(fp, risk)
    assert {(int(i), int(j)) for i, j in got.pairs} == oracle


def test_the_pre_filter_leaves_fcl_only_the_pairs_near_touching() -> None:
    # on Example 1's first plan most overlapping pairs are decided in numpy; a stub that sends every
    # near pair to FCL gives the same pairs (the pre-filter changes no verdict) with more FCL queries
    rng = np.random.default_rng(3)
    fp, risk = _drive(rng, 157, 1000)
    checker, plain = FeasibilityChecker(0.3), FeasibilityChecker(0.3)
    res = checker.check(fp, risk)
    import rapq_verify.fcu as fcu_module
    original = fcu_module._classify
    try:
        fcu_module._classify = lambda *a: (original(*a)[0], np.zeros_like(original(*a)[1]))
        slow = plain.check(fp, risk)
    finally:
        fcu_module._classify = original
    assert np.array_equal(res.pairs, slow.pairs) and res.n_overlaps > 0
    assert checker.n_narrow < plain.n_narrow


def _drive(rng: np.random.Generator, n_f: int, n_b: int) -> tuple[Footprints, RiskSet]:
    """A weaving drive sampled in time order past random cell boxes valid over random intervals."""
    t = np.sort(rng.uniform(0.0, 8.0, n_f)) if rng.random() < 0.5 else np.linspace(0.0, 7.8, n_f)
    fp = Footprints(t_s=t, x_m=16.75 * t, y_m=rng.normal(0.0, 1.5, n_f), yaw_rad=rng.normal(0.0, 0.3, n_f),
                    length_m=rng.uniform(2.0, 6.0, n_f), width_m=rng.uniform(1.0, 4.0, n_f))
    col, row = rng.integers(0, 39, n_b), rng.integers(-5, 6, n_b)
    t0 = rng.choice([rng.uniform(0, 8, n_b), 0.209 * rng.integers(0, 39, n_b) - 0.1045])
    risk = RiskSet(t_start_s=t0, t_end_s=t0 + rng.choice([0.209, 0.0, 1.0]), x_min_m=3.5 * col,
                   x_max_m=3.5 * col + 3.5, y_min_m=row - 0.5 + rng.choice([0.0, 0.25], n_b), y_max_m=row + 0.5,
                   p_collision=rng.uniform(0.0, 1.0, n_b), cells=np.column_stack([row, col]))
    return fp, risk


@pytest.mark.parametrize("seed", range(40))
def test_pre_filtered_pooled_check_equals_fresh_objects_without_pre_filter(seed: int) -> None:
    # the checker hands FCL only the pre-filtered footprints and boxes, as pooled objects whose
    # transforms it updates; the pairs must be those of fresh objects for all of them
    rng = np.random.default_rng(seed)
    checker = FeasibilityChecker(p_threshold=0.3)
    for _ in range(3):                      # the pools are reused from the second check on
        fp, risk = _drive(rng, int(rng.integers(1, 160)), int(rng.integers(1, 400)))
        result = checker.check(fp, risk)
        oracle = fresh_fcl_pairs(fp, risk)
        assert {(int(f), int(b)) for f, b in result.pairs} == oracle
        assert result.n_overlaps == len(oracle)
        order = [(fp.t_s[f], f, b) for f, b in result.pairs]
        assert order == sorted(order)
        above = [(f, b) for f, b in result.pairs if risk.p_collision[b] > 0.3]
        assert result.feasible == (not above)
        if above:
            assert result.witness is not None
            assert (result.witness.footprint_index, result.witness.box_index) == tuple(int(v) for v in above[0])


@pytest.mark.parametrize("gap_m", [-1e-4, -1e-6, 0.0, 1e-9, 1e-7, 1e-6, 1e-5, 1e-4, 5e-4, 0.9e-3, 1.1e-3, 2e-3, 0.1])
@pytest.mark.parametrize("yaw", [0.0, 1e-3, 0.1, 0.5, np.pi / 4, 1.3])
def test_pairs_near_touching_are_left_to_fcl(gap_m: float, yaw: float) -> None:
    # the separating-axis pre-filter keeps a millimetre's margin: at any gap, the checker
    # reports what fresh FCL objects for every footprint and box report
    t = np.linspace(0.0, 1.0, 11)
    fp = Footprints(t_s=t, x_m=10.0 * t, y_m=0.3 * t, yaw_rad=np.full(11, yaw), length_m=4.5, width_m=1.8)  # type: ignore[arg-type]  # Footprints converts one size (or lists) to the arrays its fields are typed as
    c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
    reach_x, reach_y = 2.25 * c + 0.9 * s, 2.25 * s + 0.9 * c
    k = 5                                    # boxes just ahead of, beside and behind footprint k
    x, y = fp.x_m[k], fp.y_m[k]
    boxes = [[x + reach_x + gap_m, x + reach_x + gap_m + 3.5, y - 1.0, y + 1.0],
             [x - 1.0, x + 1.0, y + reach_y + gap_m, y + reach_y + gap_m + 2.0],
             [x - reach_x - gap_m - 3.5, x - reach_x - gap_m, y - 1.0, y + 1.0]]
    risk = _risk(boxes, t=[[0.45, 0.55]] * 3)
    result = FeasibilityChecker().check(fp, risk)
    assert {(int(f), int(b)) for f, b in result.pairs} == fresh_fcl_pairs(fp, risk)
    if gap_m > 1e-6:
        assert result.n_overlaps == 0
    if gap_m < -1e-6:
        assert result.n_overlaps >= 1 + 2 * (yaw == 0.0)     # a rotated body may pass the side box's corner


@PROPERTY
@given(seed=st.integers(0, 2**32 - 1), n_f=st.integers(1, 200), n_b=st.integers(1, 300), shuffled=st.booleans())
def test_candidate_pairs_are_the_true_entries_of_the_dense_mask(seed, n_f, n_b, shuffled) -> None:
    rng = np.random.default_rng(seed)
    fp, risk = _drive(rng, n_f, n_b)
    if shuffled:    # not in time order: the dense fallback
        order = rng.permutation(n_f)
        fp = Footprints(fp.t_s[order], fp.x_m[order], fp.y_m[order], fp.yaw_rad[order], fp.length_m[order],
                        fp.width_m[order])
    f, b = _candidate_pairs(fp, risk)
    mask = np.zeros((n_f, n_b), dtype=bool)
    mask[f, b] = True
    assert f.size == mask.sum() and np.array_equal(mask, _candidates(fp, risk))


@pytest.mark.parametrize("make, match", [
    (lambda: _risk([[4, 3, -1, 1]]), r"risk_set\.x_min_m\[0\] = 4\.0: expected a value below x_max_m\[0\] = 3\.0"),
    (lambda: _risk([[4, 6, -1, 1]], t=[[2.0, 1.0]]), r"risk_set\.t_start_s\[0\] = 2\.0"),
    (lambda: _risk([[4, 6, -1, 1]], p=np.array([1.5])), r"risk_set\.p_collision\[0\] = 1\.5"),
    (lambda: _risk([[4, 6, np.nan, 1]]), r"risk_set\.y_min_m = 'non-finite entries'"),
    (lambda: Footprints([0.0], [0.0], [0.0], [0.0], 0.0, 1.0),  # type: ignore[arg-type]  # Footprints converts one size (or lists) to the arrays its fields are typed as
     r"footprints\.length_m = 0\.0: expected positive"),
    (lambda: Footprints([0.0, 1.0], [0.0], [0.0], [0.0], 1.0, 1.0),  # type: ignore[arg-type]  # Footprints converts one size (or lists) to the arrays its fields are typed as
     r"footprints\.x_m = \(1,\): expected 2 values"),
    (lambda: FeasibilityChecker(p_threshold=2.0), r"p_threshold = 2\.0"),
])
def test_bad_input(make, match) -> None:
    with pytest.raises(ConfigError, match=match):
        make()
