"""Cell abstractions: the (s, v) state partition, input cells and lateral strips.

State cells are indexed ``i = i_s * n_v + i_v`` (position-major), and the index
``n_cells`` is the absorbing *outside* cell (the road user has left ``s_range_m``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from reach._validate import (
    cell_count,
    check_count,
    check_interval,
    check_multiple,
    check_nonnegative,
    check_positive,
    check_probability_vector,
)
from reach.errors import ReachConfigError

__all__ = ["StatePartition", "InputPartition", "LateralStrips", "interval_fractions", "centred_samples"]


def centred_samples(lo: ArrayLike, hi: ArrayLike, n: int) -> NDArray[np.float64]:
    """``n`` cell-centred sample points of each interval ``[lo, hi]``: ``lo + (k + 1/2)(hi - lo)/n``.

    Returns an array of shape ``(..., n)``.
    """
    lo_a = np.asarray(lo, dtype=float)[..., None]
    hi_a = np.asarray(hi, dtype=float)[..., None]
    return lo_a + (np.arange(n) + 0.5) / n * (hi_a - lo_a)


def interval_fractions(edges: NDArray[np.float64], lo: ArrayLike, hi: ArrayLike) -> NDArray[np.float64]:
    """Fraction of each interval ``[lo, hi]`` that falls in each cell ``[edges[j], edges[j+1]]``.

    A degenerate interval (``lo == hi``) is a point; it is assigned to the cell that
    contains it (the last cell is closed on the right). Parts outside the edges get no
    weight, so rows sum to the fraction inside.

    Returns
    -------
    ndarray, shape (len(lo), len(edges) - 1)
    """
    lo_a = np.atleast_1d(np.asarray(lo, dtype=float))[:, None]
    hi_a = np.atleast_1d(np.asarray(hi, dtype=float))[:, None]
    left, right = edges[None, :-1], edges[None, 1:]
    width = hi_a - lo_a
    overlap = np.clip(np.minimum(hi_a, right) - np.maximum(lo_a, left), 0.0, None)
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(width > 0.0, overlap / np.where(width > 0.0, width, 1.0), 0.0)
    point = width[:, 0] <= 0.0
    if np.any(point):
        n = edges.size - 1
        j = np.searchsorted(edges, lo_a[point, 0], side="right") - 1
        j = np.where(lo_a[point, 0] == edges[-1], n - 1, j)
        inside = (j >= 0) & (j < n)
        rows = np.flatnonzero(point)
        frac[rows] = 0.0
        frac[rows[inside], j[inside]] = 1.0
    return frac


@dataclass(frozen=True, slots=True)
class StatePartition:
    """Uniform partition of the (position along path, speed) box into cells.

    Parameters
    ----------
    s_range_m : (float, float)
        Position range [m] along the path (lower bound >= 0).
    v_range_mps : (float, float)
        Speed range [m/s] (lower bound >= 0: speeds are never negative).
    ds_m : float
        Cell length in position [m]; must divide the position range.
    dv_mps : float
        Cell width in speed [m/s]; must divide the speed range.

    Notes
    -----
    The default is the abstraction of Althoff et al. (docs/scenarios.md): [0, 200] m x [0, 20] m/s in
    40 x 10 cells of 5 m x 2 m.
    """

    s_range_m: tuple[float, float] = (0.0, 200.0)
    v_range_mps: tuple[float, float] = (0.0, 20.0)
    ds_m: float = 5.0
    dv_mps: float = 2.0

    def __post_init__(self) -> None:
        s_lo, s_hi = check_interval("s_range_m", *self.s_range_m)
        v_lo, v_hi = check_interval("v_range_mps", *self.v_range_mps)
        check_nonnegative("s_range_m[0]", s_lo)
        check_nonnegative("v_range_mps[0]", v_lo)
        check_multiple("ds_m", s_hi - s_lo, check_positive("ds_m", self.ds_m))
        check_multiple("dv_mps", v_hi - v_lo, check_positive("dv_mps", self.dv_mps))
        object.__setattr__(self, "s_range_m", (s_lo, s_hi))
        object.__setattr__(self, "v_range_mps", (v_lo, v_hi))

    @property
    def n_s(self) -> int:
        """Number of position cells."""
        return cell_count(self.s_range_m, self.ds_m)

    @property
    def n_v(self) -> int:
        """Number of speed cells."""
        return cell_count(self.v_range_mps, self.dv_mps)

    @property
    def n_cells(self) -> int:
        """Number of (s, v) cells, excluding the outside cell."""
        return self.n_s * self.n_v

    @property
    def outside(self) -> int:
        """Index of the absorbing outside cell (``n_cells``)."""
        return self.n_cells

    @property
    def s_edges_m(self) -> NDArray[np.float64]:
        """Position cell edges [m], shape (n_s + 1,)."""
        return self.s_range_m[0] + self.ds_m * np.arange(self.n_s + 1, dtype=np.float64)

    @property
    def v_edges_mps(self) -> NDArray[np.float64]:
        """Speed cell edges [m/s], shape (n_v + 1,)."""
        return self.v_range_mps[0] + self.dv_mps * np.arange(self.n_v + 1, dtype=np.float64)

    def index(self, i_s: ArrayLike, i_v: ArrayLike) -> NDArray[np.int64]:
        """Cell index ``i_s * n_v + i_v``."""
        return np.asarray(i_s, dtype=np.int64) * self.n_v + np.asarray(i_v, dtype=np.int64)

    def cell_of(self, s_m: ArrayLike, v_mps: ArrayLike, upper_closed: bool = False) -> NDArray[np.int64]:
        """Cell index of states ``(s_m, v_mps)``; ``outside`` when ``s`` leaves the range.

        Cells are half-open ``[lo, hi)`` (``floor``); with ``upper_closed`` they are
        ``(lo, hi]`` (``ceil``, CORA's ``findSegment``), so a position exactly at the lower
        range bound is outside. Speeds are clipped to ``v_range_mps`` (the top speed cell,
        or with ``upper_closed`` the bottom one, keeps a speed at the bound inside).
        """
        s = np.asarray(s_m, dtype=float)
        v = np.asarray(v_mps, dtype=float)
        index = (lambda x: np.ceil(x) - 1.0) if upper_closed else np.floor
        i_s = index((s - self.s_range_m[0]) / self.ds_m).astype(np.int64)
        i_v = np.clip(index((v - self.v_range_mps[0]) / self.dv_mps).astype(np.int64), 0, self.n_v - 1)
        out = (i_s < 0) | (i_s >= self.n_s)
        return np.where(out, self.outside, self.index(np.clip(i_s, 0, self.n_s - 1), i_v))

    def bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Bounds ``(s_lo, s_hi, v_lo, v_hi)`` of every cell, each of shape (n_cells,)."""
        i_s, i_v = np.divmod(np.arange(self.n_cells), self.n_v)
        s_lo = self.s_range_m[0] + i_s * self.ds_m
        v_lo = self.v_range_mps[0] + i_v * self.dv_mps
        return s_lo, s_lo + self.ds_m, v_lo, v_lo + self.dv_mps

    def box_distribution(self, s_m: tuple[float, float], v_mps: tuple[float, float]) -> NDArray[np.float64]:
        """Distribution over cells (incl. outside) of a state uniform on a box.

        Parameters
        ----------
        s_m : (float, float)
            Position interval [m] (may be degenerate, ``lo == hi``).
        v_mps : (float, float)
            Speed interval [m/s], lower bound >= 0.

        Returns
        -------
        ndarray, shape (n_cells + 1,)
            Cell probabilities; mass of the box outside the position range goes to the
            outside cell.

        Raises
        ------
        ReachConfigError
            For a negative speed, a reversed interval, or a speed box outside the partition.
        """
        s_lo, s_hi = (float(x) for x in s_m)
        v_lo, v_hi = (float(x) for x in v_mps)
        if not (np.isfinite([s_lo, s_hi]).all() and s_lo <= s_hi):
            raise ReachConfigError("s_m", s_m, "an interval (lo, hi) with lo <= hi")
        if not (np.isfinite([v_lo, v_hi]).all() and v_lo <= v_hi):
            raise ReachConfigError("v_mps", v_mps, "an interval (lo, hi) with lo <= hi")
        if v_lo < 0.0:
            raise ReachConfigError("v_mps", v_mps, "speeds >= 0")
        if v_lo < self.v_range_mps[0] or v_hi > self.v_range_mps[1]:
            raise ReachConfigError("v_mps", v_mps, f"speeds within v_range_mps = {self.v_range_mps}")
        fs = interval_fractions(self.s_edges_m, [s_lo], [s_hi])[0]
        fv = interval_fractions(self.v_edges_mps, [v_lo], [v_hi])[0]
        p_out = 1.0 - fs.sum()
        if p_out < 1e-12:  # rounding: the box lies inside
            fs, p_out = fs / fs.sum(), 0.0
        p = np.zeros(self.n_cells + 1)
        p[: self.n_cells] = np.outer(fs, fv / fv.sum()).ravel()
        p[self.outside] = p_out
        return p

    def position_marginal(self, p_cells: NDArray[np.float64]) -> NDArray[np.float64]:
        """Sum a distribution over cells (``..., n_cells + 1``) to positions (``..., n_s``)."""
        inside = p_cells[..., : self.n_cells]
        return inside.reshape(*inside.shape[:-1], self.n_s, self.n_v).sum(axis=-1)


@dataclass(frozen=True, slots=True)
class InputPartition:
    """Uniform partition of the normalised input ``u`` into cells.

    Parameters
    ----------
    u_range : (float, float)
        Input range (dimensionless), default [-1, 1].
    n_u : int
        Number of input cells (default 6).
    """

    u_range: tuple[float, float] = (-1.0, 1.0)
    n_u: int = 6

    def __post_init__(self) -> None:
        object.__setattr__(self, "u_range", check_interval("u_range", *self.u_range))
        check_count("n_u", self.n_u)

    @property
    def edges(self) -> NDArray[np.float64]:
        """Cell edges, shape (n_u + 1,)."""
        return np.linspace(self.u_range[0], self.u_range[1], self.n_u + 1)

    @property
    def centres(self) -> NDArray[np.float64]:
        """Cell centres, shape (n_u,)."""
        e = self.edges
        return 0.5 * (e[:-1] + e[1:])


@dataclass(frozen=True, slots=True)
class LateralStrips:
    """Lateral deviation from the path, independent of (s, v): strips with weights.

    Strips are listed from left to right across the direction of travel and are centred
    on ``offset_m`` (left positive). Strip ``k`` covers
    ``d in [d_hi - (k+1) width_m, d_hi - k width_m]`` with ``d_hi = offset_m + n width_m / 2``.

    Parameters
    ----------
    width_m : float
        Width of one strip [m].
    p_strip : array_like
        Probability of each strip (entries in [0, 1], sum 1).
    offset_m : float
        Lateral offset of the centre of the strips from the path [m].
    """

    width_m: float
    p_strip: tuple[float, ...]
    offset_m: float = 0.0

    def __post_init__(self) -> None:
        check_positive("width_m", self.width_m)
        p = check_probability_vector("p_strip", self.p_strip)
        object.__setattr__(self, "p_strip", tuple(float(x) for x in p))
        object.__setattr__(self, "offset_m", float(self.offset_m))

    @classmethod
    def car(cls) -> "LateralStrips":
        """Car: 4 strips of 0.5 m with weights [1, 2, 2, 1] / 6 (docs/scenarios.md)."""
        return cls(0.5, tuple(np.array([1, 2, 2, 1]) / 6))

    @classmethod
    def bicycle(cls) -> "LateralStrips":
        """Bicycle: 7 strips of 0.5 m with weights [0, 0, 0, 0, 1, 2, 3] / 6 (rides at the right edge)."""
        return cls(0.5, tuple(np.array([0, 0, 0, 0, 1, 2, 3]) / 6))

    @property
    def n_strips(self) -> int:
        """Number of strips."""
        return len(self.p_strip)

    def bounds_m(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Lateral bounds ``(d_lo, d_hi)`` [m] of every strip, left strip first."""
        top = self.offset_m + 0.5 * self.n_strips * self.width_m
        k = np.arange(self.n_strips, dtype=np.float64)
        return top - (k + 1) * self.width_m, top - k * self.width_m
