"""RAU: categorisation at and around the thresholds, occupancy against Monte Carlo, R_h."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, strategies as st

from rapq_verify.errors import ConfigError
from rapq_verify.mdp import GridSpec
from rapq_verify.rau import (PredictedVehicle, RiskThresholds, categorise, combine, cv_occupancy, cv_occupancy_strips,
                             risk_set)
from rapq_verify.safety import SafetyState as Z

from .models import PROPERTY
from .oracles import dense_occupancy


def test_categorisation_at_and_around_the_thresholds() -> None:
    th = RiskThresholds(tau_p=0.1, p_negligible=1e-3)
    eps = 1e-12
    p = np.array([0.0, 1e-3, 1e-3 + eps, 0.1 - eps, 0.1, 0.5, 0.9 - eps, 0.9, 1.0])
    want = [Z.SA, Z.SA, Z.LR, Z.LR, Z.HR, Z.HR, Z.HR, Z.UN, Z.UN]
    assert categorise(p, th).tolist() == [z.code for z in want]


@pytest.mark.parametrize("make, match", [
    (lambda: RiskThresholds(tau_p=0.5), r"thresholds\.tau_p = 0\.5"),
    (lambda: RiskThresholds(tau_p=0.0), r"thresholds\.tau_p = 0\.0"),
    (lambda: RiskThresholds(tau_p=0.1, p_negligible=0.2), r"thresholds\.p_negligible = 0\.2"),
    (lambda: categorise(np.array([0.2, 1.2])), r"p_occupancy = 1\.2"),
    (lambda: categorise(np.array([np.nan])), r"p_occupancy = nan"),
    (lambda: PredictedVehicle(0.0, 0.0, 1.0, sigma_x_m=0.0), r"vehicle\.sigma_x_m = 0\.0"),
    (lambda: PredictedVehicle(0.0, float("inf"), 1.0), r"vehicle\.y_m = inf"),
])
def test_bad_input(make, match) -> None:
    with pytest.raises(ConfigError, match=match):
        make()


def test_cv_occupancy_agrees_with_monte_carlo() -> None:
    grid = GridSpec(rows=6, cols=10, cell_width_m=2.0, cell_length_m=3.5, y_min_m=-6.0, x_min_m=0.0)
    v = PredictedVehicle(x_m=12.0, y_m=0.7, speed_mps=3.0, length_m=4.5, width_m=1.8, sigma_x_m=0.8, sigma_y_m=0.6,
                         sigma_speed_mps=0.5)
    times = np.array([0.0, 1.0, 2.5])
    dt = 0.2
    p = cv_occupancy(grid, times, dt, (v,))
    rng = np.random.default_rng(0)
    n = 200_000
    x_lo = grid.x_min_m + np.arange(grid.cols) * grid.cell_length_m
    y_lo = grid.y_min_m + np.arange(grid.rows) * grid.cell_width_m
    for k, t in enumerate(times):
        cx = rng.normal(v.x_m + v.speed_mps * t, v.sigma_x_m + v.sigma_speed_mps * t, n)
        cy = rng.normal(v.y_m, v.sigma_y_m, n)
        sweep = abs(v.speed_mps) * dt / 2
        in_x = (cx[:, None] + v.length_m / 2 + sweep > x_lo) & (cx[:, None] - v.length_m / 2 - sweep < x_lo + 3.5)
        in_y = (cy[:, None] + v.width_m / 2 > y_lo) & (cy[:, None] - v.width_m / 2 < y_lo + 2.0)
        mc = (in_y[:, :, None] & in_x[:, None, :]).mean(axis=0)
        assert np.abs(mc - p[k]).max() < 5e-3


def test_several_vehicles_combine_as_independent_events() -> None:
    grid = GridSpec(rows=3, cols=4, y_min_m=-3.0, x_min_m=0.0)
    a = PredictedVehicle(5.0, 0.0, 0.0, sigma_x_m=2.0)
    b = PredictedVehicle(7.0, 0.5, 0.0, sigma_x_m=2.0)
    t = np.array([0.0])
    both = cv_occupancy(grid, t, 0.2, (a, b))
    assert np.allclose(both, combine(cv_occupancy(grid, t, 0.2, (a,)), cv_occupancy(grid, t, 0.2, (b,))))
    assert np.all((both >= 0) & (both <= 1))


def test_risk_set_holds_every_high_risk_interval_cell() -> None:
    grid = GridSpec(rows=4, cols=5, y_min_m=-4.0, x_min_m=0.0)
    times = np.array([0.0, 0.5])
    p = cv_occupancy(grid, times, 0.5, (PredictedVehicle(8.0, 0.0, 2.0),))
    rs = risk_set(grid, 10.0 + times, 0.5, p)
    k, r, c = np.nonzero(p >= 0.1)
    assert len(rs) == k.size > 0
    assert np.allclose(rs.t_start_s, 10.0 + times[k] - 0.25) and np.allclose(rs.x_min_m, c * 3.5)
    assert np.allclose(rs.p_collision, p[k, r, c]) and np.array_equal(rs.cells, np.column_stack([r, c]))


@PROPERTY
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 6), strips=st.sampled_from([1, 2, 4, 7]))
def test_occupancy_updates_only_where_a_factor_differs_from_one_bit_for_bit(seed: int, n: int, strips: int) -> None:
    # each vehicle updates only its block of rows and columns; outside it every factor is exactly 1.0
    rng = np.random.default_rng(seed)
    grid = GridSpec(rows=11, cols=39, cell_width_m=2.0, cell_length_m=3.5, y_min_m=-11.0, x_min_m=-1.75)
    vehicles = tuple(PredictedVehicle(x_m=rng.uniform(-60, 300), y_m=rng.uniform(-30, 30), speed_mps=rng.normal(0, 6),
                                      length_m=rng.uniform(2, 8), width_m=rng.uniform(1, 4),
                                      sigma_x_m=rng.choice([0.01, 0.25, 3.0]), sigma_y_m=rng.choice([0.01, 0.25, 3.0]),
                                      sigma_speed_mps=rng.choice([0.0, 0.3, 2.0])) for _ in range(n))
    dt = rng.uniform(0.1, 0.5)
    times = dt * np.arange(39)
    p, p_strips = cv_occupancy_strips(grid, times, dt, vehicles, strips)
    want, want_strips = dense_occupancy(grid, times, dt, vehicles, strips)
    assert np.array_equal(p, want)
    if p_strips is None or want_strips is None:
        assert p_strips is None and want_strips is None
    else:
        assert np.array_equal(p_strips, want_strips)
