"""Scenarios: the T-intersection overtaking case (paper's Example 2, after Althoff et al. 2009).

Geometry (x east, y north) [m]: a two-lane main road ``x in [-3.5, 3.5]``, the ego's
northbound lane centred at ``x = 1.75``, the oncoming (overtaking) lane at ``x = -1.75``;
a side road from the west meets it at ``y = 150``, its eastbound lane centred at
``y = 148.25``.

- Ego: drives north in its lane, changes to the overtaking lane over ``s = 20..60`` and
  back over ``s = 85..125``; body 3.5 m x 2 m.
- Bicycle: ahead of the ego in the ego's lane, initially at 40-50 m, 5-7 m/s, riding at
  the right edge (:meth:`LateralStrips.bicycle`); body 2 m x 1 m.
- Side-road car: initially 30-40 m along its path at 10-12 m/s; two path hypotheses:
  turning right into the overtaking lane (radius 9.5 m) or left across it into the ego's
  lane ahead of the ego (radius 15.5 m); the weights are parameters; body 2 m x 2 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reach._validate import check_positive
from reach.errors import ReachConfigError
from reach.geometry import PathGrid
from reach.models import AlthoffLongitudinalModel, Body
from reach.partition import LateralStrips
from reach.path import Arc, Line, Path
from reach.prediction import Participant, PathHypothesis

__all__ = ["TIntersection", "t_intersection", "ego_overtaking_path"]

LANE_WIDTH_M = 3.5
EGO_LANE_X_M = 1.75
SIDE_LANE_Y_M = 148.25
SIDE_START_X_M = -61.25
PATH_LENGTH_M = 200.0
PATH_MARGIN_M = 1.0
"""Extra length of the participants' paths beyond the 200 m partition (polyline arcs are a little shorter than arcs)."""


def ego_overtaking_path(
    length_m: float = PATH_LENGTH_M,
    out_m: tuple[float, float] = (20.0, 60.0),
    back_m: tuple[float, float] = (85.0, 125.0),
    step_m: float = 0.5,
) -> Path:
    """The ego's path: northbound, a smooth (cosine) lane change left over ``out_m`` and back over ``back_m``.

    The ranges and ``length_m`` are given in the ``y`` coordinate [m] (the arc length is
    slightly longer because of the lane changes); the lateral shift is one lane width.

    Parameters
    ----------
    length_m : float
        Northward extent [m].
    out_m, back_m : (float, float)
        ``y`` ranges [m] of the lane change out to the overtaking lane and back.
    step_m : float
        Vertex spacing in ``y`` [m].
    """
    check_positive("length_m", length_m)
    check_positive("step_m", step_m)
    y = np.linspace(0.0, length_m, int(np.ceil(length_m / step_m)) + 1)

    def blend(lo: float, hi: float) -> np.ndarray:
        t = np.clip((y - lo) / (hi - lo), 0.0, 1.0)
        return 0.5 - 0.5 * np.cos(np.pi * t)

    x = EGO_LANE_X_M - LANE_WIDTH_M * (blend(*out_m) - blend(*back_m))
    return Path(np.stack([x, y], axis=1))


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class TIntersection:
    """The T-intersection overtaking scenario.

    Attributes
    ----------
    ego_path : Path
    ego_body : Body
    ego_grid : PathGrid
        Grid along the ego path (4 m x 2 m cells, three rows centred on the path).
    bicycle : Participant
    side_car : Participant
        Two hypotheses, ``"turn_right"`` and ``"turn_left"``.
    """

    ego_path: Path
    ego_body: Body
    ego_grid: PathGrid
    bicycle: Participant
    side_car: Participant

    @property
    def participants(self) -> tuple[Participant, ...]:
        """``(bicycle, side_car)``."""
        return self.bicycle, self.side_car


def t_intersection(p_turn_right: float = 0.5, p_turn_left: float = 0.5, conventions: str = "default") -> TIntersection:
    """Build the T-intersection scenario.

    Parameters
    ----------
    p_turn_right : float
        Probability that the side-road car turns right into the overtaking lane.
    p_turn_left : float
        Probability that it turns left ahead of the ego; the two must sum to 1.
    conventions : {"default", "cora"}
        ``"cora"``: CORA's initial input distribution ``[0 0 0 1 0 0]`` for both road
        users and CORA's bicycle (:meth:`AlthoffLongitudinalModel.bicycle_cora`, braking
        ``7 u``); use with ``PredictionSettings(conventions="cora")``.
    """
    if conventions not in ("default", "cora"):
        raise ReachConfigError("conventions", conventions, "'default' or 'cora'")
    cora = conventions == "cora"
    p_input0 = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0) if cora else None
    ego_path = ego_overtaking_path()
    bicycle_path = Path.from_pieces((EGO_LANE_X_M, 0.0), np.pi / 2, [Line(PATH_LENGTH_M + PATH_MARGIN_M)])
    right_straight = -LANE_WIDTH_M / 2 - 9.5 - SIDE_START_X_M
    right_arc = Arc(9.5, np.pi / 2, "right")
    right = Path.from_pieces(
        (SIDE_START_X_M, SIDE_LANE_Y_M), 0.0,
        [Line(right_straight), right_arc, Line(PATH_LENGTH_M + PATH_MARGIN_M - right_straight - right_arc.length_m)],
    )
    left_straight = LANE_WIDTH_M / 2 - 15.5 - SIDE_START_X_M
    left_arc = Arc(15.5, np.pi / 2, "left")
    left = Path.from_pieces(
        (SIDE_START_X_M, SIDE_LANE_Y_M), 0.0,
        [Line(left_straight), left_arc, Line(PATH_LENGTH_M + PATH_MARGIN_M - left_straight - left_arc.length_m)],
    )
    bicycle = Participant(
        name="bicycle",
        model=AlthoffLongitudinalModel.bicycle_cora() if cora else AlthoffLongitudinalModel.bicycle(),
        body=Body(length_m=2.0, width_m=1.0),
        strips=LateralStrips.bicycle(),
        hypotheses=(PathHypothesis("lane", bicycle_path, 1.0),),
        initial_s_m=(40.0, 50.0),
        initial_v_mps=(5.0, 7.0),
        p_input0=p_input0,
    )
    side_car = Participant(
        name="side_car",
        model=AlthoffLongitudinalModel.car(),
        body=Body(length_m=2.0, width_m=2.0),
        strips=LateralStrips.car(),
        hypotheses=(PathHypothesis("turn_right", right, p_turn_right), PathHypothesis("turn_left", left, p_turn_left)),
        initial_s_m=(30.0, 40.0),
        initial_v_mps=(10.0, 12.0),
        p_input0=p_input0,
    )
    ego_grid = PathGrid(ego_path, (0.0, PATH_LENGTH_M), (-3.0, 3.0), 4.0, 2.0)
    return TIntersection(ego_path, Body(length_m=3.5, width_m=2.0), ego_grid, bicycle, side_car)
