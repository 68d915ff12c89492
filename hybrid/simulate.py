r"""Closed-loop simulation of the LQR-tracked single-track vehicle by exact discretisation.

With the steering law :math:`\delta = -K(x - r\,e_1)` (:mod:`hybrid.lqr`), reference
:math:`r = Y_p` and an additive disturbance :math:`w \in \mathbb{R}^4` on the state
derivative, the lateral closed loop is

.. math:: \dot x = (A - BK)\,x + B K e_1\, r + w .

The controller is digital: it receives the reference sampled every :math:`\Delta t` and
linearly interpolated (first-order hold), and :math:`w` is held constant over each step.
For that system the recursion

.. math:: x_{k+1} = \Phi x_k + \Gamma_0 r_k + \Gamma_1 r_{k+1} + \Gamma_w w_k

is exact; :math:`\Phi, \Gamma_0, \Gamma_1, \Gamma_w` are blocks of
:math:`\exp(M \Delta t)` for the augmented matrix :math:`M` of :math:`(x, r, \dot r, w)`
(``scipy.linalg.expm``), cached per speed and step. The speed is constant, or falls at a
constant deceleration down to a floor (the safety mode); while braking the lateral model is
frozen per step at the step's starting speed
(linear-parameter-varying, frozen-speed approximation), with the LQR gain scheduled on a
grid of :data:`SPEED_QUANTUM_MPS` (a gain table, as in a real controller).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.linalg

from hybrid._checks import array_of, non_negative, positive, steps_of
from hybrid.lqr import LateralTracker
from hybrid.reference import LateralReference
from hybrid.vehicle import SingleTrackParams, VehicleState, single_track_matrices

__all__ = [
    "SPEED_QUANTUM_MPS",
    "Discretisation",
    "discretise",
    "TrackingTrajectory",
    "simulate_tracking",
    "speed_profile",
]

SPEED_QUANTUM_MPS = 0.5
"""Grid [m/s] of the gain table used while the speed changes (gain scheduling)."""


@dataclass(frozen=True, slots=True)
class Discretisation:
    """Exact step matrices of the tracked lateral loop at one speed and step (see module doc).

    ``phi`` (4, 4), ``gamma_ref0`` and ``gamma_ref1`` (4,), ``gamma_w`` (4, 4), ``gain`` (1, 4).
    """

    speed_mps: float
    dt_s: float
    phi: np.ndarray
    gamma_ref0: np.ndarray
    gamma_ref1: np.ndarray
    gamma_w: np.ndarray
    gain: np.ndarray


def discretise(tracker: LateralTracker, speed_mps: float, dt_s: float) -> Discretisation:
    """Exact discretisation of the tracked lateral loop (cached per tracker, speed and step).

    Parameters
    ----------
    tracker : LateralTracker
        Vehicle model and LQR weights.
    speed_mps : float
        Speed [m/s] inside the model's speed range.
    dt_s : float
        Step [s], > 0.
    """
    speed = tracker.params.check_speed(speed_mps)
    return _discretise_cached(tracker, speed, positive("dt_s", dt_s))


@lru_cache(maxsize=256)
def _discretise_cached(tracker: LateralTracker, speed_mps: float, dt_s: float) -> Discretisation:
    return _discretise(tracker, speed_mps, tracker.gain(speed_mps), dt_s)


@lru_cache(maxsize=8192)
def _discretise_braking(tracker: LateralTracker, speed_mps: float, scheduled_mps: float, dt_s: float) -> Discretisation:
    """A braking step: the plant at the exact ``speed_mps`` under the gain scheduled at ``scheduled_mps``.

    Cached: runs that brake from the same speed with the same step (e.g. candidate
    manoeuvres compared by a safety mode) share their matrices.
    """
    return _discretise(tracker, speed_mps, tracker.gain(scheduled_mps), dt_s)


def _discretise(tracker: LateralTracker, speed_mps: float, gain: np.ndarray, dt_s: float) -> Discretisation:
    """Step matrices for the plant at ``speed_mps`` under the (possibly scheduled) ``gain``."""
    A, B = single_track_matrices(tracker.params, speed_mps)
    M = np.zeros((10, 10))
    M[:4, :4] = A - B @ gain
    M[:4, 4] = (B @ gain)[:, 0]
    M[:4, 6:] = np.eye(4)
    M[4, 5] = 1.0
    E = scipy.linalg.expm(M * dt_s)
    phi, g_ref, g_slope, g_w = E[:4, :4], E[:4, 4], E[:4, 5], E[:4, 6:]
    blocks = (phi, g_ref - g_slope / dt_s, g_slope / dt_s, g_w)
    for block in blocks:
        block.setflags(write=False)
    return Discretisation(speed_mps, dt_s, *blocks, gain)


@dataclass(frozen=True, slots=True)
class TrackingTrajectory:
    """Time-stamped states of a closed-loop run, N + 1 samples.

    Parameters
    ----------
    time_s : ndarray, shape (N+1,)
        Sample times [s].
    x_m, speed_mps : ndarray, shape (N+1,)
        Longitudinal position [m] and speed [m/s].
    lateral : ndarray, shape (N+1, 4)
        :math:`[Y, \\Psi, \\alpha_T, \\dot\\Psi]` [m, rad, rad, rad/s].
    reference_y_m : ndarray, shape (N+1,)
        :math:`Y_p(x_k)` [m].
    steering_rad : ndarray, shape (N+1,)
        :math:`\\delta_k = -K(x_k - r_k e_1)` [rad].
    """

    time_s: np.ndarray
    x_m: np.ndarray
    speed_mps: np.ndarray
    lateral: np.ndarray
    reference_y_m: np.ndarray
    steering_rad: np.ndarray

    @property
    def tracking_error(self) -> np.ndarray:
        """:math:`e = [Y - Y_p, \\Psi, \\alpha_T, \\dot\\Psi]`, shape (N+1, 4)."""
        error = self.lateral.copy()
        error[:, 0] -= self.reference_y_m
        return error

    def state(self, k: int) -> VehicleState:
        """The vehicle state at sample ``k``."""
        return VehicleState.from_lateral(float(self.x_m[k]), self.lateral[k], float(self.speed_mps[k]))


def speed_profile(
    x0_m: float, speed_mps: float, dt_s: float, n_steps: int, decel_mps2: float = 0.0, floor_mps: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Exact position [m] and speed [m/s] at the N + 1 samples under constant deceleration to a floor.

    :math:`v(t) = \\max(v_0 - a t, v_f)`, :math:`X(t) = X_0 + \\int_0^t v`; ``decel_mps2 = 0``
    is Example 1's :math:`X = X_0 + v t`.
    """
    t = dt_s * np.arange(n_steps + 1)
    if decel_mps2 == 0.0 or speed_mps <= floor_mps:
        return x0_m + speed_mps * t, np.full(t.shape, speed_mps)
    t_floor = (speed_mps - floor_mps) / decel_mps2
    braking = np.minimum(t, t_floor)
    x = x0_m + speed_mps * braking - 0.5 * decel_mps2 * braking**2 + floor_mps * (t - braking)
    return x, np.maximum(speed_mps - decel_mps2 * t, floor_mps)


