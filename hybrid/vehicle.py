r"""Vehicle models: the single-track lateral model of eq. (46) and two longitudinal models.

Lateral (Example 1, eq. (46)). With state :math:`x = [Y, \Psi, \alpha_T, \dot\Psi]^\top`
(lateral position [m], yaw [rad], side-slip [rad], yaw rate [rad/s]), steering input
:math:`\delta` [rad], speed :math:`v` [m/s], mass :math:`m`, yaw inertia :math:`I`,
cornering stiffness :math:`K` (front and rear alike) and axle distances :math:`a` (front)
and :math:`b` (rear) from the centre of gravity, eq. (46) is the standard linear bicycle model

.. math::

    \dot Y = v \Psi + v \alpha_T, \qquad \dot\Psi = \dot\Psi,

    \dot\alpha_T = -\frac{2K}{m v}\alpha_T + \Big(\frac{K (b - a)}{m v^2} - 1\Big)\dot\Psi
                   + \frac{K}{m v}\delta,

    \ddot\Psi = \frac{K (b - a)}{I}\alpha_T - \frac{K (a^2 + b^2)}{I v}\dot\Psi + \frac{K a}{I}\delta .

The paper's numbers 1.6154 and 0.2692 are :math:`a` and :math:`b - a` with
:math:`a + b = 3.5` m (the ego length).

Eq. (46) is the small-angle, linear-tyre case of a physical single-track plant
(:func:`single_track_forces`): each axle's lateral force is the cornering stiffness times its
slip angle, :math:`F_f = K(\delta - \alpha_T - a\dot\Psi/v)`,
:math:`F_r = K(-\alpha_T + b\dot\Psi/v)`, and
:math:`m v(\dot\alpha_T + \dot\Psi) = F_f + F_r`, :math:`I\ddot\Psi = a F_f - b F_r`,
:math:`\dot Y = v(\Psi + \alpha_T)`; substituting gives exactly eq. (46)'s A and B. The
simulated vehicle adds two limits eq. (46) does not have: the road-wheel angle
:math:`|\delta| \le \delta_{max}` and each axle's friction circle
:math:`|F| \le \sqrt{(\mu F_z)^2 - F_x^2}` (static loads, braking force shared in proportion
to load). Longitudinally, Example 1 drives at constant speed,
:math:`X(t) = X_0 + v t`. Example 2 uses Althoff's longitudinal model (:class:`Example2Longitudinal`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import numpy.typing as npt

from hybrid._checks import array_of, finite, non_negative, positive
from hybrid.errors import HybridConfigError

__all__ = [
    "GRAVITY_MPS2",
    "EGO_LENGTH_M",
    "EGO_WIDTH_M",
    "SingleTrackParams",
    "VehicleState",
    "TABLE_II_INITIAL_STATE",
    "single_track_matrices",
    "single_track_forces",
    "ConstantSpeedLongitudinal",
    "Example2Longitudinal",
    "LongitudinalTrajectory",
]

GRAVITY_MPS2 = 9.81
"""Standard gravity [m/s^2], used for the friction limit :math:`\\mu g`."""

EGO_LENGTH_M = 3.5
"""Example 1's ego body length [m] (Section V: 2 m x 3.5 m; also a + b of eq. (46))."""
EGO_WIDTH_M = 2.0
"""Example 1's ego body width [m] (Section V)."""


