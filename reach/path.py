"""Path geometry: a planar polyline parametrised by arc length, with curvature.

A road user's longitudinal state ``s`` is the arc length along its :class:`Path`; its
lateral deviation ``d`` is measured along the left normal (positive to the left of the
direction of travel).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from reach._validate import check_finite, check_positive
from reach.errors import ReachConfigError

__all__ = ["Path", "Line", "Arc"]


@dataclass(frozen=True, slots=True)
class Line:
    """A straight piece of a path.

    Parameters
    ----------
    length_m : float
        Length [m], > 0.
    """

    length_m: float

    def __post_init__(self) -> None:
        check_positive("length_m", self.length_m)


@dataclass(frozen=True, slots=True)
class Arc:
    """A circular piece of a path.

    Parameters
    ----------
    radius_m : float
        Radius of curvature [m], > 0.
    angle_rad : float
        Heading change [rad], > 0.
    turn : {"left", "right"}
        Direction of the turn.
    """

    radius_m: float
    angle_rad: float
    turn: Literal["left", "right"]

    def __post_init__(self) -> None:
        check_positive("radius_m", self.radius_m)
        check_positive("angle_rad", self.angle_rad)
        if self.turn not in ("left", "right"):
            raise ReachConfigError("turn", self.turn, "'left' or 'right'")

    @property
    def length_m(self) -> float:
        """Arc length [m]: ``radius_m * angle_rad``."""
        return self.radius_m * self.angle_rad


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class Path:
    """A polyline with arc length, heading and curvature at its vertices.

    Between vertices the position is interpolated linearly and the heading linearly (as
    an angle), so the pose is continuous in ``s``. The signed curvature at a vertex is the
    turning angle divided by the mean length of the two adjacent edges; the radius of
    curvature is

    .. math:: \\rho(s) = 1 / |\\kappa(s)| \\quad (\\infty \\text{ on straight parts}).

    Parameters
    ----------
    xy_m : array_like, shape (n, 2)
        Vertices [m], n >= 2, consecutive vertices distinct.

    Attributes
    ----------
    s_m : ndarray, shape (n,)
        Arc length at the vertices [m].
    heading_rad : ndarray, shape (n,)
        Heading at the vertices [rad] (unwrapped).
    curvature_1pm : ndarray, shape (n,)
        Signed curvature at the vertices [1/m] (left turns positive).
    """

    xy_m: NDArray[np.float64]
    s_m: NDArray[np.float64] = field(init=False, repr=False)
    heading_rad: NDArray[np.float64] = field(init=False, repr=False)
    curvature_1pm: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        xy = np.array(self.xy_m, dtype=float)
        if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] < 2 or not np.all(np.isfinite(xy)):
            raise ReachConfigError("xy_m", f"array of shape {xy.shape}", "an array of shape (n >= 2, 2) of finite vertices")
        edges = np.diff(xy, axis=0)
        lengths = np.hypot(edges[:, 0], edges[:, 1])
        if np.any(lengths <= 0.0):
            raise ReachConfigError("xy_m", f"vertex {int(np.argmin(lengths)) + 1} repeats", "distinct consecutive vertices")
        s = np.concatenate([[0.0], np.cumsum(lengths)])
        edge_heading = np.unwrap(np.arctan2(edges[:, 1], edges[:, 0]))
        turn = np.diff(edge_heading)
        heading = np.empty(xy.shape[0])
        heading[0], heading[-1] = edge_heading[0], edge_heading[-1]
        heading[1:-1] = edge_heading[:-1] + 0.5 * turn
        curvature = np.zeros(xy.shape[0])
        curvature[1:-1] = turn / (0.5 * (lengths[:-1] + lengths[1:]))
        for name, array in (("xy_m", xy), ("s_m", s), ("heading_rad", heading), ("curvature_1pm", curvature)):
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    @classmethod
    def from_pieces(
        cls,
        start_xy_m: tuple[float, float],
        start_heading_rad: float,
        pieces: tuple[Line | Arc, ...] | list[Line | Arc],
        step_m: float = 0.25,
    ) -> "Path":
        """Build a path from straight and circular pieces, sampled every ``step_m``.

        Parameters
        ----------
        start_xy_m : (float, float)
            Start point [m].
        start_heading_rad : float
            Start heading [rad], counter-clockwise from the x axis.
        pieces : sequence of Line or Arc
            Pieces in driving order.
        step_m : float
            Maximal vertex spacing [m].
        """
        x0 = check_finite("start_xy_m[0]", start_xy_m[0])
        y0 = check_finite("start_xy_m[1]", start_xy_m[1])
        heading = check_finite("start_heading_rad", start_heading_rad)
        step = check_positive("step_m", step_m)
        if len(pieces) == 0:
            raise ReachConfigError("pieces", pieces, "at least one Line or Arc")
        points = [np.array([[x0, y0]])]
        pos = np.array([x0, y0])
        for piece in pieces:
            if not isinstance(piece, (Line, Arc)):
                raise ReachConfigError("pieces", piece, "Line or Arc instances")
            n = max(1, int(np.ceil(piece.length_m / step)))
            t = np.arange(1, n + 1) / n * piece.length_m
            if isinstance(piece, Line):
                pts = pos + t[:, None] * np.array([np.cos(heading), np.sin(heading)])
                new_heading = heading
            else:
                sign = 1.0 if piece.turn == "left" else -1.0
                centre = pos + sign * piece.radius_m * np.array([-np.sin(heading), np.cos(heading)])
                angles = heading - sign * np.pi / 2 + sign * t / piece.radius_m
                pts = centre + piece.radius_m * np.stack([np.cos(angles), np.sin(angles)], axis=1)
                new_heading = heading + sign * piece.angle_rad
            points.append(pts)
            pos, heading = pts[-1], new_heading
        return cls(np.concatenate(points, axis=0))

    @property
    def length_m(self) -> float:
        """Total arc length [m]."""
        return float(self.s_m[-1])

    @property
    def max_heading_rate_1pm(self) -> float:
        """Upper bound of ``|d heading / ds|`` [1/m] of the interpolated pose."""
        rate = np.abs(np.diff(self.heading_rad)) / np.diff(self.s_m)
        return float(rate.max())

    def pose(self, s_m: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Position and heading at arc lengths ``s_m`` (clipped to ``[0, length_m]``).

        Returns
        -------
        xy_m : ndarray, shape (..., 2)
        heading_rad : ndarray, shape (...)
        """
        s = np.clip(np.asarray(s_m, dtype=float), 0.0, self.length_m)
        x = np.interp(s, self.s_m, self.xy_m[:, 0])
        y = np.interp(s, self.s_m, self.xy_m[:, 1])
        return np.stack([x, y], axis=-1), np.interp(s, self.s_m, self.heading_rad)

    def point(self, s_m: ArrayLike, d_m: ArrayLike = 0.0) -> NDArray[np.float64]:
        """Point at arc length ``s_m`` and lateral offset ``d_m`` (left positive) [m]."""
        xy, heading = self.pose(s_m)
        d = np.asarray(d_m, dtype=float)
        normal = np.stack([-np.sin(heading), np.cos(heading)], axis=-1)
        return xy + d[..., None] * normal

    def radius_m(self, s_m: ArrayLike) -> NDArray[np.float64]:
        """Radius of curvature ``rho(s) = 1/|kappa(s)|`` [m] (``inf`` where straight).

        The curvature is interpolated linearly between vertices.
        """
        s = np.clip(np.asarray(s_m, dtype=float), 0.0, self.length_m)
        kappa = np.abs(np.interp(s, self.s_m, self.curvature_1pm))
        with np.errstate(divide="ignore"):
            return np.where(kappa > 1e-12, 1.0 / np.maximum(kappa, 1e-300), np.inf)
