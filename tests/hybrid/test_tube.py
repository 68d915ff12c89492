"""Reach tube: contains every simulated trajectory (independent integrator), and is not vacuous."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hybrid.errors import HybridConfigError
from hybrid.lqr import LateralTracker
from hybrid.reference import reference_from_waypoints
from hybrid.simulate import discretise, simulate_tracking
from hybrid.tube import reach_tube
from hybrid.vehicle import SingleTrackParams, VehicleState
from hybrid.zonotope import Zonotope

from .oracle import dense_generators, integrate_loop

TRACKER = LateralTracker()
V0, DT, N = 16.75, 0.2, 39  # Example 1: 39 steps of tau_env = 0.2 s
REFERENCE = reference_from_waypoints(
    np.column_stack([3.5 * np.arange(45), [0.0] * 3 + [2.0, 4.0] + [6.0] * 40]), V0, SingleTrackParams()
)
X0 = Zonotope.box([1.0, 0.0, -0.2, 0.7], [0.3, 0.02, 0.05, 0.1])  # around Table II's initial state
W_BAR = np.array([0.0, 0.0, 0.05, 0.1])  # side-slip and yaw-rate disturbances [rad/s, rad/s^2]
TUBE = reach_tube(TRACKER, REFERENCE, X0, 0.0, V0, DT, N, W_BAR)


def integrate(x0: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The sampled-data loop by scipy's DOP853 (independent of the exact discretisation)."""
    return integrate_loop(TRACKER, V0, REFERENCE.y_m(V0 * DT * np.arange(N + 1)), x0, w, DT)


@settings(derandomize=True, deadline=None, max_examples=30)
@given(
    arrays(float, 4, elements=st.floats(-1.0, 1.0)),
    arrays(float, (N, 4), elements=st.floats(-1.0, 1.0)),
)
def test_tube_contains_every_trajectory_inside_the_bounds(beta0: np.ndarray, beta_w: np.ndarray) -> None:
    x0 = X0.center + X0.generators @ beta0
    states = integrate(x0, beta_w * W_BAR)
    assert TUBE.first_exit(states) is None
    low, high = TUBE.lateral_position_bounds_m()
    assert np.all(states[:, 0] >= low - 1e-6) and np.all(states[:, 0] <= high + 1e-6)


def test_tube_is_tight_at_its_vertices_and_excludes_outside_starts() -> None:
    beta0 = np.array([1.0, -1.0, 1.0, -1.0])
    vertex = integrate(X0.center + X0.generators @ beta0, np.zeros((N, 4)))
    no_disturbance = reach_tube(TRACKER, REFERENCE, X0, 0.0, V0, DT, N, np.zeros(4))
    # a vertex of X_0 stays on the boundary of the undisturbed tube ...
    assert no_disturbance.at(10).norm_of(vertex[10]) == pytest.approx(1.0, abs=1e-6)
    # ... and a start 10 % outside X_0 stays outside it at every sample (Phi is invertible;
    # checked up to k = 20, after which the X_0 part of the tube shrinks to ~1e-9)
    outside = integrate(X0.center + 1.1 * X0.generators @ beta0, np.zeros((N, 4)))
    assert no_disturbance.first_exit(outside) == 0
    assert all(no_disturbance.at(k).norm_of(outside[k]) == pytest.approx(1.1, abs=1e-4) for k in (5, 10, 20))
    # a disturbance beyond the bound leaves the tube
    pushed = integrate(X0.center, np.tile(3.0 * W_BAR, (N, 1)))
    assert TUBE.first_exit(pushed) is not None


def test_tube_shape_and_centre_is_the_nominal_run() -> None:
    assert TUBE.centers.shape == (N + 1, 4) and TUBE.generators.shape == (N + 1, 4, 4 + 2 * N)
    np.testing.assert_array_equal(TUBE.generator_counts, 4 + 2 * np.arange(N + 1))
    np.testing.assert_allclose(TUBE.centers, integrate(X0.center, np.zeros((N, 4))), atol=1e-8)
    np.testing.assert_allclose(TUBE.x_m, V0 * DT * np.arange(N + 1))
    low, high = TUBE.interval_hull()
    assert np.all(high - low > 0.0)


