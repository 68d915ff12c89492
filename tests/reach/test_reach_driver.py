"""reach.driver: the input chain Gamma, priorities and the curve speed restriction."""

from __future__ import annotations

import numpy as np
import pytest

from reach import Arc, DriverModel, InputPartition, Line, Path, ReachConfigError, StatePartition

STRAIGHT = Path.from_pieces((0.0, 0.0), 0.0, [Line(201.0)])
CURVE = Path.from_pieces((0.0, 0.0), 0.0, [Line(100.0), Arc(9.5, np.pi / 2, "right"), Line(90.0)])


def test_base_chain_is_the_notes_formula() -> None:
    g = DriverModel().base_matrix()
    raw = 1.0 / ((np.arange(6)[:, None] - np.arange(6)[None, :]) ** 2 + 0.2)
    np.testing.assert_allclose(g, raw / raw.sum(axis=0))
    np.testing.assert_allclose(g.sum(axis=0), 1.0)


def test_gamma_is_column_stochastic_and_free_on_straight_paths() -> None:
    driver, part, inputs = DriverModel(), StatePartition(), InputPartition()
    gamma = driver.input_matrices(STRAIGHT, part, inputs)
    assert gamma.shape == (401, 6, 6)
    np.testing.assert_allclose(gamma.sum(axis=1), 1.0, atol=1e-12)
    free, _ = driver.free_and_restricted(inputs)
    np.testing.assert_allclose(gamma[:-1], np.broadcast_to(free, (400, 6, 6)))
    np.testing.assert_array_equal(gamma[-1], np.eye(6))
    # priorities: a column of Gamma_free is proportional to p_free * Gamma^0
    col = np.asarray(driver.p_free) * driver.base_matrix()[:, 2]
    np.testing.assert_allclose(free[:, 2], col / col.sum())


def test_speed_limit_before_a_curve() -> None:
    driver = DriverModel()
    s = np.array([0.0, 90.0, 100.0 + 9.5 * np.pi / 4, 190.0])
    v_lim = driver.speed_limits_mps(CURVE, s)
    # inside the curve: v_lim = sqrt(a_lat * 9.5)
    np.testing.assert_allclose(v_lim[:, 2], np.sqrt(np.array([7.0, 5.0, 3.0, 1.0]) * 9.5), rtol=2e-3)
    # before it the driver anticipates with 2 m/s^2: v^2 = a_lat * 9.5 + 2 * 2 * gap; the full
    # curvature starts at the first vertex inside the arc (s = 100.25, vertex spacing 0.25 m)
    gap = 100.25 - 90.0
    np.testing.assert_allclose(v_lim[:, 1], np.sqrt(np.array([7.0, 5.0, 3.0, 1.0]) * 9.5 + 4.0 * gap), rtol=1e-4)
    assert np.all(np.isinf(v_lim[:, 3]))  # after the curve
    p_r = driver.p_restricted(CURVE, np.full(3, 100.0 + 9.5 * np.pi / 4), np.array([3.0, 6.0, 9.0]))
    # sqrt(9.5) = 3.08 < sqrt(28.5) = 5.34 < sqrt(47.5) = 6.89 < sqrt(66.5) = 8.15
    np.testing.assert_allclose(p_r, [0.0, 0.8 + 0.1, 1.0])


def test_restricted_cells_only_brake() -> None:
    driver, part, inputs = DriverModel(), StatePartition(), InputPartition()
    gamma = driver.input_matrices(CURVE, part, inputs)
    in_curve_fast = part.index(20, 9)  # s in [100, 105], v in [18, 20]: over every limit
    np.testing.assert_allclose(gamma[in_curve_fast][inputs.centres > 0.0], 0.0)
    np.testing.assert_allclose(gamma.sum(axis=1), 1.0, atol=1e-12)


def test_bad_driver_parameters_are_rejected() -> None:
    with pytest.raises(ReachConfigError, match=r"p_free = .*sum = 1.1"):
        DriverModel(p_free=(0.1, 0.1, 0.1, 0.4, 0.4, 0.0))
    with pytest.raises(ReachConfigError, match=r"p_lat_accel = .*4 probabilities, found 3"):
        DriverModel(p_lat_accel=(0.5, 0.25, 0.25))
    with pytest.raises(ReachConfigError, match=r"p_lat_accel = .*sum = 0.9"):
        DriverModel(p_lat_accel=(0.05, 0.05, 0.1, 0.7))
    with pytest.raises(ReachConfigError, match=r"gamma_offset = 0"):
        DriverModel(gamma_offset=0.0)
    with pytest.raises(ReachConfigError, match=r"p_free = .*positive priority on some braking input"):
        DriverModel(p_free=(0.0, 0.0, 0.0, 0.5, 0.5, 0.0)).free_and_restricted(InputPartition())
    with pytest.raises(ReachConfigError, match=r"p_free = .*4 priorities"):
        DriverModel().free_and_restricted(InputPartition(n_u=4))
