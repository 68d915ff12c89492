"""The default safety mode: nearest lane centre, braking, limits."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid.errors import HybridConfigError
from hybrid.lqr import LateralTracker
from hybrid.safety import HoldLaneAndBrake, SafetyManoeuvre
from hybrid.simulate import simulate_tracking
from hybrid.vehicle import SingleTrackParams, VehicleState


@pytest.mark.parametrize(("y", "centre"), [(1.0, 0.0), (4.2, 6.0), (-9.0, -6.0), (-2.9, 0.0)])
def test_steers_to_the_nearest_lane_centre_and_brakes_to_the_floor(y: float, centre: float) -> None:
    vehicle = VehicleState(10.0, y, 0.0, 0.0, 0.0, 16.75)
    manoeuvre = HoldLaneAndBrake()(None, vehicle)
    assert manoeuvre.decel_mps2 == 4.0
    assert manoeuvre.reference.y_m(10.0) == pytest.approx(y)
    assert manoeuvre.reference.y_m(1e3) == pytest.approx(centre)
    run = simulate_tracking(LateralTracker(), manoeuvre.reference, vehicle, 8.0, 0.01, decel_mps2=manoeuvre.decel_mps2)
    assert run.speed_mps[-1] == SingleTrackParams().min_speed_mps
    assert run.lateral[-1, 0] == pytest.approx(centre, abs=0.05)
    assert manoeuvre.reference.peak_lateral_accel_mps2(16.75) <= 0.5 * 0.8 * 9.81 + 1e-9


def test_bad_safety_parameters() -> None:
    with pytest.raises(HybridConfigError, match=r"^decel_mps2 = "):
        HoldLaneAndBrake(decel_mps2=0.0)
    with pytest.raises(HybridConfigError, match=r"^decel_mps2 = .*mu g"):
        HoldLaneAndBrake(decel_mps2=9.0)
    with pytest.raises(HybridConfigError, match=r"^accel_fraction = "):
        HoldLaneAndBrake(accel_fraction=0.0)
    with pytest.raises(HybridConfigError, match=r"^lane_centres_m = "):
        HoldLaneAndBrake(lane_centres_m=())
    with pytest.raises(HybridConfigError, match=r"^decel_mps2 = "):
        SafetyManoeuvre(HoldLaneAndBrake()(None, VehicleState(0, 0, 0, 0, 0, 10.0)).reference, -1.0)
    with pytest.raises(HybridConfigError, match=r"^reference = "):
        SafetyManoeuvre(np.zeros(3), 1.0)  # type: ignore[arg-type]
