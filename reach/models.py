"""Longitudinal dynamics of road users along their path, and their body dimensions.

Every model maps a constant normalised input ``u in [-1, 1]`` held over a time step to
the state ``(s, v)`` (position along the path [m], speed [m/s]) at later times.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from reach._validate import check_positive
from reach.errors import ReachConfigError
from reach.path import Path

__all__ = ["LongitudinalModel", "AlthoffLongitudinalModel", "Example2EgoModel", "Body"]

FloatArray = NDArray[np.float64]


@runtime_checkable
class LongitudinalModel(Protocol):
    """Interface of a longitudinal model.

    Attributes
    ----------
    exact_monotone : bool
        True when :meth:`trajectory` is the exact solution and is monotone (non-decreasing)
        in ``s0``, ``v0`` and ``u``; required by the over-approximative matrices.
    """

    exact_monotone: ClassVar[bool]

    def accel_mps2(self, speed_mps: ArrayLike, u: ArrayLike, radius_m: ArrayLike | None = None) -> FloatArray:
        """Tangential acceleration ``dv/dt`` [m/s^2]."""
        ...

    def depends_on_position(self, path: Path | None) -> bool:
        """True when the dynamics vary along ``path`` (no translation invariance)."""
        ...

    def trajectory(
        self, s0_m: ArrayLike, v0_mps: ArrayLike, u: ArrayLike, times_s: ArrayLike, path: Path | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """States at ``times_s`` (sorted, >= 0) from ``(s0_m, v0_mps)`` under constant ``u``.

        Returns ``(s, v)`` of shape ``(len(times_s),) + broadcast shape``.
        """
        ...


@dataclass(frozen=True, slots=True)
class AlthoffLongitudinalModel:
    """Longitudinal model of Althoff et al. (2009) for cars and bicycles.

    .. math::

        \\dot s = v, \\qquad
        \\dot v = \\begin{cases}
            0 & v \\le 0,\\ u \\le 0 \\ \\text{or}\\ v \\ge v_{max},\\ u > 0 \\\\
            a_{max}\\, u & u \\le 0 \\ \\text{or}\\ v \\le v_{sw} \\\\
            a_{max} (v_{sw} / v)\\, u & \\text{otherwise (power-limited)}
        \\end{cases}

    :meth:`trajectory` is the exact piecewise solution (constant acceleration, then
    ``v^2`` growing linearly in time, then the speed cap), so no integration error enters
    the transition matrices; it is monotone in ``s0``, ``v0`` and ``u``.

    Parameters
    ----------
    accel_max_mps2 : float
        Maximal acceleration/deceleration magnitude [m/s^2].
    v_switch_mps : float
        Speed above which acceleration is power-limited [m/s].
    v_max_mps : float
        Speed cap [m/s].
    decel_max_mps2 : float, optional
        Gain of the braking input ``u < 0`` [m/s^2] (``dv/dt = decel_max u``); default
        ``accel_max_mps2``. CORA's bicycle brakes with 7 (:meth:`bicycle_cora`).
    """

    accel_max_mps2: float
    v_switch_mps: float
    v_max_mps: float = 20.0
    decel_max_mps2: float | None = None
    exact_monotone: ClassVar[bool] = True

    def __post_init__(self) -> None:
        check_positive("accel_max_mps2", self.accel_max_mps2)
        check_positive("v_switch_mps", self.v_switch_mps)
        check_positive("v_max_mps", self.v_max_mps)
        if self.decel_max_mps2 is not None:
            check_positive("decel_max_mps2", self.decel_max_mps2)

    @property
    def braking_gain_mps2(self) -> float:
        """``decel_max_mps2``, or ``accel_max_mps2`` when unset [m/s^2]."""
        return self.accel_max_mps2 if self.decel_max_mps2 is None else float(self.decel_max_mps2)

    @classmethod
    def car(cls) -> "AlthoffLongitudinalModel":
        """Car: 7 m/s^2, switching speed 7.32 m/s, cap 20 m/s (docs/scenarios.md)."""
        return cls(accel_max_mps2=7.0, v_switch_mps=7.32, v_max_mps=20.0)

    @classmethod
    def bicycle(cls) -> "AlthoffLongitudinalModel":
        """Bicycle: 2.5 m/s^2, switching speed 2.5 m/s, cap 20 m/s (the partition's bound)."""
        return cls(accel_max_mps2=2.5, v_switch_mps=2.5, v_max_mps=20.0)

    @classmethod
    def bicycle_cora(cls) -> "AlthoffLongitudinalModel":
        """CORA's bicycle (``initBicycle``): accelerates like :meth:`bicycle`, brakes with ``7 u`` m/s^2."""
        return cls(accel_max_mps2=2.5, v_switch_mps=2.5, v_max_mps=20.0, decel_max_mps2=7.0)

    def accel_mps2(self, speed_mps: ArrayLike, u: ArrayLike, radius_m: ArrayLike | None = None) -> FloatArray:
        """Acceleration ``dv/dt`` [m/s^2] at speed ``speed_mps`` under input ``u`` (radius unused)."""
        v = np.asarray(speed_mps, dtype=float)
        u_a = np.asarray(u, dtype=float)
        a, vs, vm = self.accel_max_mps2, self.v_switch_mps, self.v_max_mps
        power = a * vs * u_a / np.maximum(v, vs)
        positive = np.where(v >= vm, 0.0, np.where(v <= vs, a * u_a, power))
        negative = np.where(v <= 0.0, 0.0, self.braking_gain_mps2 * u_a)
        return np.where(u_a > 0.0, positive, negative)

    def depends_on_position(self, path: Path | None) -> bool:
        """Always False: the dynamics do not depend on ``s``."""
        return False

    def trajectory(
        self, s0_m: ArrayLike, v0_mps: ArrayLike, u: ArrayLike, times_s: ArrayLike, path: Path | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """Exact states at ``times_s`` under constant ``u``; see the class docstring."""
        s0, v0, u_a = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (s0_m, v0_mps, u)))
        t = np.asarray(times_s, dtype=float).reshape((-1,) + (1,) * s0.ndim)
        a, vm = self.accel_max_mps2, self.v_max_mps
        vs = min(self.v_switch_mps, vm)
        with np.errstate(over="ignore", divide="ignore"):  # tiny |u|: switching times become inf
            # braking or coasting (u <= 0): constant deceleration until standstill
            dec = self.braking_gain_mps2 * np.minimum(u_a, 0.0)
            t_stop = np.where(dec < 0.0, v0 / np.where(dec < 0.0, -dec, 1.0), np.inf)
            # accelerating (u > 0): constant acceleration to v_switch, then v^2 linear in t, then the cap
            up = np.maximum(u_a, 0.0)
            c1 = np.where(up > 0.0, a * up, 1.0)
            c2 = np.where(up > 0.0, a * self.v_switch_mps * up, 1.0)
            t1 = np.where(v0 < vs, (vs - v0) / c1, 0.0)
            v1 = np.maximum(v0, vs)
            t2 = np.maximum(vm**2 - v1**2, 0.0) / (2.0 * c2)
        tn = np.minimum(t, t_stop)
        v_neg = np.maximum(v0 + dec * tn, 0.0)
        s_neg = v0 * tn + 0.5 * dec * tn**2
        ta = np.minimum(t, t1)
        v_a = v0 + c1 * ta
        s_a = v0 * ta + 0.5 * c1 * ta**2
        tb = np.clip(t - t1, 0.0, t2)
        v_b = np.sqrt(v1**2 + 2.0 * c2 * tb)
        # (v_b^3 - v1^3) / (3 c2) without cancellation, using v_b^2 - v1^2 = 2 c2 tb
        s_b = 2.0 * tb * (v_b**2 + v_b * v1 + v1**2) / (3.0 * np.maximum(v_b + v1, 1e-300))
        tc = np.maximum(t - t1 - t2, 0.0)
        v_pos = np.where(t > t1, v_b, v_a)
        s_pos = s_a + np.where(t > t1, s_b + v_b * tc, 0.0)
        positive = up > 0.0
        return s0 + np.where(positive, s_pos, s_neg), np.where(positive, v_pos, v_neg)