def simulate_tracking(
    tracker: LateralTracker,
    reference: LateralReference,
    initial: VehicleState,
    horizon_s: float,
    dt_s: float = 0.01,
    disturbance: np.ndarray | None = None,
    decel_mps2: float = 0.0,
    floor_mps: float | None = None,
) -> TrackingTrajectory:
    """Simulate the LQR-tracked vehicle along ``reference`` (exact for the sampled-data loop).

    Parameters
    ----------
    tracker : LateralTracker
        Vehicle model and LQR weights.
    reference : LateralReference
        :math:`Y_p(x)`.
    initial : VehicleState
        State at time 0; its speed must lie in the model's speed range.
    horizon_s : float
        Duration [s], a whole multiple of ``dt_s``.
    dt_s : float
        Step [s], > 0.
    disturbance : array_like, shape (N, 4), optional
        :math:`w_k` added to :math:`\\dot x` over step k (zero if omitted).
    decel_mps2 : float
        Constant deceleration [m/s^2] >= 0 (0: Example 1's constant speed).
    floor_mps : float, optional
        Speed [m/s] at which braking stops; default the model's ``min_speed_mps``.

    Returns
    -------
    TrackingTrajectory
    """
    dt = positive("dt_s", dt_s)
    n = steps_of("horizon_s", horizon_s, dt)
    params = tracker.params
    v0 = params.check_speed(initial.speed_mps, "initial.speed_mps")
    decel = non_negative("decel_mps2", decel_mps2)
    floor = params.min_speed_mps if floor_mps is None else params.check_speed(floor_mps, "floor_mps")
    if disturbance is None:
        w = np.zeros((n, 4))
    else:
        w = array_of("disturbance", disturbance, (n, 4))
    x_m, speed = speed_profile(initial.x_m, v0, dt, n, decel, floor)
    r = reference.y_m(x_m)
    lateral = np.empty((n + 1, 4))
    lateral[0] = initial.lateral
    if decel == 0.0 or v0 <= floor:
        d = discretise(tracker, v0, dt)
        forcing = np.outer(r[:-1], d.gamma_ref0) + np.outer(r[1:], d.gamma_ref1) + w @ d.gamma_w.T
        _propagate(d.phi, forcing, lateral)
        gains = np.broadcast_to(d.gain[0], (n + 1, 4))
    else:
        steps = [_discretise_braking(tracker, float(v), _scheduled(params, v), dt) for v in speed[:-1]]
        for k, d in enumerate(steps):
            lateral[k + 1] = d.phi @ lateral[k] + d.gamma_ref0 * r[k] + d.gamma_ref1 * r[k + 1] + d.gamma_w @ w[k]
        gains = np.array([d.gain[0] for d in steps] + [tracker.gain(_scheduled(params, speed[-1]))[0]])
    error = lateral.copy()
    error[:, 0] -= r
    steering = -np.einsum("ij,ij->i", gains, error)
    time = dt * np.arange(n + 1)
    return TrackingTrajectory(time, x_m, speed, lateral, r, steering)


def _propagate(phi: np.ndarray, forcing: np.ndarray, out: np.ndarray) -> None:
    """Fill ``out[1:]`` with :math:`x_{k+1} = \\Phi x_k + f_k` from ``out[0]`` (in place)."""
    x = out[0]
    for k in range(forcing.shape[0]):
        x = phi @ x + forcing[k]
        out[k + 1] = x


def _scheduled(params: SingleTrackParams, speed_mps: float) -> float:
    v = round(float(speed_mps) / SPEED_QUANTUM_MPS) * SPEED_QUANTUM_MPS
    return float(min(max(v, params.min_speed_mps), params.max_speed_mps))
