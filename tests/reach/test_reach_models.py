"""reach.models: exact solution of the Althoff model, monotonicity, the Example 2 ego's friction circle."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings as hsettings, strategies as st

from reach import AlthoffLongitudinalModel, Arc, Body, Example2EgoModel, Line, Path, ReachConfigError

PROPS = hsettings(derandomize=True, deadline=None, max_examples=30)
MODELS = {"car": AlthoffLongitudinalModel.car(), "bicycle": AlthoffLongitudinalModel.bicycle()}


def euler(model: AlthoffLongitudinalModel, v0: np.ndarray, u: np.ndarray, t_end: float, h: float = 1e-4):
    s, v = np.zeros_like(v0), v0.copy()
    for _ in range(round(t_end / h)):
        a = model.accel_mps2(v, u)
        s = s + h * v + 0.5 * h * h * a
        v = np.clip(v + h * a, 0.0, model.v_max_mps)
    return s, v


def test_notes_parameters() -> None:
    car, bike = MODELS["car"], MODELS["bicycle"]
    assert (car.accel_max_mps2, car.v_switch_mps, car.v_max_mps) == (7.0, 7.32, 20.0)
    assert (bike.accel_max_mps2, bike.v_switch_mps) == (2.5, 2.5)
    assert car.accel_mps2(5.0, 1.0) == pytest.approx(7.0)
    assert car.accel_mps2(14.64, 1.0) == pytest.approx(3.5)  # 7 * 7.32 / 14.64
    assert car.accel_mps2(20.0, 1.0) == 0.0 and car.accel_mps2(0.0, -1.0) == 0.0


@pytest.mark.parametrize("name", sorted(MODELS))
def test_exact_solution_matches_fine_integration(name: str) -> None:
    model = MODELS[name]
    v0 = np.array([0.0, 1.0, 2.4, 3.0, 7.0, 10.0, 19.5, 20.0, 5.0, 12.0])
    u = np.array([1.0, 0.5, 0.9, 0.2, 0.3, -0.5, 1.0, -1.0, 0.0, -0.1])
    s_ref, v_ref = euler(model, v0, u, 1.5)
    (s,), (v,) = model.trajectory(0.0, v0, u, [1.5])
    np.testing.assert_allclose(s, s_ref, atol=2e-3)
    np.testing.assert_allclose(v, v_ref, atol=2e-3)


@PROPS
@given(st.floats(0.0, 20.0), st.floats(0.0, 3.0), st.floats(-1.0, 1.0), st.floats(0.0, 3.0), st.floats(0.0, 2.0))
def test_solution_is_monotone_and_stays_in_range(v0: float, dv: float, u: float, du: float, t: float) -> None:
    for model in MODELS.values():
        (s_a,), (v_a,) = model.trajectory(0.0, v0, u, [t])
        (s_b,), (v_b,) = model.trajectory(0.0, min(v0 + dv, 20.0), min(u + du, 1.0), [t])
        assert s_b >= s_a - 1e-9 and v_b >= v_a - 1e-9
        assert 0.0 <= v_a <= model.v_max_mps + 1e-12
        (s_0,), (v_0,) = model.trajectory(0.0, v0, u, [0.0])
        assert (s_0, v_0) == (0.0, pytest.approx(v0))


def test_trajectory_is_a_semigroup() -> None:
    model = MODELS["car"]
    v0, u = np.array([3.0, 9.0, 15.0]), np.array([0.7, -0.3, 0.4])
    (s1,), (v1,) = model.trajectory(0.0, v0, u, [0.3])
    (s2,), (v2,) = model.trajectory(s1, v1, u, [0.4])
    (s,), (v,) = model.trajectory(0.0, v0, u, [0.7])
    np.testing.assert_allclose([s2, v2], [s, v], atol=1e-12)


def test_example2_ego_on_straight_road_brakes_at_5_mps2() -> None:
    ego = Example2EgoModel()
    s, v = ego.trajectory(0.0, np.array([16.0, 2.0]), np.array([-0.6, -1.0]), [0.5, 1.0])
    np.testing.assert_allclose(v[:, 0], [16.0 - 1.5, 16.0 - 3.0], atol=1e-9)
    np.testing.assert_allclose(s[:, 0], [8.0 - 0.5 * 3.0 * 0.25, 16.0 - 0.5 * 3.0], atol=1e-9)
    np.testing.assert_allclose(v[:, 1], [0.0, 0.0], atol=1e-9)  # stopped, stays stopped
    assert ego.accel_mps2(10.0, 1.0) == pytest.approx(5.0 * (1.0 - 0.25))
    assert ego.accel_mps2(20.0, 1.0) == pytest.approx(0.0)


def test_example2_friction_circle_bounds_total_acceleration() -> None:
    ego = Example2EgoModel()
    v = np.linspace(0.0, 20.0, 41)[:, None]
    u = np.linspace(-1.0, 1.0, 21)[None, :]
    for radius in (9.5, 30.0, 100.0):
        a_t = ego.accel_mps2(v, u, radius)
        a_n = v**2 / radius
        assert np.all(np.hypot(a_t, np.minimum(a_n, 5.0)) <= 5.0 + 1e-9)
    # on a 30 m curve at 10 m/s (a_N = 3.33), full braking is limited to sqrt(25 - a_N^2)
    assert ego.accel_mps2(10.0, -1.0, 30.0) == pytest.approx(-np.sqrt(25.0 - (100.0 / 30.0) ** 2))


def test_example2_depends_on_position_only_on_curved_paths() -> None:
    ego = Example2EgoModel()
    straight = Path.from_pieces((0.0, 0.0), 0.0, [Line(50.0)])
    curved = Path.from_pieces((0.0, 0.0), 0.0, [Line(20.0), Arc(20.0, 1.0, "left")])
    assert not ego.depends_on_position(straight) and ego.depends_on_position(curved)
    assert not MODELS["car"].depends_on_position(curved)
    # slower through the curve than on the straight under full throttle
    (s_c,), _ = ego.trajectory(0.0, 15.0, 1.0, [3.0], curved)
    (s_s,), _ = ego.trajectory(0.0, 15.0, 1.0, [3.0], straight)
    assert s_c < s_s


def test_bad_model_parameters_are_rejected() -> None:
    with pytest.raises(ReachConfigError, match=r"accel_max_mps2 = -7.0: expected > 0"):
        AlthoffLongitudinalModel(accel_max_mps2=-7.0, v_switch_mps=7.32)
    with pytest.raises(ReachConfigError, match=r"v_max_mps = -20.0: expected > 0"):
        AlthoffLongitudinalModel(accel_max_mps2=7.0, v_switch_mps=7.32, v_max_mps=-20.0)
    with pytest.raises(ReachConfigError, match=r"max_step_s = 0"):
        Example2EgoModel(max_step_s=0.0)
    with pytest.raises(ReachConfigError, match=r"width_m = 0"):
        Body(2.0, 0.0)
    with pytest.raises(ReachConfigError, match=r"times_s = \[1.0, 0.5\]"):
        Example2EgoModel().trajectory(0.0, 1.0, 0.0, [1.0, 0.5])