@dataclass(frozen=True, slots=True)
class SingleTrackParams:
    """Parameters of the single-track model, eq. (46); defaults are the paper's Table II.

    Parameters
    ----------
    mass_kg : float
        Total mass :math:`m_T` [kg] (Table II: 1300).
    inertia_kgm2 : float
        Yaw moment of inertia :math:`I_T` [kg m^2] (Table II: 1e4).
    cornering_stiffness_npr : float
        Tyre cornering stiffness :math:`K` [N/rad], front and rear (Table II: 91090).
    front_axle_m, rear_axle_m : float
        Distances :math:`a`, :math:`b` [m] from the centre of gravity to the front and rear
        axle (1.6154 and 1.8846: eq. (46)'s 1.6154 and 0.2692 = b - a).
    friction_mu : float
        Tyre-road friction coefficient :math:`\\mu` (Table II: 0.8); the lateral acceleration
        limit is :math:`\\mu g`.
    min_speed_mps, max_speed_mps : float
        Speed range [m/s] in which the linear model is used. Below a few m/s the
        :math:`1/v` terms make the model meaningless; the range is what the LQR design is
        tested over.
    max_steering_rad : float
        Road-wheel steering limit :math:`\\delta_{max}` [rad], > 0 (default 0.5 rad, about
        29 degrees, a typical passenger-car road-wheel lock). The paper gives no steering
        limit; this one is ours. The simulated plant clips the commanded steering to
        :math:`[-\\delta_{max}, \\delta_{max}]`; the LQR design (eq. (46)) ignores it.
    """

    mass_kg: float = 1300.0
    inertia_kgm2: float = 1.0e4
    cornering_stiffness_npr: float = 91090.0
    front_axle_m: float = 1.6154
    rear_axle_m: float = 1.8846
    friction_mu: float = 0.8
    min_speed_mps: float = 2.0
    max_speed_mps: float = 40.0
    max_steering_rad: float = 0.5

    def __post_init__(self) -> None:
        for name in ("mass_kg", "inertia_kgm2", "cornering_stiffness_npr", "front_axle_m",
                     "rear_axle_m", "friction_mu", "min_speed_mps", "max_speed_mps", "max_steering_rad"):
            object.__setattr__(self, name, positive(name, getattr(self, name)))
        if self.max_speed_mps <= self.min_speed_mps:
            raise HybridConfigError("max_speed_mps", self.max_speed_mps, f"> min_speed_mps = {self.min_speed_mps}")

    @property
    def max_lateral_accel_mps2(self) -> float:
        """Friction limit :math:`\\mu g` [m/s^2] on the lateral acceleration."""
        return self.friction_mu * GRAVITY_MPS2

    @property
    def axle_loads_n(self) -> tuple[float, float]:
        """Static vertical loads :math:`(F_{z,f}, F_{z,r}) = (m g b, m g a) / (a + b)` [N]."""
        weight = self.mass_kg * GRAVITY_MPS2
        wheelbase = self.front_axle_m + self.rear_axle_m
        return weight * self.rear_axle_m / wheelbase, weight * self.front_axle_m / wheelbase

    def lateral_force_limits_n(self, decel_mps2: float = 0.0) -> tuple[float, float]:
        """Largest lateral force [N] the front and rear axle can carry while braking at ``decel_mps2``.

        Each axle's friction circle is :math:`\\sqrt{F_x^2 + F_y^2} \\le \\mu F_z` with its
        static load :math:`F_z` (:attr:`axle_loads_n`); the braking force is shared in
        proportion to the load, :math:`F_x = m d\\, F_z / (m g)`, so the lateral limit is
        :math:`F_z\\sqrt{\\mu^2 - (d/g)^2}` (0 when :math:`d \\ge \\mu g`).

        Parameters
        ----------
        decel_mps2 : float
            Braking deceleration :math:`d` [m/s^2], >= 0 (0: constant speed).
        """
        decel = non_negative("decel_mps2", decel_mps2)
        share = float(np.sqrt(max(self.friction_mu**2 - (decel / GRAVITY_MPS2) ** 2, 0.0)))
        front, rear = self.axle_loads_n
        return front * share, rear * share

    def check_speed(self, speed_mps: float, field_name: str = "speed_mps") -> float:
        """Return ``speed_mps`` as a float, or raise if it is not in the model's speed range."""
        speed = positive(field_name, speed_mps)
        if not self.min_speed_mps <= speed <= self.max_speed_mps:
            raise HybridConfigError(
                field_name, speed_mps, f"a speed in [{self.min_speed_mps}, {self.max_speed_mps}] m/s"
            )
        return speed


