r"""Safety-mode controllers :math:`\mathbf{SM}(S_k, S_o)` for the re-planning transition (Section IV).

When the feasibility check sets :math:`\Delta = +`, the ``rpl`` transition hands the vehicle
to a safety-mode controller for :math:`\tau_{safe} \ge \tau_{env}`. A safety mode is any
callable ``(env_state, vehicle) -> SafetyManoeuvre``; the manoeuvre is flown by the same LQR
tracker (the lateral reference) while the speed falls at a constant deceleration to a floor.

The default, :class:`HoldLaneAndBrake`, steers to the centre of the nearest lane along a
smoothstep within the lateral-acceleration limit and brakes at 4 m/s^2 down to the model's
lowest valid speed (2 m/s by default; below it the single-track model's :math:`1/v` terms
are meaningless, so "brake" means "slow to the floor", not "stop"). With the default
limits the combined acceleration stays below :math:`\sqrt{4^2 + 3.92^2} \approx 5.6 <
\mu g = 7.85` m/s^2. It needs no knowledge of the environment, which is what makes it a
safe default; a user with a better fallback (e.g. the shoulder) supplies their own callable.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from hybrid._checks import array_of, non_negative, positive
from hybrid.errors import HybridConfigError
from hybrid.reference import LateralReference, check_accel_fraction, reference_from_waypoints
from hybrid.vehicle import SingleTrackParams, VehicleState

__all__ = ["SafetyManoeuvre", "SafetyMode", "HoldLaneAndBrake"]


@dataclass(frozen=True, slots=True)
class SafetyManoeuvre:
    """What the safety mode flies: a lateral reference and a braking profile.

    Parameters
    ----------
    reference : LateralReference
        :math:`Y_p(x)` to track.
    decel_mps2 : float
        Constant deceleration [m/s^2], >= 0.
    floor_mps : float or None
        Speed [m/s] at which braking stops; ``None``: the model's ``min_speed_mps``.
    description : str
        Human-readable summary, recorded as the cause of the safety-mode trajectory.
    """

    reference: LateralReference
    decel_mps2: float
    floor_mps: float | None = None
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.reference, LateralReference):
            raise HybridConfigError("reference", self.reference, "a LateralReference")
        object.__setattr__(self, "decel_mps2", non_negative("decel_mps2", self.decel_mps2))
        if self.floor_mps is not None:
            object.__setattr__(self, "floor_mps", positive("floor_mps", self.floor_mps))


SafetyMode = Callable[[Any, VehicleState], SafetyManoeuvre]
"""``SM(env_state, vehicle) -> SafetyManoeuvre``: the safety-mode controller of the rpl transition."""


@dataclass(frozen=True, slots=True)
class HoldLaneAndBrake:
    """Default safety mode: steer to the nearest lane centre and brake to the speed floor.

    Parameters
    ----------
    lane_centres_m : tuple of float
        Lateral positions [m] of the lane centres (Example 1: -6, 0, 6).
    decel_mps2 : float
        Braking deceleration [m/s^2], > 0 and at most :math:`\\mu g`.
    params : SingleTrackParams
        Vehicle model (friction limit, speed floor).
    accel_fraction : float
        Fraction of :math:`\\mu g` the lateral move to the lane centre may use.
    """

    lane_centres_m: tuple[float, ...] = (-6.0, 0.0, 6.0)
    decel_mps2: float = 4.0
    params: SingleTrackParams = SingleTrackParams()
    accel_fraction: float = 0.5

    def __post_init__(self) -> None:
        centres = array_of("lane_centres_m", self.lane_centres_m, (None,))
        if centres.size == 0:
            raise HybridConfigError("lane_centres_m", self.lane_centres_m, "at least one lane centre")
        object.__setattr__(self, "lane_centres_m", tuple(float(c) for c in centres))
        decel = positive("decel_mps2", self.decel_mps2)
        limit = self.params.max_lateral_accel_mps2
        if decel > limit:
            raise HybridConfigError("decel_mps2", self.decel_mps2, f"<= mu g = {limit:.4g} m/s^2")
        object.__setattr__(self, "decel_mps2", decel)
        object.__setattr__(self, "accel_fraction", check_accel_fraction(self.accel_fraction))

    def __call__(self, env_state: Any, vehicle: VehicleState) -> SafetyManoeuvre:
        """The manoeuvre from ``vehicle``'s state; ``env_state`` is not used."""
        centres = np.array(self.lane_centres_m)
        target = float(centres[np.argmin(np.abs(centres - vehicle.y_m))])
        waypoints = np.array([[vehicle.x_m, vehicle.y_m], [vehicle.x_m + 1.0, target]])
        reference = reference_from_waypoints(waypoints, vehicle.speed_mps, self.params, self.accel_fraction)
        text = f"hold lane centre y = {target:g} m, brake at {self.decel_mps2:g} m/s^2 to the speed floor"
        return SafetyManoeuvre(reference, self.decel_mps2, None, text)
