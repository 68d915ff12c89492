"""FCU: FCL collision queries against an exact separating-axis test, witnesses, errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, strategies as st

from rapq_verify.errors import ConfigError
from rapq_verify.fcu import FeasibilityChecker, Footprints, RiskSet, overlaps_exact

from .models import PROPERTY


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
    fp = Footprints(t_s=t, x_m=10 * t, y_m=np.zeros_like(t), yaw_rad=np.zeros_like(t), length_m=3.5, width_m=2.0)
    risk = _risk([[4, 6, -1, 1], [14, 16, -1, 1], [24, 26, -1, 1]], p=np.array([0.05, 0.6, 0.9]),
                 t=[[0.0, 1.0], [1.2, 2.0], [2.0, 3.0]])
    res = FeasibilityChecker(p_threshold=0.1).check(fp, risk)
    assert not res.feasible and res.p_violation == pytest.approx(0.9)
    w = res.witness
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
    fp = Footprints(t, 10 * t, 0 * t, 0 * t, 3.5, 2.0)
    a = checker.check(fp, _risk([[4, 6, -1, 1]]))
    pooled = {k: list(v) for k, v in checker._box_pool.items()}
    b = checker.check(fp, _risk([[40, 60, -1, 1]]))
    c = checker.check(fp, _risk([[4, 6, -1, 1]]))
    assert not a.feasible and b.feasible and not c.feasible
    assert all(checker._box_pool[k][0][1] is v[0][1] for k, v in pooled.items())
    assert checker.check(Footprints([], [], [], [], 1.0, 1.0), RiskSet.empty()).feasible


@pytest.mark.parametrize("make, match", [
    (lambda: _risk([[4, 3, -1, 1]]), r"risk_set\.x_min_m\[0\] = 4\.0: expected a value below x_max_m\[0\] = 3\.0"),
    (lambda: _risk([[4, 6, -1, 1]], t=[[2.0, 1.0]]), r"risk_set\.t_start_s\[0\] = 2\.0"),
    (lambda: _risk([[4, 6, -1, 1]], p=np.array([1.5])), r"risk_set\.p_collision\[0\] = 1\.5"),
    (lambda: _risk([[4, 6, np.nan, 1]]), r"risk_set\.y_min_m = 'non-finite entries'"),
    (lambda: Footprints([0.0], [0.0], [0.0], [0.0], 0.0, 1.0), r"footprints\.length_m = 0\.0: expected positive"),
    (lambda: Footprints([0.0, 1.0], [0.0], [0.0], [0.0], 1.0, 1.0), r"footprints\.x_m = \(1,\): expected 2 values"),
    (lambda: FeasibilityChecker(p_threshold=2.0), r"p_threshold = 2\.0"),
])
def test_bad_input(make, match) -> None:
    with pytest.raises(ConfigError, match=match):
        make()
