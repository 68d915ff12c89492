r"""Reference trajectories from planner waypoints, smooth and within the lateral-acceleration limit.

The planner returns waypoints :math:`(x_i, y_i)` (cell centres along the plan horizon). The
reference :math:`Y_p(x)` is a function of the longitudinal position, so it stays valid when
the speed changes (safety-mode braking). It holds :math:`y` between lateral moves; each
*move* is a maximal run of waypoint segments in which :math:`y` changes monotonically, and it
is a quintic smoothstep

.. math::

    Y_p(x) = y_s + (y_e - y_s)\,\sigma\!\Big(\frac{x - x_s}{L}\Big), \qquad
    \sigma(\xi) = 10\xi^3 - 15\xi^4 + 6\xi^5 \ \ (\xi \in [0, 1]),

which is :math:`C^2` with zero slope and curvature at both ends. At speed :math:`v` its peak
lateral acceleration is :math:`v^2 |y_e - y_s| \,\sigma''_{max} / L^2`,
:math:`\sigma''_{max} = 10/\sqrt 3`. A move keeps its start :math:`x_s` and gets the length
:math:`L = \max(x_e - x_s, L_{min})`, :math:`L_{min} = v\sqrt{\sigma''_{max}|y_e - y_s| / a_{lat}}`,
so the reference never exceeds :math:`a_{lat}`; a stretched move arrives later than its
waypoint (recorded in :attr:`LateralReference.arrival_delay_m`) and pushes later moves along.
One forward cell of the 11 x 39 grid (3.5 m) is far too short for a 2 m lane shift at
16.75 m/s (it would need ~260 m/s^2), so stretching is the normal case, not an edge case.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hybrid._checks import array_of, finite, positive
from hybrid.errors import HybridConfigError
from hybrid.vehicle import SingleTrackParams

__all__ = ["smoothstep", "LateralReference", "reference_from_waypoints", "check_accel_fraction", "SMOOTHSTEP_PEAK_CURVATURE"]

SMOOTHSTEP_PEAK_CURVATURE = 10.0 / np.sqrt(3.0)
"""Peak of :math:`|\\sigma''|` for the quintic smoothstep on [0, 1]."""


def smoothstep(xi: np.ndarray | float) -> np.ndarray:
    """The quintic smoothstep :math:`\\sigma(\\xi) = 10\\xi^3 - 15\\xi^4 + 6\\xi^5` on [0, 1] (clipped outside)."""
    x = np.clip(np.asarray(xi, dtype=float), 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x * x)


@dataclass(frozen=True, slots=True)
class LateralReference:
    """A lateral reference :math:`Y_p(x)` made of holds and quintic smoothstep moves.

    Parameters
    ----------
    initial_y_m : float
        :math:`Y_p` [m] before the first move.
    start_x_m, length_m : ndarray, shape (M,)
        Start :math:`x_s` [m] and length :math:`L` [m] (> 0) of each move; moves do not overlap.
    delta_y_m : ndarray, shape (M,)
        Lateral change :math:`y_e - y_s` [m] of each move.
    arrival_delay_m : ndarray, shape (M,)
        How much later [m of travel] each move ends than its last waypoint (0 if on time).
    """

    initial_y_m: float
    start_x_m: np.ndarray
    length_m: np.ndarray
    delta_y_m: np.ndarray
    arrival_delay_m: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "initial_y_m", finite("initial_y_m", self.initial_y_m))
        start = array_of("start_x_m", self.start_x_m, (None,))
        m = start.size
        length = array_of("length_m", self.length_m, (m,))
        if np.any(length <= 0.0):
            raise HybridConfigError("length_m", self.length_m, "move lengths > 0")
        if m > 1 and np.any(start[1:] < start[:-1] + length[:-1] - 1e-9):
            raise HybridConfigError("start_x_m", self.start_x_m, "moves that do not overlap")
        object.__setattr__(self, "start_x_m", start)
        object.__setattr__(self, "length_m", length)
        object.__setattr__(self, "delta_y_m", array_of("delta_y_m", self.delta_y_m, (m,)))
        object.__setattr__(self, "arrival_delay_m", array_of("arrival_delay_m", self.arrival_delay_m, (m,)))

    @classmethod
    def constant(cls, y_m: float) -> LateralReference:
        """The reference :math:`Y_p(x) = y_m` (no moves): lane keeping."""
        empty = np.empty(0)
        return cls(y_m, empty, empty, empty, empty)

    def _xi(self, x_m: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x_m, dtype=float)[..., None]
        raw = (x - self.start_x_m) / self.length_m
        return np.clip(raw, 0.0, 1.0), (raw > 0.0) & (raw < 1.0)

    def y_m(self, x_m: npt.ArrayLike) -> np.ndarray:
        """:math:`Y_p(x)` [m], vectorised over ``x_m``."""
        xi, _ = self._xi(x_m)
        return self.initial_y_m + smoothstep(xi) @ self.delta_y_m

    def slope(self, x_m: npt.ArrayLike) -> np.ndarray:
        """:math:`dY_p/dx` [m/m], vectorised over ``x_m``."""
        xi, inside = self._xi(x_m)
        d_sigma = np.where(inside, 30.0 * xi**2 * (1.0 - xi) ** 2, 0.0)
        return d_sigma @ (self.delta_y_m / self.length_m)

    def curvature(self, x_m: npt.ArrayLike) -> np.ndarray:
        """:math:`d^2Y_p/dx^2` [1/m], vectorised over ``x_m``; lateral acceleration is :math:`v^2` times it."""
        xi, inside = self._xi(x_m)
        dd_sigma = np.where(inside, 60.0 * xi * (1.0 - xi) * (1.0 - 2.0 * xi), 0.0)
        return dd_sigma @ (self.delta_y_m / self.length_m**2)

    def peak_lateral_accel_mps2(self, speed_mps: float) -> float:
        """Largest :math:`v^2 |Y_p''|` [m/s^2] of the reference at constant speed ``speed_mps``."""
        v = positive("speed_mps", speed_mps)
        if self.length_m.size == 0:
            return 0.0
        return float(v * v * SMOOTHSTEP_PEAK_CURVATURE * np.max(np.abs(self.delta_y_m) / self.length_m**2))


def check_accel_fraction(accel_fraction: float) -> float:
    """Return ``accel_fraction`` (the share of :math:`\\mu g` a reference may use), or raise unless in (0, 1]."""
    fraction = positive("accel_fraction", accel_fraction)
    if fraction > 1.0:
        raise HybridConfigError("accel_fraction", accel_fraction, "a fraction of mu g in (0, 1]")
    return fraction


def reference_from_waypoints(
    waypoints_m: npt.ArrayLike,
    speed_mps: float,
    params: SingleTrackParams,
    accel_fraction: float = 0.5,
) -> LateralReference:
    """Build :math:`Y_p(x)` through planner waypoints, lateral acceleration at most ``accel_fraction`` :math:`\\mu g`.

    Parameters
    ----------
    waypoints_m : array_like, shape (N, 2)
        Waypoints :math:`(x_i, y_i)` [m], ``x`` strictly increasing, N >= 1.
    speed_mps : float
        Speed [m/s] the reference is designed for (the vehicle does not go faster along it).
    params : SingleTrackParams
        Vehicle model; its friction limit :math:`\\mu g` bounds the lateral acceleration.
    accel_fraction : float
        Fraction of :math:`\\mu g` the reference may use, in (0, 1] (default 0.5 leaves
        margin for the tracking transient).

    Returns
    -------
    LateralReference
        Holds at the waypoints' ``y`` and one smoothstep per monotone lateral move.

    Raises
    ------
    HybridConfigError
        If the waypoints are malformed, ``speed_mps`` <= 0 or ``accel_fraction`` is not in (0, 1].
    """
    points = array_of("waypoints_m", waypoints_m, (None, 2))
    if points.shape[0] < 1:
        raise HybridConfigError("waypoints_m", waypoints_m, "at least one waypoint")
    if np.any(np.diff(points[:, 0]) <= 0.0):
        raise HybridConfigError("waypoints_m", waypoints_m, "x strictly increasing along the plan")
    v = positive("speed_mps", speed_mps)
    a_lat = check_accel_fraction(accel_fraction) * params.max_lateral_accel_mps2
    x, y = points[:, 0], points[:, 1]
    dy = np.diff(y)
    direction = np.sign(np.where(np.abs(dy) > 1e-9, dy, 0.0))
    starts, lengths, deltas, delays = [], [], [], []
    earliest = -np.inf
    i = 0
    while i < direction.size:
        if direction[i] == 0.0:
            i += 1
            continue
        j = i
        while j + 1 < direction.size and direction[j + 1] == direction[i]:
            j += 1
        delta = y[j + 1] - y[i]
        start = max(x[i], earliest)
        needed = v * np.sqrt(SMOOTHSTEP_PEAK_CURVATURE * abs(delta) / a_lat)
        end = max(x[j + 1], start + needed)
        starts.append(start)
        lengths.append(end - start)
        deltas.append(delta)
        delays.append(end - x[j + 1])
        earliest = end
        i = j + 1
    return LateralReference(float(y[0]), np.array(starts), np.array(lengths), np.array(deltas), np.array(delays))
