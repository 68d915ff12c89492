"""reach.path: arc length, curvature radius, offsets; bad geometry."""

from __future__ import annotations

import numpy as np
import pytest

from reach import Arc, Line, Path, ReachConfigError


def test_pieces_give_length_radius_and_end_pose() -> None:
    path = Path.from_pieces((0.0, 0.0), 0.0, [Line(10.0), Arc(9.5, np.pi / 2, "right"), Line(10.0)], step_m=0.1)
    assert path.length_m == pytest.approx(20.0 + 9.5 * np.pi / 2, rel=1e-5)
    np.testing.assert_allclose(path.xy_m[-1], [19.5, -19.5], atol=1e-9)
    _, heading = path.pose(path.length_m)
    assert heading == pytest.approx(-np.pi / 2)
    assert np.isinf(path.radius_m(5.0))
    assert path.radius_m(10.0 + 9.5 * np.pi / 4) == pytest.approx(9.5, rel=1e-3)
    assert path.max_heading_rate_1pm == pytest.approx(1.0 / 9.5, rel=1e-2)


def test_left_arc_and_lateral_offset() -> None:
    path = Path.from_pieces((0.0, 0.0), np.pi / 2, [Line(5.0), Arc(15.5, np.pi / 2, "left")])
    np.testing.assert_allclose(path.xy_m[-1], [-15.5, 20.5], atol=1e-9)
    # left normal of a northbound path points west
    np.testing.assert_allclose(path.point(2.0, 1.0), [-1.0, 2.0], atol=1e-12)


def test_polyline_curvature_of_sampled_circle() -> None:
    angle = np.linspace(0.0, np.pi, 400)
    path = Path(np.stack([30.0 * np.cos(angle), 30.0 * np.sin(angle)], axis=1))
    np.testing.assert_allclose(path.radius_m(path.s_m[5:-5]), 30.0, rtol=1e-3)
    assert np.all(path.curvature_1pm[1:-1] > 0.0)  # counter-clockwise = left turn


def test_bad_geometry_is_rejected() -> None:
    with pytest.raises(ReachConfigError, match=r"xy_m = .*distinct consecutive vertices"):
        Path(np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0]]))
    with pytest.raises(ReachConfigError, match=r"xy_m = .*shape \(n >= 2, 2\)"):
        Path(np.array([[0.0, 0.0]]))
    with pytest.raises(ReachConfigError, match=r"radius_m = -1"):
        Arc(-1.0, 1.0, "left")
    with pytest.raises(ReachConfigError, match=r"turn = 'up'"):
        Arc(1.0, 1.0, "up")  # type: ignore[arg-type]
    with pytest.raises(ReachConfigError, match=r"length_m = 0"):
        Line(0.0)
    with pytest.raises(ReachConfigError, match=r"pieces = \[\]"):
        Path.from_pieces((0.0, 0.0), 0.0, [])