@dataclass(frozen=True, slots=True)
class Example2EgoModel:
    """The ego's longitudinal model of the paper's Example 2 with its friction circle.

    .. math::

        \\dot s = v, \\qquad
        a_T = \\begin{cases}
            a_{max} (1 - (v / v_{ref})^2)\\, u & u > 0 \\\\
            a_{max}\\, u & u \\le 0 \\\\
            0 & v \\le 0
        \\end{cases}, \\qquad
        \\sqrt{a_N^2 + a_T^2} \\le a_{max}, \\quad a_N = v^2 / \\rho(s)

    The friction circle is enforced by clipping ``|a_T| <= sqrt(max(a_max^2 - a_N^2, 0))``.
    :meth:`trajectory` integrates with the classical Runge-Kutta scheme (step
    ``max_step_s``) because ``rho(s)`` depends on the position along the path.

    Parameters
    ----------
    accel_max_mps2 : float
        Bound of the total acceleration and gain of the input [m/s^2] (paper: 5).
    v_ref_mps : float
        Speed at which the driving force vanishes [m/s] (paper: 20).
    max_step_s : float
        Integration step [s].
    """

    accel_max_mps2: float = 5.0
    v_ref_mps: float = 20.0
    max_step_s: float = 0.01
    exact_monotone: ClassVar[bool] = False

    def __post_init__(self) -> None:
        check_positive("accel_max_mps2", self.accel_max_mps2)
        check_positive("v_ref_mps", self.v_ref_mps)
        check_positive("max_step_s", self.max_step_s)

    def accel_mps2(self, speed_mps: ArrayLike, u: ArrayLike, radius_m: ArrayLike | None = None) -> FloatArray:
        """Tangential acceleration [m/s^2] after the friction-circle limit at radius ``radius_m``."""
        v = np.asarray(speed_mps, dtype=float)
        u_a = np.asarray(u, dtype=float)
        a = self.accel_max_mps2
        raw = np.where(u_a > 0.0, a * (1.0 - (v / self.v_ref_mps) ** 2) * u_a, a * u_a)
        raw = np.where((v <= 0.0) & (u_a <= 0.0), 0.0, raw)
        rho = np.inf if radius_m is None else np.asarray(radius_m, dtype=float)
        a_n = v**2 / rho
        limit = np.sqrt(np.maximum(a**2 - a_n**2, 0.0))
        return np.clip(raw, -limit, limit)

    def depends_on_position(self, path: Path | None) -> bool:
        """True when ``path`` is curved (the friction circle then depends on ``s``)."""
        return path is not None and bool(np.any(path.curvature_1pm != 0.0))

    def trajectory(
        self, s0_m: ArrayLike, v0_mps: ArrayLike, u: ArrayLike, times_s: ArrayLike, path: Path | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """States at ``times_s`` by RK4 integration along ``path`` (straight if None)."""
        s, v, u_a = (np.array(x, dtype=float) for x in np.broadcast_arrays(*(np.asarray(y) for y in (s0_m, v0_mps, u))))
        times = np.asarray(times_s, dtype=float).ravel()
        if times.size and (times[0] < 0.0 or np.any(np.diff(times) < 0.0)):
            raise ReachConfigError("times_s", times_s, "sorted times >= 0")

        def rhs(s_now: FloatArray, v_now: FloatArray) -> tuple[FloatArray, FloatArray]:
            radius = None if path is None else path.radius_m(s_now)
            return v_now, self.accel_mps2(v_now, u_a, radius)

        out_s = np.empty((times.size,) + s.shape)
        out_v = np.empty((times.size,) + s.shape)
        t_now = 0.0
        for k, t_end in enumerate(times):
            n = int(np.ceil((t_end - t_now) / self.max_step_s - 1e-9))
            h = (t_end - t_now) / n if n > 0 else 0.0
            for _ in range(n):
                k1s, k1v = rhs(s, v)
                k2s, k2v = rhs(s + 0.5 * h * k1s, v + 0.5 * h * k1v)
                k3s, k3v = rhs(s + 0.5 * h * k2s, v + 0.5 * h * k2v)
                k4s, k4v = rhs(s + h * k3s, v + h * k3v)
                s = s + h / 6.0 * (k1s + 2 * k2s + 2 * k3s + k4s)
                v = np.maximum(v + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v), 0.0)
            t_now = t_end
            out_s[k], out_v[k] = s, v
        return out_s, out_v


@dataclass(frozen=True, slots=True)
class Body:
    """Rectangular body of a road user, centred on its reference point.

    Parameters
    ----------
    length_m : float
        Extent along the heading [m].
    width_m : float
        Extent across the heading [m].
    """

    length_m: float
    width_m: float

    def __post_init__(self) -> None:
        check_positive("length_m", self.length_m)
        check_positive("width_m", self.width_m)

    @property
    def half_diagonal_m(self) -> float:
        """Distance from the centre to a corner [m]."""
        return 0.5 * float(np.hypot(self.length_m, self.width_m))
