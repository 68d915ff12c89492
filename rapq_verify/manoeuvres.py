"""The low-level controller as the local MDP sees it: lane-change length and measured success rates.

The paper (Section III) learns the transition probabilities of the local MDP "from the
success rate of the low-level controller". Here both facts come from the tracked vehicle
itself (:mod:`hybrid.manoeuvre`):

* ``k``, the columns a lane change takes: the least number of columns over which the
  LQR-tracked, saturated single-track vehicle moves one row within the lateral
  acceleration limit ``accel_fraction * mu g`` and the steering limit, and has settled
  in the new row; and the cells its body sweeps on the way;
* the end-row distribution of each action: seeded closed-loop simulations of that
  vehicle under the run's disturbance.

:func:`controller_model` turns them into the :class:`~rapq_verify.mdp.ControllerModel` of
the local MDP. Both are cached by every parameter they depend on; the speed is rounded
*up* to the tracker's gain-table grid :data:`hybrid.simulate.SPEED_QUANTUM_MPS` first (a
faster car needs more columns, so the rounding errs on the long side) so that runs whose
speed changes share their measurements.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Literal

import hybrid
from hybrid import manoeuvre as hm
from hybrid.errors import HybridConfigError
from hybrid.simulate import SPEED_QUANTUM_MPS

from ._validate import positive, positive_int, std_dev
from .errors import ConfigError
from .mdp import ControllerModel, GridSpec

__all__ = ["ControllerSource", "controller_model", "measure_controller"]

ControllerSource = Literal["measured", "constant"]


def _quantised(speed_mps: float) -> float:
    return math.ceil(round(speed_mps / SPEED_QUANTUM_MPS, 9)) * SPEED_QUANTUM_MPS


def controller_model(grid: GridSpec, tracker: hybrid.LateralTracker, speed_mps: float, *,
                     source: ControllerSource = "measured", accel_fraction: float = 0.5,
                     constants: ControllerModel = ControllerModel(), yaw_accel_noise: float = 0.05,
                     dt_s: float = 0.02, n_runs: int = 400, seed: int = 0, body_length_m: float = hybrid.EGO_LENGTH_M,
                     body_width_m: float = hybrid.EGO_WIDTH_M, margin_m: float = 0.05) -> ControllerModel:
    """The controller model of the local MDP at ``speed_mps`` (see the module docstring).

    A lane change takes the least number of columns ``k`` within the acceleration and
    steering limits after which the tracked body has arrived in its row to within
    ``margin_m`` (:func:`hybrid.manoeuvre.lane_change_columns`); its swept cells are those
    the tracked body (``body_length_m`` x ``body_width_m``, plus ``margin_m`` on each side)
    overlaps column by column (:func:`hybrid.manoeuvre.lane_change_sweep`).
    ``source="measured"``: success probabilities from :func:`measure_controller`;
    ``"constant"``: those of ``constants`` (the paper's 0.95 / 0.8 by default).
    """
    if source not in ("measured", "constant"):
        raise ConfigError("controller", source, "'measured' or 'constant'")
    speed = _quantised(positive("speed_mps", speed_mps))
    try:
        k = hm.lane_change_columns(tracker, speed, grid.cell_length_m, grid.cell_width_m, accel_fraction,
                                   settle_m=margin_m, body_length_m=body_length_m)
        sweep = hm.lane_change_sweep(tracker, speed, grid.cell_length_m, grid.cell_width_m, k, body_length_m,
                                     body_width_m, margin_m)
        if source == "constant":
            return ControllerModel(constants.p_straight_success, constants.p_turn_success, turn_columns=k,
                                   p_turn_short=constants.p_turn_short, source="constant", turn_sweep=sweep)
        model = measure_controller(grid.cell_length_m, grid.cell_width_m, tracker, speed, k,
                                   std_dev("lateral_noise", yaw_accel_noise), positive("dt_s", dt_s),
                                   positive_int("n_runs", n_runs), int(seed))
    except HybridConfigError as err:
        raise ConfigError(err.field, err.value, err.expected) from None
    return dataclasses.replace(model, turn_sweep=sweep)


@functools.lru_cache(maxsize=256)
def measure_controller(cell_length_m: float, cell_width_m: float, tracker: hybrid.LateralTracker, speed_mps: float,
                       columns: int, yaw_accel_noise: float, dt_s: float, n_runs: int, seed: int) -> ControllerModel:
    """Measured success probabilities of straight and lane-change manoeuvres (cached).

    A failed straight move is split evenly between the two sides (the disturbance is
    symmetric); a failed lane change is split by the measured shares of ending short and
    overshooting. The measurement is kept as the model's ``evidence``.
    """
    spec = hm.ManoeuvreSpec(tracker=tracker, speed_mps=speed_mps, cell_length_m=cell_length_m,
                            cell_width_m=cell_width_m, columns=columns, dt_s=dt_s,
                            yaw_accel_noise=yaw_accel_noise, n_runs=n_runs, seed=seed)
    out = hm.measure_outcomes(spec)
    short, over = out.failure_split("lane_change")
    return ControllerModel(out.success_probability("straight"), out.success_probability("lane_change"),
                           turn_columns=columns, p_turn_short=0.5 if short + over == 0 else short / (short + over),
                           source="measured", evidence=out)