@settings(derandomize=True, deadline=None, max_examples=30)
@given(n=st.integers(1, 70), w_mask=st.integers(0, 15), dt=st.sampled_from([0.05, 0.2]))
def test_factored_generators_are_the_dense_ones(n: int, w_mask: int, dt: float) -> None:
    w_bar = W_BAR + 0.01 * np.array([(w_mask >> i) & 1 for i in range(4)])
    tube = reach_tube(TRACKER, REFERENCE, X0, 0.0, V0, dt, n, w_bar)
    d = discretise(TRACKER, V0, dt)
    dense = dense_generators(d.phi, d.gamma_w, X0, w_bar, n)
    scale = np.maximum(1.0, np.abs(dense).max())
    np.testing.assert_allclose(tube.generators, dense, rtol=0.0, atol=1e-12 * scale)
    radius = np.abs(dense).sum(axis=2)
    low, high = tube.interval_hull()
    np.testing.assert_allclose(low, tube.centers - radius, rtol=0.0, atol=1e-12 * scale)
    np.testing.assert_allclose(high, tube.centers + radius, rtol=0.0, atol=1e-12 * scale)
    for k in {0, 1, n // 2, n}:
        zk = tube.at(k)
        assert zk.generators.shape[1] == tube.generator_counts[k]
        np.testing.assert_allclose(zk.generators, dense[k, :, :tube.generator_counts[k]], rtol=0.0, atol=1e-12 * scale)


def test_a_given_nominal_run_gives_the_same_tube() -> None:
    # the FCU hands over the tracked run when it reached no limit: it is the linear run
    quiet = Zonotope.box([0.0, 0.0, 0.0, 0.0], [0.05, 0.0, 0.0, 0.0])
    reference = reference_from_waypoints(np.column_stack([3.5 * np.arange(45), [0.0] * 10 + [0.3] * 35]), V0,
                                         SingleTrackParams())
    start = VehicleState.from_lateral(5.0, quiet.center, V0)
    plant = simulate_tracking(TRACKER, reference, start, N * 0.05, 0.05)
    assert not plant.saturated.any()
    fresh = reach_tube(TRACKER, reference, quiet, 5.0, V0, 0.05, N, W_BAR)
    given = reach_tube(TRACKER, reference, quiet, 5.0, V0, 0.05, N, W_BAR, nominal=plant)
    for name in ("time_s", "x_m", "centers", "initial_part", "disturbance_part"):
        np.testing.assert_array_equal(getattr(given, name), getattr(fresh, name))
    assert given.saturated == fresh.saturated
    with pytest.raises(HybridConfigError, match="nominal"):
        reach_tube(TRACKER, reference, quiet, 5.0, V0, 0.05, N - 1, W_BAR, nominal=plant)
    with pytest.raises(HybridConfigError, match="nominal"):
        reach_tube(TRACKER, reference, quiet, 6.0, V0, 0.05, N, W_BAR, nominal=plant)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"n_steps": 0}, "n_steps"),
        ({"dt_s": 0.0}, "dt_s"),
        ({"speed_mps": -1.0}, "speed_mps"),
        ({"disturbance_bound": [0.0, 0.0, -0.1, 0.0]}, "disturbance_bound"),
        ({"initial": Zonotope.box([0.0, 0.0], [1.0, 1.0])}, "initial"),
    ],
)
def test_bad_tube_input(kwargs: dict, field: str) -> None:
    call = {"initial": X0, "x0_m": 0.0, "speed_mps": V0, "dt_s": DT, "n_steps": N, "disturbance_bound": W_BAR} | kwargs
    with pytest.raises(HybridConfigError, match=f"^{field} = "):
        reach_tube(TRACKER, REFERENCE, **call)
