r"""Closed-loop simulation of the LQR-tracked single-track vehicle: a saturated plant, exact where linear.

With the steering law :math:`\delta = -K(x - r\,e_1)` (:mod:`hybrid.lqr`), reference
:math:`r = Y_p` and an additive disturbance :math:`w \in \mathbb{R}^4` on the state
derivative, the lateral closed loop of the design model eq. (46) is

.. math:: \dot x = (A - BK)\,x + B K e_1\, r + w .

The controller is digital: it receives the reference sampled every :math:`\Delta t` and
linearly interpolated (first-order hold), and :math:`w` is held constant over each step.
For that system the recursion

.. math:: x_{k+1} = \Phi x_k + \Gamma_0 r_k + \Gamma_1 r_{k+1} + \Gamma_w w_k

is exact; :math:`\Phi, \Gamma_0, \Gamma_1, \Gamma_w` are blocks of
:math:`\exp(M \Delta t)` for the augmented matrix :math:`M` of :math:`(x, r, \dot r, w)`
(``scipy.linalg.expm``), cached per speed and step.

The simulated vehicle is physical: the applied steering is the command clipped to
:math:`\pm\delta_{max}` and each axle's lateral force is clipped to its friction circle
(:func:`hybrid.vehicle.single_track_forces`). A run is first computed by the linear
recursion; the steering command and both axle forces are checked (vectorised) at every
sample and at every step's midpoint (the exact half-step state). Up to the first step where a
limit is exceeded the linear run *is* the plant's run. From there the plant is integrated
step by step: a step whose linear trial stays within every limit (start, middle, end) is
taken from the recursion, any other step is integrated on the saturated plant by classical
RK4 with sub-steps (:math:`|\lambda| h \le 0.1` for the fastest open- or closed-loop mode),
with the same continuous control law, first-order-hold reference and held :math:`w`. At the
first step that no run saturates, the linear recursion takes over again.

At constant speed both are vectorised over the steps. The linear recursion is a parallel
prefix scan (:math:`\lceil\log_2 N\rceil` rounds with the powers :math:`\Phi^{2^d}`). A
single run's saturated stretch is cut into stretches of steps whose RK4 stages all stay in
one saturation region (which of the steering command and the two axle forces are clipped,
and to which side): there the plant is affine and RK4 over a step is an affine map, applied
to a guessed stretch at once, after which every stage of every step is checked to lie in the
region (and the step's linear trial to exceed a limit); a step whose stages change region is
integrated stage by stage. Both reassociate floating-point sums only: the states agree with
the step-by-step recursion and RK4 to rounding (``tests/hybrid/test_fast_paths.py``).

The speed is constant, or falls at a constant deceleration down to a floor (the safety mode);
while braking the lateral model is frozen per step at the step's starting speed
(linear-parameter-varying, frozen-speed approximation), with the LQR gain scheduled on a
grid of :data:`SPEED_QUANTUM_MPS` (a gain table, as in a real controller), and the step's
braking force (its mean deceleration) shrinks the axles' lateral friction budget.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import lru_cache

import numpy as np
import scipy.linalg

from hybrid._checks import array_of, finite, non_negative, positive, steps_of
from hybrid.errors import HybridConfigError
from hybrid.lqr import LateralTracker
from hybrid.reference import LateralReference
from hybrid.vehicle import SingleTrackParams, VehicleState, single_track_matrices

__all__ = [
    "SPEED_QUANTUM_MPS",
    "Discretisation",
    "discretise",
    "TrackingTrajectory",
    "TrackingBatch",
    "simulate_tracking",
    "simulate_tracking_batch",
    "speed_profile",
    "ACCEL_QUANTUM_MPS2",
    "LongitudinalProfile",
    "scheduled_speed",
]

SPEED_QUANTUM_MPS = 0.5
"""Grid [m/s] of the gain table used while the speed changes (gain scheduling)."""

ACCEL_QUANTUM_MPS2 = 0.25
"""Along a given speed profile, a step's longitudinal acceleration magnitude is rounded *up* to
this grid [m/s^2] for the friction budget (conservative: the lateral force limit only shrinks)."""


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
    """Time-stamped states of a closed-loop run, N + 1 samples (every field is per sample).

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
        Applied steering [rad]: the command :math:`-K(x_k - r_k e_1)` clipped to
        :math:`\\pm\\delta_{max}` (equal to the command with ``saturate=False``).
    lateral_accel_mps2 : ndarray, shape (N+1,)
        Lateral acceleration :math:`(F_f + F_r)/m` [m/s^2] of the plant (axle forces after the
        friction limit; with ``saturate=False`` the unclipped linear-tyre forces).
    saturated : ndarray of bool, shape (N+1,)
        Whether a limit (steering lock, front or rear friction circle) is active at sample k,
        or was found active inside the step from k to k + 1 (step midpoint and integrator
        stages). With ``saturate=False``: where the linear loop would violate a limit.
    """

    time_s: np.ndarray
    x_m: np.ndarray
    speed_mps: np.ndarray
    lateral: np.ndarray
    reference_y_m: np.ndarray
    steering_rad: np.ndarray
    lateral_accel_mps2: np.ndarray
    saturated: np.ndarray

    @property
    def tracking_error(self) -> np.ndarray:
        """:math:`e = [Y - Y_p, \\Psi, \\alpha_T, \\dot\\Psi]`, shape (N+1, 4)."""
        error = self.lateral.copy()
        error[:, 0] -= self.reference_y_m
        return error

    def head(self, steps: int) -> "TrackingTrajectory":
        """The first ``steps`` steps (``steps + 1`` samples) of the run."""
        n = int(steps)
        if not 0 <= n < self.time_s.size:
            raise HybridConfigError("steps", steps, f"a number of steps in [0, {self.time_s.size - 1}]")
        return TrackingTrajectory(*(getattr(self, f.name)[:n + 1] for f in fields(self)))

    def state(self, k: int) -> VehicleState:
        """The vehicle state at sample ``k``."""
        return VehicleState.from_lateral(float(self.x_m[k]), self.lateral[k], float(self.speed_mps[k]))


@dataclass(frozen=True, slots=True)
class TrackingBatch:
    """R closed-loop runs along one reference and speed profile (see :func:`simulate_tracking_batch`).

    Parameters
    ----------
    time_s, x_m, speed_mps, reference_y_m : ndarray, shape (N+1,)
        Shared sample times [s], positions [m], speeds [m/s] and :math:`Y_p(x_k)` [m].
    lateral : ndarray, shape (R, N+1, 4)
        Lateral states of every run.
    steering_rad, lateral_accel_mps2 : ndarray, shape (R, N+1)
        Applied steering [rad] and lateral acceleration [m/s^2] of every run.
    saturated : ndarray of bool, shape (R, N+1)
        As :attr:`TrackingTrajectory.saturated`, per run.
    """

    time_s: np.ndarray
    x_m: np.ndarray
    speed_mps: np.ndarray
    reference_y_m: np.ndarray
    lateral: np.ndarray
    steering_rad: np.ndarray
    lateral_accel_mps2: np.ndarray
    saturated: np.ndarray

    def run(self, i: int) -> TrackingTrajectory:
        """Run ``i`` as a :class:`TrackingTrajectory`."""
        return TrackingTrajectory(self.time_s, self.x_m, self.speed_mps, self.lateral[i], self.reference_y_m,
                                  self.steering_rad[i], self.lateral_accel_mps2[i], self.saturated[i])


@dataclass(frozen=True, slots=True)
class LongitudinalProfile:
    """A planned longitudinal motion: position and speed at increasing times (absolute clock).

    A plan that changes speed (Example 2's following law and full-throttle overtaking) carries
    one; the flow follows it exactly while the LQR tracks the lateral reference. Between
    samples position and speed are interpolated linearly; after the last sample the speed
    stays constant (the position grows at it).

    Parameters
    ----------
    time_s : ndarray, shape (M,)
        Strictly increasing sample times [s], M >= 2.
    x_m : ndarray, shape (M,)
        Longitudinal position [m], non-decreasing.
    speed_mps : ndarray, shape (M,)
        Speed [m/s], > 0.
    """

    time_s: np.ndarray
    x_m: np.ndarray
    speed_mps: np.ndarray

    def __post_init__(self) -> None:
        t = array_of("time_s", self.time_s, (None,))
        if t.size < 2 or np.any(np.diff(t) <= 0.0):
            raise HybridConfigError("time_s", self.time_s, "at least 2 strictly increasing times")
        x = array_of("x_m", self.x_m, (t.size,))
        if np.any(np.diff(x) < 0.0):
            raise HybridConfigError("x_m", self.x_m, "non-decreasing positions")
        v = array_of("speed_mps", self.speed_mps, (t.size,))
        if np.any(v <= 0.0):
            raise HybridConfigError("speed_mps", self.speed_mps, "speeds > 0")
        for name, arr in (("time_s", t), ("x_m", x), ("speed_mps", v)):
            arr = arr.copy()
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def end_s(self) -> float:
        """Time [s] of the last sample."""
        return float(self.time_s[-1])

    def sample(self, t0_s: float, dt_s: float, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
        """Position [m] and speed [m/s] at ``t0_s + k dt_s``, k = 0..n_steps (``t0_s`` >= the first time)."""
        t0 = finite("t0_s", t0_s)
        if t0 < self.time_s[0] - 1e-9:
            raise HybridConfigError("t0_s", t0_s, f">= the profile's first time {self.time_s[0]:g} s")
        t = t0 + positive("dt_s", dt_s) * np.arange(int(n_steps) + 1)
        inside = np.minimum(t, self.time_s[-1])
        x = np.interp(inside, self.time_s, self.x_m) + self.speed_mps[-1] * (t - inside)
        return x, np.interp(inside, self.time_s, self.speed_mps)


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
    saturate: bool = True,
    profile: tuple[np.ndarray, np.ndarray] | None = None,
) -> TrackingTrajectory:
    """Simulate the LQR-tracked vehicle along ``reference``: the saturated plant (see module doc).

    Where no limit is active the run is the exact sampled-data recursion of the linear loop;
    steps where the steering lock or a friction circle is active are integrated on the
    saturated plant (RK4 with sub-steps, same control law and first-order-hold reference).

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
    saturate : bool
        ``True`` (default): the physical, saturated plant. ``False``: the linear loop of
        eq. (46) everywhere (the LQR design model, as :func:`reach_tube` assumes), with
        :attr:`TrackingTrajectory.saturated` marking where it violates a limit.
    profile : (ndarray, ndarray), optional
        A given longitudinal motion instead of ``decel_mps2``: position [m] and speed [m/s]
        at the N + 1 samples (e.g. :meth:`LongitudinalProfile.sample`), starting at
        ``initial.x_m`` and inside the model's speed range. Each step's lateral plant and
        gain are frozen at the gain table's speed nearest the step's start speed
        (:data:`SPEED_QUANTUM_MPS`), and its friction budget is shrunk by its mean
        acceleration magnitude rounded up to :data:`ACCEL_QUANTUM_MPS2`.

    Returns
    -------
    TrackingTrajectory
    """
    dt = positive("dt_s", dt_s)
    n = steps_of("horizon_s", horizon_s, dt)
    w = None if disturbance is None else array_of("disturbance", disturbance, (n, 4))[None]
    if profile is not None:
        profile = _checked_profile(tracker.params, profile, n, initial.x_m)
    batch = _simulate(tracker, reference, initial.x_m, initial.speed_mps, initial.lateral[None], n, dt, w,
                      decel_mps2, floor_mps, saturate, "initial.speed_mps", profile)
    return batch.run(0)


def _checked_profile(params: SingleTrackParams, profile: object, n: int, x0_m: float) -> tuple[np.ndarray, np.ndarray]:
    """``profile`` as (x_m, speed_mps) arrays of n + 1 samples starting at ``x0_m``, or raise."""
    if not (isinstance(profile, tuple) and len(profile) == 2):
        raise HybridConfigError("profile", type(profile).__name__, "a tuple (x_m, speed_mps) of arrays")
    x = array_of("profile.x_m", profile[0], (n + 1,))
    v = array_of("profile.speed_mps", profile[1], (n + 1,))
    if abs(x[0] - x0_m) > 1e-6 * max(1.0, abs(x0_m)):
        raise HybridConfigError("profile.x_m[0]", float(x[0]), f"the initial position {x0_m} m")
    if np.any(np.diff(x) < 0.0):
        raise HybridConfigError("profile.x_m", "decreasing positions", "non-decreasing positions")
    low, high = float(v.min()), float(v.max())
    if low < params.min_speed_mps or high > params.max_speed_mps:
        raise HybridConfigError("profile.speed_mps", (low, high),
                                f"speeds in the model's range [{params.min_speed_mps}, {params.max_speed_mps}] m/s")
    return x, v


def simulate_tracking_batch(
    tracker: LateralTracker,
    reference: LateralReference,
    initial_lateral: np.ndarray,
    x0_m: float,
    speed_mps: float,
    horizon_s: float,
    dt_s: float = 0.01,
    disturbance: np.ndarray | None = None,
    decel_mps2: float = 0.0,
    floor_mps: float | None = None,
    saturate: bool = True,
) -> TrackingBatch:
    """R runs of :func:`simulate_tracking` from different lateral states and disturbances, vectorised.

    All runs share the reference, the start position ``x0_m`` and the speed profile; run i
    equals ``simulate_tracking`` from ``initial_lateral[i]`` with ``disturbance[i]``.

    Parameters
    ----------
    tracker : LateralTracker
        Vehicle model and LQR weights.
    reference : LateralReference
        :math:`Y_p(x)`.
    initial_lateral : array_like, shape (R, 4)
        Initial :math:`[Y, \\Psi, \\alpha_T, \\dot\\Psi]` of each run.
    x0_m : float
        Initial longitudinal position [m].
    speed_mps : float
        Initial speed [m/s], inside the model's range.
    horizon_s : float
        Duration [s], a whole multiple of ``dt_s``.
    dt_s : float
        Step [s], > 0.
    disturbance : array_like, shape (R, N, 4), optional
        :math:`w_k` of each run (zero if omitted).
    decel_mps2 : float
        Constant deceleration [m/s^2] >= 0.
    floor_mps : float, optional
        Speed [m/s] at which braking stops; default the model's ``min_speed_mps``.
    saturate : bool
        As in :func:`simulate_tracking`.

    Returns
    -------
    TrackingBatch
    """
    dt = positive("dt_s", dt_s)
    n = steps_of("horizon_s", horizon_s, dt)
    x0 = array_of("initial_lateral", initial_lateral, (None, 4))
    if x0.shape[0] < 1:
        raise HybridConfigError("initial_lateral", initial_lateral, "at least one initial state")
    w = None if disturbance is None else array_of("disturbance", disturbance, (x0.shape[0], n, 4))
    return _simulate(tracker, reference, finite("x0_m", x0_m), speed_mps, x0, n, dt, w, decel_mps2, floor_mps,
                     saturate, "speed_mps")


def _simulate(
    tracker: LateralTracker,
    reference: LateralReference,
    x0_m: float,
    speed_mps: float,
    x0: np.ndarray,
    n: int,
    dt: float,
    w: np.ndarray | None,
    decel_mps2: float,
    floor_mps: float | None,
    saturate: bool,
    speed_field: str,
    profile: tuple[np.ndarray, np.ndarray] | None = None,
) -> TrackingBatch:
    params = tracker.params
    v0 = params.check_speed(speed_mps, speed_field)
    decel = non_negative("decel_mps2", decel_mps2)
    floor = params.min_speed_mps if floor_mps is None else params.check_speed(floor_mps, "floor_mps")
    x_m, speed = speed_profile(x0_m, v0, dt, n, decel, floor) if profile is None else profile
    r = reference.y_m(x_m)
    if profile is not None:
        accel = np.ceil(np.abs(np.diff(speed)) / dt / ACCEL_QUANTUM_MPS2 - 1e-9) * ACCEL_QUANTUM_MPS2
        accel = np.append(accel, accel[-1] if n else 0.0)
        models = [_step_model(tracker, v, v, dt, float(a))
                  for v, a in zip((scheduled_speed(params, v) for v in speed), accel, strict=True)]
        if all(m is models[0] for m in models):           # one model throughout: the vectorised path
            steps = samples = _Stack.of(models[:1], [0])
        else:
            steps = _Stack.of(models[:-1], range(n))
            samples = _Stack.of(models, range(n + 1))
    elif decel == 0.0 or v0 <= floor:
        steps = _Stack.of([_step_model(tracker, v0, v0, dt, 0.0)], [0])
        samples = steps
    else:
        step_decel = (speed[:-1] - speed[1:]) / dt
        models = [_step_model(tracker, float(v), scheduled_speed(params, v), dt, float(d))
                  for v, d in zip(speed[:-1], step_decel, strict=True)]
        models.append(_step_model(tracker, float(speed[-1]), scheduled_speed(params, speed[-1]), dt, float(step_decel[-1])))
        steps = _Stack.of(models[:-1], range(n))
        samples = _Stack.of(models, range(n + 1))
    lateral = np.empty((x0.shape[0], n + 1, 4))
    lateral[:, 0] = x0
    step_active = np.zeros((x0.shape[0], n), dtype=bool)
    k = 0
    while k < n:
        _linear_fill(steps, lateral, k, r, w)
        if not saturate:
            break
        flagged = _flag_steps(steps, lateral, k, r, w).any(axis=0)
        if not flagged.any():
            break
        k = _stepwise(steps, lateral, k + int(np.argmax(flagged)), r, w, dt, step_active)
    command = _rows(samples.gain[:, None, :], lateral)[..., 0] * -1.0 + samples.gain_y * r
    delta = np.clip(command, -params.max_steering_rad, params.max_steering_rad) if saturate else command
    kc = params.cornering_stiffness_npr
    front = kc * (delta - lateral[..., 2] - samples.a_over_v * lateral[..., 3])
    rear = kc * (-lateral[..., 2] + samples.b_over_v * lateral[..., 3])
    active = ((np.abs(command) > params.max_steering_rad) | (np.abs(front) > samples.limits[:, 1])
              | (np.abs(rear) > samples.limits[:, 2]))
    if saturate:
        front = np.clip(front, -samples.limits[:, 1], samples.limits[:, 1])
        rear = np.clip(rear, -samples.limits[:, 2], samples.limits[:, 2])
    active[:, :-1] |= step_active
    accel = (front + rear) / params.mass_kg
    time = dt * np.arange(n + 1)
    return TrackingBatch(time, x_m, speed, r, lateral, delta, accel, active)


@dataclass(frozen=True, slots=True)
class _StepModel:
    """One step's exact linear blocks plus what the saturated plant needs (private).

    ``rows`` (3, 4) and ``ref`` (3,) give the commanded steering and the two linear-tyre axle
    forces as ``rows @ x + ref * r``; ``limits`` (3,) are their bounds.
    """

    disc: Discretisation
    half: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    rows: np.ndarray
    ref: np.ndarray
    limits: np.ndarray
    speed_mps: float
    a_over_v: float
    b_over_v: float
    sub_steps: int
    plant: tuple[float, ...]
    gain_tuple: tuple[float, float, float, float]
    key: tuple[LateralTracker, float, float, float, float]
    phi_doublings: tuple[np.ndarray, ...]

    def over(self, x: np.ndarray, r: float | np.ndarray) -> np.ndarray:
        """Whether any limit is exceeded for the states ``x`` (R, 4) at reference ``r`` (scalar or (R,)), shape (R,)."""
        return (np.abs(x @ self.rows.T + np.multiply.outer(r, self.ref)) > self.limits).any(axis=-1)

    def trial(self, x: np.ndarray, r0: float | np.ndarray, r1: float | np.ndarray,
              w: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """The linear trial of a step from ``x`` (R, 4): its end (R, 4), and whether it exceeds a limit at its
        start, middle or end (R,).

        ``r0``, ``r1``: the reference at the step's ends (scalars, or one per row of ``x``);
        ``w``: the step's disturbance (R, 4), or ``None``.
        """
        d = self.disc
        end = x @ d.phi.T + np.multiply.outer(r0, d.gamma_ref0) + np.multiply.outer(r1, d.gamma_ref1)
        phi_h, g0_h, g1_h, gw_h = self.half
        mid = x @ phi_h.T + np.multiply.outer(r0, g0_h) + np.multiply.outer(r1, g1_h)
        if w is not None:
            end += w @ d.gamma_w.T
            mid += w @ gw_h.T
        return end, self.over(x, r0) | self.over(mid, 0.5 * (r0 + r1)) | self.over(end, r1)


@lru_cache(maxsize=8192)
def _step_model(tracker: LateralTracker, speed_mps: float, scheduled_mps: float, dt_s: float,
                decel_mps2: float) -> _StepModel:
    params = tracker.params
    disc, half, rows, ref, sub_steps, doublings = _step_core(tracker, speed_mps, scheduled_mps, dt_s)
    kc, a, b, v = params.cornering_stiffness_npr, params.front_axle_m, params.rear_axle_m, speed_mps
    limits = np.array([params.max_steering_rad, *params.lateral_force_limits_n(decel_mps2)])
    limits.setflags(write=False)
    plant = (v, params.mass_kg * v, params.inertia_kgm2, kc, a, b, float(limits[0]), float(limits[1]), float(limits[2]))
    g0, g1, g2, g3 = (float(g) for g in np.ravel(disc.gain[0]))
    return _StepModel(disc, half, rows, ref, limits, v, a / v, b / v, sub_steps, plant,
                      (g0, g1, g2, g3), (tracker, speed_mps, scheduled_mps, dt_s, decel_mps2), doublings)


@lru_cache(maxsize=4096)
def _step_core(tracker: LateralTracker, speed_mps: float, scheduled_mps: float, dt_s: float,
               ) -> tuple[Discretisation, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray, np.ndarray,
                          int, tuple[np.ndarray, ...]]:
    """What a step model needs that does not depend on its deceleration (the exponentials): shared
    by the friction budgets of every deceleration at one speed and step."""
    params = tracker.params
    if scheduled_mps == speed_mps:
        disc = _discretise_cached(tracker, speed_mps, dt_s)
    else:
        disc = _discretise_braking(tracker, speed_mps, scheduled_mps, dt_s)
    gain = disc.gain[0]
    A, B = single_track_matrices(params, speed_mps)
    half = _blocks(A, B, disc.gain, 0.5 * dt_s, dt_s)
    kc, a, b, v = params.cornering_stiffness_npr, params.front_axle_m, params.rear_axle_m, speed_mps
    rows = np.array([-gain, kc * (-gain - np.array([0.0, 0.0, 1.0, a / v])), kc * np.array([0.0, 0.0, -1.0, b / v])])
    ref = np.array([gain[0], kc * gain[0], 0.0])
    rho = max(np.abs(np.linalg.eigvals(A - B @ disc.gain)).max(), np.abs(np.linalg.eigvals(A)).max())
    sub_steps = max(2, int(np.ceil(dt_s * rho / _RK4_STEP_SCALE)))
    for array in (*half, rows, ref):
        array.setflags(write=False)
    return disc, half, rows, ref, sub_steps, _doublings(disc.phi)


_RK4_STEP_SCALE = 0.1
"""Largest |lambda| h of an RK4 sub-step (lambda: fastest linear mode, open or closed loop)."""


def _blocks(A: np.ndarray, B: np.ndarray, gain: np.ndarray, span_s: float,
            dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Exact blocks over ``span_s`` of a step of length ``dt_s`` (first-order hold of slope (r1 - r0)/dt)."""
    M = np.zeros((10, 10))
    M[:4, :4] = A - B @ gain
    M[:4, 4] = (B @ gain)[:, 0]
    M[:4, 6:] = np.eye(4)
    M[4, 5] = 1.0
    E = scipy.linalg.expm(M * span_s)
    return E[:4, :4].copy(), E[:4, 4] - E[:4, 5] / dt_s, E[:4, 5] / dt_s, E[:4, 6:].copy()


@dataclass(frozen=True, slots=True)
class _Stack:
    """Per-step (or per-sample) models and their stacked arrays; one entry if the speed is constant."""

    models: tuple[_StepModel, ...]
    index: np.ndarray
    gain: np.ndarray
    gain_y: np.ndarray
    rows: np.ndarray
    ref: np.ndarray
    limits: np.ndarray
    a_over_v: np.ndarray
    b_over_v: np.ndarray

    @classmethod
    def of(cls, models: list[_StepModel], index: object) -> _Stack:
        gain = np.array([m.disc.gain[0] for m in models])
        return cls(tuple(models), np.asarray(index), gain, gain[:, 0], np.array([m.rows for m in models]),
                   np.array([m.ref for m in models]), np.array([m.limits for m in models]),
                   np.array([m.a_over_v for m in models]), np.array([m.b_over_v for m in models]))

    @property
    def constant(self) -> bool:
        return len(self.models) == 1


def _rows(mats: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``mats @ x`` over the last axis; ``mats`` (1 or K, p, 4) against ``x`` (R, K, 4) -> (R, K, p)."""
    if mats.shape[0] == 1:
        return x @ mats[0].T
    return np.matmul(mats, x[..., None])[..., 0]


def _linear_fill(steps: _Stack, lateral: np.ndarray, k: int, r: np.ndarray, w: np.ndarray | None) -> None:
    """Fill ``lateral[:, k+1:]`` by the exact linear recursion from ``lateral[:, k]`` (in place)."""
    n = r.size - 1
    if steps.constant:
        d = steps.models[0].disc
        forcing = np.outer(r[k:-1], d.gamma_ref0) + np.outer(r[k + 1:], d.gamma_ref1)
        if w is not None:
            forcing = forcing + w[:, k:] @ d.gamma_w.T
        forcing = np.broadcast_to(forcing, (lateral.shape[0], *forcing.shape[-2:]))
        lateral[:, k + 1:] = _affine_run(steps.models[0].phi_doublings, lateral[:, k], forcing)
        return
    for i in range(k, n):
        d = steps.models[i].disc
        x = lateral[:, i] @ d.phi.T + d.gamma_ref0 * r[i] + d.gamma_ref1 * r[i + 1]
        if w is not None:
            x = x + w[:, i] @ d.gamma_w.T
        lateral[:, i + 1] = x


def _over(steps: _Stack, sel: slice, x: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Whether any limit is exceeded, (R, K): states ``x`` (R, K, 4), references ``r`` (K,), models ``sel``."""
    pick = slice(None) if steps.constant else sel
    q = _rows(steps.rows[pick], x) + r[:, None] * steps.ref[pick]
    return (np.abs(q) > steps.limits[pick]).any(axis=-1)


def _midpoints(steps: _Stack, lateral: np.ndarray, k: int, r: np.ndarray, w: np.ndarray | None) -> np.ndarray:
    """Linear-loop states half-way through steps k..N-1 from ``lateral[:, k:-1]``, (R, N-k, 4)."""
    x = lateral[:, k:-1]
    if steps.constant:
        phi, g0, g1, gw = steps.models[0].half
        mid = x @ phi.T + np.outer(r[k:-1], g0) + np.outer(r[k + 1:], g1)
        return mid if w is None else mid + w[:, k:] @ gw.T
    half = [steps.models[i].half for i in range(k, r.size - 1)]
    phi, g0, g1, gw = (np.array([h[j] for h in half]) for j in range(4))
    mid = np.matmul(phi, x[..., None])[..., 0] + r[k:-1, None] * g0 + r[k + 1:, None] * g1
    return mid if w is None else mid + np.matmul(gw, w[:, k:, :, None])[..., 0]


def _flag_steps(steps: _Stack, lateral: np.ndarray, k: int, r: np.ndarray, w: np.ndarray | None) -> np.ndarray:
    """(R, N-k): steps k..N-1 of the linear run in ``lateral`` where a limit is exceeded (start, middle or end)."""
    n = r.size - 1
    sel = slice(k, n)
    mid_r = 0.5 * (r[k:-1] + r[k + 1:])
    return (_over(steps, sel, lateral[:, k:-1], r[k:-1]) | _over(steps, sel, lateral[:, k + 1:], r[k + 1:])
            | _over(steps, sel, _midpoints(steps, lateral, k, r, w), mid_r))


def _stepwise(steps: _Stack, lateral: np.ndarray, k: int, r: np.ndarray, w: np.ndarray | None, dt: float,
              step_active: np.ndarray) -> int:
    """Advance from step k, integrating the saturated runs; return the first step none of them saturates."""
    if steps.constant and lateral.shape[0] == 1:
        return _stepwise_single(steps.models[0], lateral[0], k, r, None if w is None else w[0], dt, step_active[0])
    n = r.size - 1
    while k < n:
        model = steps.models[0 if steps.constant else k]
        x = lateral[:, k]
        w_k = None if w is None else w[:, k]
        end, flagged = model.trial(x, r[k], r[k + 1], w_k)
        if not flagged.any():
            return k
        lateral[:, k + 1] = end
        runs = np.flatnonzero(flagged)
        if runs.size == 1:
            i = int(runs[0])
            x_next, active = _rk4_scalar(model, lateral[i, k], r[k], r[k + 1], None if w_k is None else w_k[i], dt)
            lateral[i, k + 1] = x_next
            step_active[i, k] = active
        else:
            x_batch, active_batch = _rk4_batch(model, lateral[runs, k], r[k], r[k + 1],
                                               None if w_k is None else w_k[runs], dt)
            lateral[runs, k + 1] = x_batch
            step_active[runs, k] = active_batch
        k += 1
    return n


_STRETCH = 16
"""Steps :func:`_stepwise_single` tries at once in one saturation region (its map takes 4 S x (4 + 7 S) floats)."""


def _stepwise_single(model: _StepModel, x: np.ndarray, k: int, r: np.ndarray, w: np.ndarray | None, dt: float,
                     active: np.ndarray) -> int:
    """:func:`_stepwise` for one run at constant speed, whole stretches of steps at a time.

    While every RK4 stage of the steps stays in one saturation region, the sub-stepped RK4
    of :func:`_rk4_scalar` is an affine map (:class:`_RegionStep`): a stretch of steps guessed
    to stay in the region of its first stage is computed by the affine recursion, every
    stage of every step is checked to lie in the region, and so is the step's linear trial
    to exceed a limit (the condition for being integrated here at all); the stretch is kept
    up to its first step that fails either. A step that fails the linear trial ends the
    stepwise mode; a step whose stages leave the region of its first stage is integrated by
    :func:`_rk4_scalar`. ``x`` (N+1, 4) and ``active`` (N,) are filled in place; returns the
    first step that no limit is exceeded in (or N).
    """
    n = r.size - 1
    z = np.zeros(4 + 7 * _STRETCH)          # x_k, then the inputs (r0, r1, w, 1) of steps k .. k + S - 1
    u = z[4:].reshape(_STRETCH, 7)          # a view
    inputs = np.empty((_STRETCH, 11))       # row i: all inputs (x, r0, r1, w, 1) of step k + i
    while k < n:
        region = _region_step(model.key, _region_at(model, x[k], float(r[k])))
        m = min(_STRETCH, n - k)
        z[:4] = x[k]
        u[:m, 0], u[:m, 1], u[:m, 6], u[m:] = r[k:k + m], r[k + 1:k + m + 1], 1.0, 0.0
        if w is not None:
            u[:m, 2:6] = w[k:k + m]
        run = (region.stretch @ z).reshape(_STRETCH, 4)
        inputs[0, :4], inputs[1:m, :4], inputs[:m, 4:] = x[k], run[:m - 1], u[:m]
        flagged, inside = region.check(inputs[:m])
        ok = flagged & inside
        j = m if ok.all() else int(np.argmin(ok))
        x[k + 1:k + 1 + j] = run[:j]
        active[k:k + j] = region.saturating
        k += j
        if j == m:
            continue
        if not flagged[j]:
            return k
        if j == 0:          # the step's stages leave the region of its first one
            x[k + 1], active[k] = _rk4_scalar(model, x[k], r[k], r[k + 1], None if w is None else w[k], dt)
            k += 1
    return n


_FREE = (0, 0, 0)
"""The saturation region in which no limit is active."""


def _region_at(model: _StepModel, x: np.ndarray, r: float) -> tuple[int, int, int]:
    """The saturation region (steering command, front force, rear force: -1 clipped below, 0 free, +1 clipped
    above) of the saturated plant's right-hand side at the state ``x`` and reference ``r`` (as :func:`_rk4_scalar`)."""
    _v, _mass_v, _inertia, kc, _a, _b, dmax, f_max, r_max = model.plant
    k0, k1, k2, k3 = model.gain_tuple
    y, psi, slip, rate = (float(c) for c in x)
    cmd = -(k0 * (y - r) + k1 * psi + k2 * slip + k3 * rate)
    side_cmd = 1 if cmd > dmax else -1 if cmd < -dmax else 0
    front = kc * ((cmd if side_cmd == 0 else side_cmd * dmax) - slip - model.a_over_v * rate)
    rear = kc * (model.b_over_v * rate - slip)
    return (side_cmd, 1 if front > f_max else -1 if front < -f_max else 0,
            1 if rear > r_max else -1 if rear < -r_max else 0)


@dataclass(frozen=True, slots=True)
class _RegionStep:
    """One step of :func:`_rk4_scalar` while all its stages stay in one saturation region (private).

    In a region (which of the steering command and the two axle forces are clipped, and to
    which side) the saturated plant is affine, so the sub-stepped RK4 of a step is an affine
    map of the step's inputs :math:`a = (x_k, r_k, r_{k+1}, w_k, 1)` (11 entries):
    :math:`x_{k+1} = \\phi x_k + \\gamma a_{4:}`, and :data:`_STRETCH` steps in a row are one
    linear map ``stretch`` (4 S, 4 + 7 S) from :math:`x_k` and the steps' ``a_{4:}`` to
    :math:`x_{k+1}, \\ldots, x_{k+S}` (block lower triangular: the first m rows need only the
    first m steps' inputs). Whether a step is integrated on the plant at all and whether it
    stays in the region are linear tests of :math:`a` too, the columns of ``tests_t`` (11 rows)
    against ``limits``: first, each with its negation, the steering command and the two axle
    forces of the step's linear trial at its start, middle and end (:meth:`_StepModel.trial`;
    the step is integrated here when one exceeds its limit); then, at every RK4 stage, the
    unclipped command and axle forces (the front one from the region's command): ``n_free``
    rows (each with its negation) that stay within their limits in the region, then the
    clipped ones multiplied by the region's side, which lie beyond theirs.
    """

    phi: np.ndarray
    gamma: np.ndarray
    tests_t: np.ndarray
    limits: np.ndarray
    n_free: int
    saturating: bool
    stretch: np.ndarray

    def check(self, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For the steps with the inputs ``inputs`` (m, 11): whether the linear trial exceeds a limit, and
        whether every RK4 stage stays in the region; two (m,) masks."""
        within = inputs @ self.tests_t <= self.limits                  # (m, rows)
        end = 18 + self.n_free
        return ~within[:, :18].all(axis=1), within[:, 18:end].all(axis=1) & ~within[:, end:].any(axis=1)


@lru_cache(maxsize=512)
def _region_step(key: tuple[LateralTracker, float, float, float, float], region: tuple[int, int, int]) -> _RegionStep:
    """The :class:`_RegionStep` of the step model ``_step_model(*key)`` in ``region``.

    With the reference and its slope as states, :math:`\\zeta = (x, \\rho, \\dot\\rho, w, 1)`, the plant
    in the region is the linear system :math:`\\dot\\zeta = M\\zeta`, on which each RK4 stage of
    :func:`_rk4_scalar` is a matrix: :math:`S_1 = I`, :math:`S_2 = I + \\tfrac h2 M`,
    :math:`S_3 = I + \\tfrac h2 M S_2`, :math:`S_4 = I + h M S_3`, and a sub-step is
    :math:`T = I + \\tfrac h6 M (S_1 + 2 S_2 + 2 S_3 + S_4)`; stage s of sub-step i is
    :math:`S_s T^i \\zeta_0` and the step :math:`T^n \\zeta_0`.
    """
    model = _step_model(*key)
    v, mass_v, inertia, kc, a, b, dmax, f_max, r_max = model.plant
    gain = np.array(model.gain_tuple)
    a_v, b_v = model.a_over_v, model.b_over_v
    side_cmd, side_front, side_rear = region
    e = np.eye(11)                          # rows over zeta = (y, psi, slip, rate, rho, rho', w0..w3, 1)
    z, ref, const = e[:4], e[4], e[10]
    cmd_free = -(gain @ z) + gain[0] * ref
    cmd = cmd_free if side_cmd == 0 else side_cmd * dmax * const
    front_free = kc * (cmd - z[2] - a_v * z[3])
    front = front_free if side_front == 0 else side_front * f_max * const
    rear_free = kc * (b_v * z[3] - z[2])
    rear = rear_free if side_rear == 0 else side_rear * r_max * const
    M = np.zeros((11, 11))
    M[:4] = [v * (z[1] + z[2]) + e[6], z[3] + e[7], (front + rear) / mass_v - z[3] + e[8],
             (a * front - b * rear) / inertia + e[9]]
    M[4, 5] = 1.0                           # the reference's slope; the slope, w and 1 are constant
    dt = model.disc.dt_s
    h = dt / model.sub_steps
    eye = np.eye(11)
    s2 = eye + 0.5 * h * M
    s3 = eye + 0.5 * h * M @ s2
    s4 = eye + h * M @ s3
    sub = eye + h / 6.0 * M @ (eye + 2.0 * s2 + 2.0 * s3 + s4)
    to_zeta = np.zeros((11, 11))            # (x, r0, r1, w, 1) -> zeta
    to_zeta[:4, :4] = np.eye(4)
    to_zeta[4, 4], to_zeta[5, 4], to_zeta[5, 5] = 1.0, -1.0 / dt, 1.0 / dt
    to_zeta[6:, 6:] = np.eye(5)
    powers = [to_zeta]
    for _ in range(model.sub_steps):
        powers.append(sub @ powers[-1])
    quantities = np.array([cmd_free, front_free, rear_free])                          # (3, 11) over zeta
    stage_of = np.array([quantities @ stage for stage in (eye, s2, s3, s4)])           # (4, 3, 11)
    stage_rows = (stage_of[None] @ np.array(powers[:-1])[:, None]).reshape(-1, 11)     # (sub * 12, 11)
    stages = 4 * model.sub_steps
    side = np.tile(np.array(region, dtype=float), stages)
    limit = np.tile(np.array([dmax, f_max, r_max]), stages)
    free, clipped = side == 0.0, side != 0.0
    trial = _trial_rows(model)
    tests_t = np.ascontiguousarray(np.vstack([trial, -trial, stage_rows[free], -stage_rows[free],
                                              side[clipped, None] * stage_rows[clipped]]).T)
    limits = np.concatenate([np.tile(model.limits, 6), limit[free], limit[free], limit[clipped]])
    step = powers[-1][:4]                   # x_{k+1} over the inputs
    phi, gamma = step[:, :4].copy(), step[:, 4:].copy()
    out = (phi, gamma, tests_t, limits, 2 * int(free.sum()), region != _FREE, _stretch_map(phi, gamma))
    for array in (phi, gamma, tests_t, limits, out[-1]):
        array.setflags(write=False)
    return _RegionStep(*out)


def _stretch_map(phi: np.ndarray, gamma: np.ndarray, steps: int = _STRETCH) -> np.ndarray:
    """(4 S, 4 + 7 S): :math:`x_1 .. x_S` of :math:`x_{i+1} = \\phi x_i + \\gamma u_i` from
    :math:`(x_0, u_0, .., u_{S-1})` (block lower triangular)."""
    powers = np.empty((steps + 1, 4, 4))
    powers[0] = np.eye(4)
    for i in range(steps):
        powers[i + 1] = phi @ powers[i]
    row, col = np.arange(steps)[:, None], np.arange(steps)[None, :]
    blocks = np.where((col <= row)[..., None, None], (powers[:steps] @ gamma)[np.maximum(row - col, 0)], 0.0)  # (S, S, 4, 7)
    return np.hstack([powers[1:].reshape(4 * steps, 4), blocks.transpose(0, 2, 1, 3).reshape(4 * steps, 7 * steps)])


def _trial_rows(model: _StepModel) -> np.ndarray:
    """(9, 11): :meth:`_StepModel.trial`'s command and axle forces at a step's start, middle and end as rows
    over the step's inputs :math:`(x_k, r_k, r_{k+1}, w_k, 1)` (the order of :class:`_RegionStep`)."""
    d, (phi_h, g0_h, g1_h, gw_h), rows, ref = model.disc, model.half, model.rows, model.ref
    zero = np.zeros((3, 1))
    start = np.hstack([rows, ref[:, None], zero, np.zeros((3, 4)), zero])
    middle = np.hstack([rows @ phi_h, (rows @ g0_h + 0.5 * ref)[:, None], (rows @ g1_h + 0.5 * ref)[:, None],
                        rows @ gw_h, zero])
    end = np.hstack([rows @ d.phi, (rows @ d.gamma_ref0)[:, None], (rows @ d.gamma_ref1 + ref)[:, None],
                     rows @ d.gamma_w, zero])
    return np.vstack([start, middle, end])


def _doublings(phi: np.ndarray, levels: int = 13) -> tuple[np.ndarray, ...]:
    """:math:`\\Phi^{2^d}` for d = 0 .. levels - 1 (read-only), as :func:`_affine_run` needs them."""
    out = [np.array(phi, dtype=float)]
    for _ in range(levels - 1):
        out.append(out[-1] @ out[-1])
    for array in out:
        array.setflags(write=False)
    return tuple(out)


def _affine_run(doublings: tuple[np.ndarray, ...], x0: np.ndarray, forcing: np.ndarray) -> np.ndarray:
    """:math:`x_1 .. x_m` of :math:`x_{j+1} = \\Phi x_j + f_j` from ``x0`` (..., 4); ``forcing`` (..., m, 4).

    A parallel prefix scan over the steps (Hillis-Steele): after round d every entry holds
    the sum of its last :math:`2^{d+1}` forcing terms, each propagated by the matching power
    of :math:`\\Phi`, so ``ceil(log2 m)`` vectorised rounds replace m sequential steps.
    ``doublings`` are :math:`\\Phi^{2^d}` (:func:`_doublings`); more are squared on if needed.
    """
    y = np.array(forcing, dtype=float)
    m = y.shape[-2]
    if m == 0:
        return y
    y[..., 0, :] += x0 @ doublings[0].T
    powers = list(doublings)
    span, d = 1, 0
    while span < m:
        if d == len(powers):
            powers.append(powers[-1] @ powers[-1])
        y[..., span:, :] += y[..., :-span, :] @ powers[d].T
        span, d = 2 * span, d + 1
    return y


def _rk4_scalar(model: _StepModel, x0: np.ndarray, r0: float, r1: float, w: np.ndarray | None,
                dt: float) -> tuple[list[float], bool]:
    """One step of the saturated plant for a single run, RK4 on Python floats (fast for one state)."""
    v, mass_v, inertia, kc, a, b, dmax, f_max, r_max = model.plant
    k0, k1, k2, k3 = model.gain_tuple
    a_v, b_v = model.a_over_v, model.b_over_v
    w0, w1, w2, w3 = (0.0, 0.0, 0.0, 0.0) if w is None else (float(c) for c in w)
    slope = (r1 - r0) / dt
    h = dt / model.sub_steps
    y, psi, slip, rate = (float(c) for c in x0)
    active = False

    def rhs(y: float, psi: float, slip: float, rate: float, ref: float) -> tuple[float, float, float, float, bool]:
        cmd = -(k0 * (y - ref) + k1 * psi + k2 * slip + k3 * rate)
        hit = cmd > dmax or cmd < -dmax
        if hit:
            cmd = dmax if cmd > 0.0 else -dmax
        front = kc * (cmd - slip - a_v * rate)
        if front > f_max or front < -f_max:
            front, hit = (f_max if front > 0.0 else -f_max), True
        rear = kc * (b_v * rate - slip)
        if rear > r_max or rear < -r_max:
            rear, hit = (r_max if rear > 0.0 else -r_max), True
        return (v * (psi + slip) + w0, rate + w1, (front + rear) / mass_v - rate + w2,
                (a * front - b * rear) / inertia + w3, hit)

    half, sixth = 0.5 * h, h / 6.0
    for i in range(model.sub_steps):
        ref0 = r0 + slope * (i * h)
        ref_m = ref0 + slope * half
        ref1 = ref0 + slope * h
        a1, a2, a3, a4, h1 = rhs(y, psi, slip, rate, ref0)
        b1, b2, b3, b4, h2 = rhs(y + half * a1, psi + half * a2, slip + half * a3, rate + half * a4, ref_m)
        c1, c2, c3, c4, h3 = rhs(y + half * b1, psi + half * b2, slip + half * b3, rate + half * b4, ref_m)
        d1, d2, d3, d4, h4 = rhs(y + h * c1, psi + h * c2, slip + h * c3, rate + h * c4, ref1)
        y += sixth * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
        psi += sixth * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        slip += sixth * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
        rate += sixth * (a4 + 2.0 * b4 + 2.0 * c4 + d4)
        active = active or h1 or h2 or h3 or h4
    return [y, psi, slip, rate], active


def _rk4_batch(model: _StepModel, x: np.ndarray, r0: float, r1: float, w: np.ndarray | None,
               dt: float) -> tuple[np.ndarray, np.ndarray]:
    """One step of the saturated plant for many runs (rows of ``x``), RK4 vectorised over runs."""
    v, mass_v, inertia, kc, a, b, dmax, f_max, r_max = model.plant
    gain = model.disc.gain[0]
    a_v, b_v = model.a_over_v, model.b_over_v
    slope = (r1 - r0) / dt
    h = dt / model.sub_steps
    active = np.zeros(x.shape[0], dtype=bool)

    def rhs(z: np.ndarray, ref: float) -> np.ndarray:
        cmd = gain[0] * ref - z @ gain
        front = kc * (np.clip(cmd, -dmax, dmax) - z[:, 2] - a_v * z[:, 3])
        rear = kc * (b_v * z[:, 3] - z[:, 2])
        active[:] |= (np.abs(cmd) > dmax) | (np.abs(front) > f_max) | (np.abs(rear) > r_max)
        front = np.clip(front, -f_max, f_max)
        rear = np.clip(rear, -r_max, r_max)
        dz = np.empty_like(z)
        dz[:, 0] = v * (z[:, 1] + z[:, 2])
        dz[:, 1] = z[:, 3]
        dz[:, 2] = (front + rear) / mass_v - z[:, 3]
        dz[:, 3] = (a * front - b * rear) / inertia
        return dz if w is None else dz + w

    for i in range(model.sub_steps):
        ref0 = r0 + slope * (i * h)
        k1 = rhs(x, ref0)
        k2 = rhs(x + 0.5 * h * k1, ref0 + 0.5 * h * slope)
        k3 = rhs(x + 0.5 * h * k2, ref0 + 0.5 * h * slope)
        k4 = rhs(x + h * k3, ref0 + h * slope)
        x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x, active


def scheduled_speed(params: SingleTrackParams, speed_mps: float) -> float:
    """The gain table's speed [m/s] for ``speed_mps``: the nearest multiple of
    :data:`SPEED_QUANTUM_MPS` inside the model's speed range."""
    v = round(float(speed_mps) / SPEED_QUANTUM_MPS) * SPEED_QUANTUM_MPS
    return float(min(max(v, params.min_speed_mps), params.max_speed_mps))


