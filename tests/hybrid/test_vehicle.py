"""Vehicle models: eq. (46) in the paper's literal form, longitudinal models, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hybrid.errors import HybridConfigError
from hybrid.vehicle import (
    TABLE_II_INITIAL_STATE,
    ConstantSpeedLongitudinal,
    Example2Longitudinal,
    SingleTrackParams,
    VehicleState,
    single_track_matrices,
)


def test_matrices_equal_the_papers_literal_eq46_at_v0() -> None:
    m, inertia, k, v = 1300.0, 1.0e4, 91090.0, 16.75
    A, B = single_track_matrices(SingleTrackParams(), v)
    paper_A = np.array([
        [0, v, v, 0],
        [0, 0, 0, 1],
        [0, 0, -2 * k / (m * v), -(m * v + (-0.2692 * k) / v) / (m * v)],
        [0, 0, 0.2692 * k / inertia, -(1.6154**2 * k + 1.8846**2 * k) / (inertia * v)],
    ])
    paper_B = np.array([[0], [0], [k / (m * v)], [1.6154 * k / inertia]])
    np.testing.assert_allclose(A, paper_A, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(B, paper_B, rtol=1e-12)


def test_table_ii_initial_state() -> None:
    s = TABLE_II_INITIAL_STATE
    assert (s.sideslip_rad, s.yaw_rate_radps, s.speed_mps) == (-0.2, 0.7, 16.75)
    np.testing.assert_array_equal(s.lateral, [1.0, 0.0, -0.2, 0.7])


@pytest.mark.parametrize("name", ["mass_kg", "inertia_kgm2", "cornering_stiffness_npr", "front_axle_m"])
@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_non_positive_parameters_are_rejected(name: str, bad: float) -> None:
    with pytest.raises(HybridConfigError, match=name):
        SingleTrackParams(**{name: bad})


@pytest.mark.parametrize("speed", [0.0, -16.75, 1.0, 41.0])
def test_speed_outside_the_model_range_is_rejected(speed: float) -> None:
    with pytest.raises(HybridConfigError, match="speed_mps"):
        single_track_matrices(SingleTrackParams(), speed)


def test_speed_range_must_be_ordered() -> None:
    with pytest.raises(HybridConfigError, match="max_speed_mps"):
        SingleTrackParams(min_speed_mps=10.0, max_speed_mps=5.0)


def test_vehicle_state_rejects_non_positive_speed() -> None:
    with pytest.raises(HybridConfigError, match="speed_mps"):
        VehicleState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_constant_speed_longitudinal() -> None:
    model = ConstantSpeedLongitudinal(x0_m=2.0, speed_mps=16.75)
    np.testing.assert_allclose(model.position_m([0.0, 1.0, 12.0]), [2.0, 18.75, 203.0])
    with pytest.raises(HybridConfigError, match="speed_mps"):
        ConstantSpeedLongitudinal(0.0, 0.0)


def test_example2_acceleration_cases() -> None:
    model = Example2Longitudinal()
    np.testing.assert_allclose(model.accel_mps2([10.0, 10.0, 0.0, 0.0], [1.0, -0.5, -1.0, 0.4]), [3.75, -2.5, 0.0, 2.0])


@pytest.mark.parametrize(("u", "v0"), [(0.8, 7.0), (0.3, 0.0), (1.0, 19.5)])
def test_example2_closed_form_drive_matches_numerical_integration(u: float, v0: float) -> None:
    model = Example2Longitudinal()
    run = model.simulate(3.0, v0, np.full(8, u), 0.45)
    sol = solve_ivp(lambda _, z: [z[1], float(model.accel_mps2(z[1], u))], (0.0, 8 * 0.45), [3.0, v0],
                    t_eval=run.time_s, rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(run.s_m, sol.y[0], rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(run.speed_mps, sol.y[1], rtol=1e-8, atol=1e-9)
    assert np.all(run.speed_mps <= 20.0)


def test_example2_braking_stops_at_standstill() -> None:
    run = Example2Longitudinal().simulate(3.0, 7.0, np.full(8, -0.6), 0.45)
    np.testing.assert_allclose(run.speed_mps, np.maximum(7.0 - 3.0 * run.time_s, 0.0), atol=1e-12)
    np.testing.assert_allclose(run.s_m[-1], 3.0 + 7.0 * (7.0 / 3.0) / 2.0, rtol=1e-12)


def test_example2_friction_circle_saturates_the_input_in_a_curve() -> None:
    model = Example2Longitudinal()
    run = model.simulate(0.0, 10.0, np.full(5, 1.0), 0.1, radius_m=lambda s: 25.0)
    a_n = run.normal_accel_mps2
    assert np.all(a_n >= 4.0)
    assert np.all(np.hypot(a_n, run.tangential_accel_mps2) <= 5.0 + 1e-9)
    assert np.all(run.input_applied < 1.0)
    assert run.within_friction_circle.all()
    # a too-tight curve leaves no tangential budget at all and is flagged
    tight = model.simulate(0.0, 15.0, np.full(3, -1.0), 0.1, radius_m=lambda s: 30.0)
    assert not tight.within_friction_circle.any()
    assert np.all(tight.input_applied == 0.0)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"dt_s": 0.0}, "dt_s"),
        ({"v0_mps": -1.0}, "v0_mps"),
        ({"v0_mps": 25.0}, "v0_mps"),
        ({"inputs": np.array([1.5])}, "inputs"),
    ],
)
def test_example2_bad_input(kwargs: dict, field: str) -> None:
    call = {"s0_m": 0.0, "v0_mps": 5.0, "inputs": np.zeros(3), "dt_s": 0.45} | kwargs
    with pytest.raises(HybridConfigError, match=field):
        Example2Longitudinal().simulate(**call)


def test_example2_parameters_must_be_positive() -> None:
    with pytest.raises(HybridConfigError, match="accel_bound_mps2"):
        Example2Longitudinal(accel_bound_mps2=0.0)
