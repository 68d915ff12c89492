"""Shared, session-scoped objects for the reach tests (built once; all immutable)."""

from __future__ import annotations

import pytest

from reach import (
    AlthoffLongitudinalModel,
    Body,
    LateralStrips,
    Line,
    Participant,
    Path,
    PathHypothesis,
    PredictionSettings,
    TIntersection,
    t_intersection,
)


@pytest.fixture(scope="session")
def scenario() -> TIntersection:
    return t_intersection(p_turn_right=0.6, p_turn_left=0.4)


@pytest.fixture(scope="session")
def settings() -> PredictionSettings:
    return PredictionSettings()


@pytest.fixture(scope="session")
def highway_car() -> Participant:
    """A car driving along the centre lane (y = 0) of the paper's highway grid."""
    path = Path.from_pieces((0.0, 0.0), 0.0, [Line(201.0)])
    return Participant(
        name="highway_car",
        model=AlthoffLongitudinalModel.car(),
        body=Body(length_m=7.0, width_m=4.0),
        strips=LateralStrips.car(),
        hypotheses=(PathHypothesis("lane", path),),
        initial_s_m=(25.0, 30.0),
        initial_v_mps=(2.0, 4.0),
    )
