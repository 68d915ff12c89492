"""LQR design: exact oracles, CARE cross-check, stability over the speed range, bad set-ups."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid.errors import HybridConfigError, LQRDesignError
from hybrid.lqr import LateralTracker, LQRWeights, lqr_gain
from hybrid.vehicle import SingleTrackParams, single_track_matrices

PROPERTY = settings(derandomize=True, deadline=None, max_examples=40)


@PROPERTY
@given(st.floats(1e-3, 1e3), st.floats(1e-3, 1e3))
def test_scalar_integrator_oracle(q: float, r: float) -> None:
    # x' = u, J = int q x^2 + r u^2: S = sqrt(q r), K = sqrt(q / r)
    gain = lqr_gain([[0.0]], [[1.0]], [[q]], r)
    assert gain.shape == (1, 1)
    assert gain[0, 0] == pytest.approx(np.sqrt(q / r), rel=1e-9)


@pytest.mark.parametrize("speed", [2.0, 8.0, 16.75, 25.0, 40.0])
def test_gain_equals_the_care_solution(speed: float) -> None:
    A, B = single_track_matrices(SingleTrackParams(), speed)
    Q, R = np.diag([3.0, 1.0, 1.0, 1.0]), np.array([[1.0]])
    S = scipy.linalg.solve_continuous_are(A, B, Q, R)
    expected = np.linalg.solve(R, B.T @ S)
    np.testing.assert_allclose(LateralTracker().gain(speed), expected, rtol=1e-8, atol=1e-10)


def test_closed_loop_is_stable_over_the_speed_range() -> None:
    params = SingleTrackParams()
    tracker = LateralTracker(params)
    speeds = np.linspace(params.min_speed_mps, params.max_speed_mps, 40)
    worst = max(np.linalg.eigvals(tracker.closed_loop_matrix(v)).real.max() for v in speeds)
    # open loop has two integrators (Y, Psi): stability is the controller's doing
    assert np.linalg.eigvals(single_track_matrices(params, 16.75)[0]).real.max() == pytest.approx(0.0, abs=1e-12)
    assert worst < -0.5


def test_position_gain_is_sqrt_q_over_r() -> None:
    # Y has no dynamics of its own: the first gain entry is sqrt(Q_11 / R) = sqrt(3)
    assert LateralTracker().gain(16.75)[0, 0] == pytest.approx(np.sqrt(3.0), rel=1e-9)


def test_singular_r_is_rejected() -> None:
    A, B = single_track_matrices(SingleTrackParams(), 16.75)
    with pytest.raises(LQRDesignError, match=r"R = .*non-singular"):
        lqr_gain(A, B, np.eye(4), 0.0)
    with pytest.raises(LQRDesignError, match=r"^r = 0"):
        LQRWeights(r=0.0)


def test_non_stabilisable_pair_is_rejected() -> None:
    with pytest.raises(LQRDesignError, match=r"\(A, B\).*stabilisable"):
        lqr_gain(np.diag([1.0, -1.0]), [[0.0], [1.0]], np.eye(2), 1.0)


def test_undetectable_unstable_mode_is_rejected() -> None:
    # stabilisable, but Q does not weight the second (marginal) mode: no stabilising ARE solution
    with pytest.raises(LQRDesignError, match=r"\(Q, A\).*detectable"):
        lqr_gain(np.zeros((2, 2)), np.eye(2), np.diag([1.0, 0.0]), np.eye(2))


@pytest.mark.parametrize(
    ("Q", "field"),
    [(np.diag([1.0, -1.0]), "positive semi-definite"), (np.array([[1.0, 2.0], [0.0, 1.0]]), "symmetric")],
)
def test_bad_q_is_rejected(Q: np.ndarray, field: str) -> None:
    with pytest.raises(LQRDesignError, match=f"^Q = .*{field}"):
        lqr_gain(np.zeros((2, 2)), np.eye(2), Q, np.eye(2))


def test_shape_mismatch_names_the_matrix() -> None:
    with pytest.raises(HybridConfigError, match=r"^B = "):
        lqr_gain(np.zeros((2, 2)), np.ones((3, 1)), np.eye(2), 1.0)


def test_negative_weight_is_rejected() -> None:
    with pytest.raises(HybridConfigError, match="q_diag"):
        LQRWeights(q_diag=(3.0, -1.0, 1.0, 1.0))


def test_gain_outside_speed_range_names_speed() -> None:
    with pytest.raises(HybridConfigError, match="speed_mps"):
        LateralTracker().gain(0.0)