def single_track_matrices(params: SingleTrackParams, speed_mps: float) -> tuple[np.ndarray, np.ndarray]:
    """State and input matrices of the single-track model, eq. (46), at one speed.

    Parameters
    ----------
    params : SingleTrackParams
        Vehicle parameters.
    speed_mps : float
        Longitudinal speed :math:`v` [m/s], inside ``params``' speed range.

    Returns
    -------
    A : ndarray, shape (4, 4)
        State matrix for :math:`x = [Y, \\Psi, \\alpha_T, \\dot\\Psi]`.
    B : ndarray, shape (4, 1)
        Input matrix for the steering angle :math:`\\delta` [rad].

    Raises
    ------
    HybridConfigError
        If ``speed_mps`` is not positive or outside the speed range.
    """
    v = params.check_speed(speed_mps)
    m, inertia, k = params.mass_kg, params.inertia_kgm2, params.cornering_stiffness_npr
    a, b = params.front_axle_m, params.rear_axle_m
    A = np.array([
        [0.0, v, v, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [0.0, 0.0, -2.0 * k / (m * v), k * (b - a) / (m * v * v) - 1.0],
        [0.0, 0.0, k * (b - a) / inertia, -k * (a * a + b * b) / (inertia * v)],
    ])
    B = np.array([[0.0], [0.0], [k / (m * v)], [k * a / inertia]])
    return A, B


def single_track_forces(
    params: SingleTrackParams,
    speed_mps: float,
    lateral: np.ndarray,
    steering_rad: np.ndarray | float,
    decel_mps2: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Applied steering and axle lateral forces of the saturated single-track plant (vectorised).

    The commanded steering is clipped to :math:`\\pm\\delta_{max}`; each axle's linear tyre
    force :math:`K \\cdot` slip (front slip :math:`\\delta - \\alpha_T - a\\dot\\Psi/v`, rear slip
    :math:`-\\alpha_T + b\\dot\\Psi/v`) is clipped to its friction limit
    (:meth:`SingleTrackParams.lateral_force_limits_n`). The plant is then
    :math:`m v(\\dot\\alpha_T + \\dot\\Psi) = F_f + F_r`, :math:`I\\ddot\\Psi = a F_f - b F_r`,
    :math:`\\dot Y = v(\\Psi + \\alpha_T)`; without active limits this is eq. (46).

    Parameters
    ----------
    params : SingleTrackParams
        Vehicle parameters.
    speed_mps : float
        Speed :math:`v` [m/s], inside the model's range.
    lateral : array_like, shape (..., 4)
        :math:`[Y, \\Psi, \\alpha_T, \\dot\\Psi]` [m, rad, rad, rad/s].
    steering_rad : array_like, shape (...)
        Commanded steering [rad].
    decel_mps2 : float
        Braking deceleration [m/s^2], >= 0.

    Returns
    -------
    steering_rad : ndarray, shape (...)
        Applied (clipped) steering [rad].
    front_n, rear_n : ndarray, shape (...)
        Axle lateral forces [N] after the friction limit; their sum over the mass is the
        lateral acceleration [m/s^2].
    """
    v = params.check_speed(speed_mps)
    x = np.asarray(lateral, dtype=float)
    limit = params.max_steering_rad
    delta = np.clip(np.asarray(steering_rad, dtype=float), -limit, limit)
    front_max, rear_max = params.lateral_force_limits_n(decel_mps2)
    k = params.cornering_stiffness_npr
    front = k * (delta - x[..., 2] - params.front_axle_m * x[..., 3] / v)
    rear = k * (-x[..., 2] + params.rear_axle_m * x[..., 3] / v)
    return delta, np.clip(front, -front_max, front_max), np.clip(rear, -rear_max, rear_max)


@dataclass(frozen=True, slots=True)
class VehicleState:
    """State of the ego vehicle, :math:`S_a = [X, Y, \\Psi, \\alpha_T, \\dot\\Psi]` plus its speed.

    Parameters
    ----------
    x_m, y_m : float
        Longitudinal and lateral position [m] of the centre of gravity (the observable
        state :math:`S_o = \\{X, Y\\}`).
    yaw_rad, sideslip_rad : float
        Yaw :math:`\\Psi` and side-slip :math:`\\alpha_T` [rad].
    yaw_rate_radps : float
        Yaw rate :math:`\\dot\\Psi` [rad/s].
    speed_mps : float
        Longitudinal speed :math:`v` [m/s], > 0.
    """

    x_m: float
    y_m: float
    yaw_rad: float
    sideslip_rad: float
    yaw_rate_radps: float
    speed_mps: float

    def __post_init__(self) -> None:
        for name in ("x_m", "y_m", "yaw_rad", "sideslip_rad", "yaw_rate_radps"):
            object.__setattr__(self, name, finite(name, getattr(self, name)))
        object.__setattr__(self, "speed_mps", positive("speed_mps", self.speed_mps))

    @property
    def lateral(self) -> np.ndarray:
        """The lateral state :math:`[Y, \\Psi, \\alpha_T, \\dot\\Psi]` of eq. (46), shape (4,)."""
        return np.array([self.y_m, self.yaw_rad, self.sideslip_rad, self.yaw_rate_radps])

    @classmethod
    def from_lateral(cls, x_m: float, lateral: np.ndarray, speed_mps: float) -> VehicleState:
        """Build a state from ``x_m``, a lateral vector ``[Y, Psi, alpha_T, Psi_dot]`` and the speed."""
        y, yaw, slip, rate = (float(c) for c in lateral)
        return cls(x_m=x_m, y_m=y, yaw_rad=yaw, sideslip_rad=slip, yaw_rate_radps=rate, speed_mps=speed_mps)


TABLE_II_INITIAL_STATE = VehicleState(
    x_m=0.0, y_m=1.0, yaw_rad=0.0, sideslip_rad=-0.2, yaw_rate_radps=0.7, speed_mps=16.75
)
"""Example 1's initial ego state: position (0, 1) m, Table II's alpha_T0 = -0.2 rad,
Psi_dot0 = 0.7 rad/s and v0 = 16.75 m/s (the paper gives no initial yaw: 0)."""


@dataclass(frozen=True, slots=True)
class ConstantSpeedLongitudinal:
    """Example 1's longitudinal motion :math:`X(t) = X_0 + v t`, :math:`\\dot v = 0`.

    Parameters
    ----------
    x0_m : float
        Initial position :math:`X_0` [m].
    speed_mps : float
        Constant speed :math:`v` [m/s], > 0.
    """

    x0_m: float
    speed_mps: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "x0_m", finite("x0_m", self.x0_m))
        object.__setattr__(self, "speed_mps", positive("speed_mps", self.speed_mps))

    def position_m(self, time_s: npt.ArrayLike) -> np.ndarray:
        """Position :math:`X_0 + v t` [m] at ``time_s`` [s]."""
        return self.x0_m + self.speed_mps * np.asarray(time_s, dtype=float)


@dataclass(frozen=True, slots=True)
class LongitudinalTrajectory:
    """Samples of an Example 2 longitudinal run (see :meth:`Example2Longitudinal.simulate`).

    ``time_s``, ``s_m``, ``speed_mps`` have length N + 1; ``input_applied``,
    ``tangential_accel_mps2`` (at each step's start), ``normal_accel_mps2`` and
    ``within_friction_circle`` (both at each step's start) have length N.
    """

    time_s: np.ndarray
    s_m: np.ndarray
    speed_mps: np.ndarray
    input_applied: np.ndarray
    tangential_accel_mps2: np.ndarray
    normal_accel_mps2: np.ndarray
    within_friction_circle: np.ndarray


@dataclass(frozen=True, slots=True)
class Example2Longitudinal:
    r"""Example 2's longitudinal model (Althoff et al. 2009) with its friction-circle bound.

    .. math::

        \dot s = v, \qquad
        \dot v = \begin{cases} c\,(1 - (v / v_{max})^2)\, u, & u > 0 \\
                               c\, u, & u \le 0,\ v > 0 \\
                               0, & u \le 0,\ v \le 0 \end{cases}
        \qquad \sqrt{a_N^2 + a_T^2} \le a_{max},\quad a_N = v^2 / \rho(s),\ a_T = \dot v,

    with input :math:`u \in [-1, 1]`, :math:`c = 5` m/s^2, :math:`v_{max} = 20` m/s,
    :math:`a_{max} = 5` m/s^2. Reading of the paper's third case: standstill absorbs braking
    (the speed never turns negative); a positive input still accelerates from rest.

    Parameters
    ----------
    accel_gain_mps2 : float
        :math:`c` [m/s^2].
    speed_cap_mps : float
        :math:`v_{max}` [m/s]; speeds start in :math:`[0, v_{max}]` and stay there.
    accel_bound_mps2 : float
        :math:`a_{max}` [m/s^2], the radius of the friction circle.
    """

    accel_gain_mps2: float = 5.0
    speed_cap_mps: float = 20.0
    accel_bound_mps2: float = 5.0

    def __post_init__(self) -> None:
        for name in ("accel_gain_mps2", "speed_cap_mps", "accel_bound_mps2"):
            object.__setattr__(self, name, positive(name, getattr(self, name)))

    def accel_mps2(self, speed_mps: npt.ArrayLike, u: npt.ArrayLike) -> np.ndarray:
        """Tangential acceleration :math:`a_T = \\dot v` [m/s^2] for speed and input (vectorised)."""
        v = np.asarray(speed_mps, dtype=float)
        u = np.asarray(u, dtype=float)
        drive = self.accel_gain_mps2 * (1.0 - (v / self.speed_cap_mps) ** 2) * u
        brake = np.where(v > 0.0, self.accel_gain_mps2 * u, 0.0)
        return np.where(u > 0.0, drive, brake)

    def tangential_limit_mps2(self, speed_mps: np.ndarray | float, radius_m: np.ndarray | float) -> np.ndarray:
        """Largest :math:`|a_T|` [m/s^2] the friction circle leaves at speed and curve radius.

        :math:`\\sqrt{\\max(a_{max}^2 - (v^2/\\rho)^2, 0)}`; ``radius_m = inf`` is a straight road.
        """
        a_n = np.asarray(speed_mps, dtype=float) ** 2 / np.asarray(radius_m, dtype=float)
        return np.sqrt(np.maximum(self.accel_bound_mps2**2 - a_n**2, 0.0))

    def simulate(
        self,
        s0_m: float,
        v0_mps: float,
        inputs: np.ndarray,
        dt_s: float,
        radius_m: Callable[[float], float] | None = None,
    ) -> LongitudinalTrajectory:
        """Integrate the model exactly under piecewise-constant inputs, saturated to the friction circle.

        At each step's start the input is cut so that :math:`|a_T| \\le \\sqrt{a_{max}^2 - a_N^2}`
        there (for :math:`u > 0`, :math:`a_T` only falls during the step). The step is then
        solved in closed form: for :math:`u > 0`,
        :math:`v(t) = v_{max}\\tanh(c u t / v_{max} + \\operatorname{artanh}(v_0 / v_{max}))`;
        for :math:`u \\le 0`, :math:`v(t) = \\max(v_0 + c u t, 0)`.

        Parameters
        ----------
        s0_m : float
            Initial path coordinate [m].
        v0_mps : float
            Initial speed [m/s], in :math:`[0, v_{max}]`.
        inputs : array_like, shape (N,)
            Requested inputs :math:`u_k \\in [-1, 1]`, held over ``[k dt, (k+1) dt)``.
        dt_s : float
            Step [s], > 0.
        radius_m : callable, optional
            :math:`\\rho(s)` [m], > 0; ``None`` is a straight road (no normal acceleration).

        Returns
        -------
        LongitudinalTrajectory
            Samples, applied inputs and the friction-circle check at every step start.
        """
        dt = positive("dt_s", dt_s)
        s = finite("s0_m", s0_m)
        v = non_negative("v0_mps", v0_mps)
        if v > self.speed_cap_mps:
            raise HybridConfigError("v0_mps", v0_mps, f"a speed in [0, {self.speed_cap_mps}] m/s")
        u_req = array_of("inputs", inputs, (None,))
        if np.any(np.abs(u_req) > 1.0):
            raise HybridConfigError("inputs", inputs, "inputs in [-1, 1]")
        n = u_req.size
        s_out, v_out = np.empty(n + 1), np.empty(n + 1)
        u_out, a_t, a_n, ok = np.empty(n), np.empty(n), np.empty(n), np.empty(n, dtype=bool)
        s_out[0], v_out[0] = s, v
        c, cap = self.accel_gain_mps2, self.speed_cap_mps
        for k in range(n):
            rho = np.inf if radius_m is None else positive("radius_m", radius_m(s))
            a_n[k] = v * v / rho
            limit = float(self.tangential_limit_mps2(v, rho))
            u = float(u_req[k])
            gain = c * (1.0 - (v / cap) ** 2) if u > 0.0 else c
            if gain * abs(u) > limit:
                u = np.copysign(limit / gain, u) if gain > 0.0 else 0.0
            u_out[k] = u
            a_t[k] = float(self.accel_mps2(v, u))
            ok[k] = np.hypot(a_n[k], a_t[k]) <= self.accel_bound_mps2 * (1.0 + 1e-12)
            s, v = self._step(s, v, u, dt)
            s_out[k + 1], v_out[k + 1] = s, v
        time = dt * np.arange(n + 1)
        return LongitudinalTrajectory(time, s_out, v_out, u_out, a_t, a_n, ok)

    def _step(self, s: float, v: float, u: float, dt: float) -> tuple[float, float]:
        c, cap = self.accel_gain_mps2, self.speed_cap_mps
        if u > 0.0:
            rate = c * u / cap
            start = np.arctanh(min(v / cap, 1.0 - 1e-15))
            end = rate * dt + start
            return s + cap / rate * (_log_cosh(end) - _log_cosh(start)), cap * float(np.tanh(end))
        decel = -c * u
        if decel == 0.0 or v <= 0.0:
            return s + v * dt, v
        t_stop = min(dt, v / decel)
        return s + v * t_stop - 0.5 * decel * t_stop**2, max(v - decel * dt, 0.0)


def _log_cosh(y: float) -> float:
    """:math:`\\ln\\cosh y + \\ln 2`, without overflow (the constant cancels in differences)."""
    return float(np.logaddexp(y, -y))
