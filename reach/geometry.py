"""Regions of the plane as unions of axis-aligned boxes; road grids; swept bodies.

A :class:`Regions` holds ``n`` regions, each the union of ``k`` axis-aligned boxes
``[x_lo, x_hi] x [y_lo, y_hi]`` [m]. Two regions intersect when some pair of their boxes
overlaps with positive area (boxes that only touch do not intersect). Swept bodies are
over-approximated (enclosed) by such unions, so an intersection indicator computed here
is conservative: ``bodies intersect  =>  indicator == 1``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from reach._validate import cell_count, check_count, check_finite, check_interval, check_multiple, check_positive
from reach.errors import ReachConfigError
from reach.models import Body
from reach.path import Path

__all__ = ["Regions", "intersection_indicator", "swept_regions", "RoadGrid", "PathGrid"]


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class Regions:
    """``n`` regions, each a union of ``k`` axis-aligned boxes.

    Parameters
    ----------
    boxes_m : array_like, shape (n, k, 4)
        ``[x_lo, y_lo, x_hi, y_hi]`` [m] of every box, ``lo <= hi``.
    """

    boxes_m: NDArray[np.float64]

    def __post_init__(self) -> None:
        boxes = np.array(self.boxes_m, dtype=float)
        if boxes.ndim == 2:
            boxes = boxes[:, None, :]
        if boxes.ndim != 3 or boxes.shape[2] != 4 or boxes.shape[1] < 1 or not np.all(np.isfinite(boxes)):
            raise ReachConfigError("boxes_m", boxes.shape, "finite boxes of shape (n, k >= 1, 4)")
        if np.any(boxes[..., 2] < boxes[..., 0]) or np.any(boxes[..., 3] < boxes[..., 1]):
            raise ReachConfigError("boxes_m", "reversed box", "x_lo <= x_hi and y_lo <= y_hi")
        boxes.setflags(write=False)
        object.__setattr__(self, "boxes_m", boxes)

    @property
    def n_regions(self) -> int:
        """Number of regions."""
        return int(self.boxes_m.shape[0])

    def hulls(self) -> NDArray[np.float64]:
        """Bounding box of every region, shape (n, 4)."""
        b = self.boxes_m
        return np.stack([b[..., 0].min(1), b[..., 1].min(1), b[..., 2].max(1), b[..., 3].max(1)], axis=1)


def _overlap(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Positive-area overlap of boxes ``a (..., 4)`` and ``b (..., 4)`` (broadcast)."""
    return (
        (a[..., 0] < b[..., 2]) & (b[..., 0] < a[..., 2]) & (a[..., 1] < b[..., 3]) & (b[..., 1] < a[..., 3])
    )


def intersection_indicator(a: Regions, b: Regions) -> sp.csr_array:
    """Indicator ``I_ij = 1`` when region ``i`` of ``a`` and region ``j`` of ``b`` intersect.

    Returns
    -------
    scipy.sparse.csr_array, shape (a.n_regions, b.n_regions)
        Entries 1.0 where the regions intersect. The law ``I(a, b) == I(b, a).T`` holds.
    """
    ha, hb = a.hulls(), b.hulls()
    ia, ib = np.nonzero(_overlap(ha[:, None, :], hb[None, :, :]))
    hit = np.zeros(ia.size, dtype=bool)
    chunk = 4096
    for lo in range(0, ia.size, chunk):
        sa = a.boxes_m[ia[lo : lo + chunk]][:, :, None, :]
        sb = b.boxes_m[ib[lo : lo + chunk]][:, None, :, :]
        hit[lo : lo + chunk] = _overlap(sa, sb).any(axis=(1, 2))
    rows, cols = ia[hit], ib[hit]
    return sp.csr_array((np.ones(rows.size), (rows, cols)), shape=(a.n_regions, b.n_regions))


def _body_half_extents(body: Body | None, heading: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    if body is None:
        return np.zeros_like(heading), np.zeros_like(heading)
    c, s = np.abs(np.cos(heading)), np.abs(np.sin(heading))
    hl, hw = 0.5 * body.length_m, 0.5 * body.width_m
    return c * hl + s * hw, s * hl + c * hw


def swept_regions(
    path: Path,
    s_lo_m: ArrayLike,
    s_hi_m: ArrayLike,
    d_lo_m: ArrayLike,
    d_hi_m: ArrayLike,
    body: Body | None = None,
    n_boxes: int = 5,
    step_m: float = 0.25,
) -> Regions:
    """Enclose the body swept over path cells ``[s_lo, s_hi] x [d_lo, d_hi]`` by boxes.

    Each cell's range of ``s`` is split into ``n_boxes`` pieces; each piece gets the
    bounding box of the body (heading along the path) at sample positions spaced at most
    ``step_m`` apart and at both lateral bounds, enlarged by the distance a body corner can
    move between samples:

    .. math:: m = \\tfrac{h}{2}\\,(1 + (|d|_{max} + r_{body})\\, \\kappa_{max}),

    with ``h`` the sample spacing, ``r_body`` the half diagonal and ``kappa_max`` the
    path's maximal heading rate. For fixed ``s`` the body's corners are affine in ``d``, so
    the two lateral bounds suffice. Hence the union contains the swept body.

    Parameters
    ----------
    path : Path
        Reference path.
    s_lo_m, s_hi_m : array_like
        Arc-length bounds of the cells [m].
    d_lo_m, d_hi_m : array_like
        Lateral bounds of the cells [m] (left positive); broadcast with the ``s`` bounds.
    body : Body, optional
        Body with its centre in the cell (None: the cell itself).
    n_boxes : int
        Boxes per cell.
    step_m : float
        Maximal spacing of the sample positions [m].

    Returns
    -------
    Regions
        One region per cell (in the order of the inputs), ``n_boxes`` boxes each.
    """
    n_boxes = check_count("n_boxes", n_boxes)
    step = check_positive("step_m", step_m)
    s_lo, s_hi, d_lo, d_hi = (np.atleast_1d(np.asarray(x, dtype=float)) for x in (s_lo_m, s_hi_m, d_lo_m, d_hi_m))
    s_lo, s_hi, d_lo, d_hi = np.broadcast_arrays(s_lo, s_hi, d_lo, d_hi)
    m = max(1, int(np.ceil(float(np.max(s_hi - s_lo)) / (n_boxes * step))))
    frac = np.linspace(0.0, 1.0, n_boxes * m + 1)
    s = s_lo[:, None] + (s_hi - s_lo)[:, None] * frac[None, :]  # (n, n_pts)
    h = (s_hi - s_lo) / (n_boxes * m)
    radius = 0.0 if body is None else body.half_diagonal_m
    d_max = np.maximum(np.abs(d_lo), np.abs(d_hi))
    margin = 0.5 * h * (1.0 + (d_max + radius) * path.max_heading_rate_1pm)
    xy, heading = path.pose(s)
    hx, hy = _body_half_extents(body, heading)
    normal = np.stack([-np.sin(heading), np.cos(heading)], axis=-1)
    lows, highs = [], []
    for d in (d_lo, d_hi):
        centre = xy + d[:, None, None] * normal
        lows.append(centre - np.stack([hx, hy], axis=-1))
        highs.append(centre + np.stack([hx, hy], axis=-1))
    low = np.minimum(*lows)
    high = np.maximum(*highs)
    # piece j uses samples j*m .. (j+1)*m
    idx = np.arange(n_boxes)[:, None] * m + np.arange(m + 1)[None, :]  # (n_boxes, m + 1)
    box_lo = low[:, idx, :].min(axis=2) - margin[:, None, None]
    box_hi = high[:, idx, :].max(axis=2) + margin[:, None, None]
    return Regions(np.concatenate([box_lo, box_hi], axis=-1))


@dataclass(frozen=True, slots=True)
class RoadGrid:
    """Rectangular road grid with axis-aligned cells; rows lateral (y), columns forward (x).

    Cell ``(row, col)`` has flat index ``row * n_x + col`` and covers
    ``[x0 + col dx, x0 + (col+1) dx] x [y0 + row dy, y0 + (row+1) dy]``; arrays over the
    grid reshape to ``(n_y, n_x)``.

    Parameters
    ----------
    x_range_m, y_range_m : (float, float)
        Extent of the grid [m].
    cell_x_m, cell_y_m : float
        Cell size [m]; must divide the extent.

    Notes
    -----
    :meth:`highway` is the paper's 11 x 39 grid of Example 1.
    """

    x_range_m: tuple[float, float]
    y_range_m: tuple[float, float]
    cell_x_m: float
    cell_y_m: float

    def __post_init__(self) -> None:
        x = check_interval("x_range_m", *self.x_range_m)
        y = check_interval("y_range_m", *self.y_range_m)
        check_multiple("cell_x_m", x[1] - x[0], check_positive("cell_x_m", self.cell_x_m))
        check_multiple("cell_y_m", y[1] - y[0], check_positive("cell_y_m", self.cell_y_m))
        object.__setattr__(self, "x_range_m", x)
        object.__setattr__(self, "y_range_m", y)

    @classmethod
    def highway(cls, x0_m: float = 0.0) -> "RoadGrid":
        """The paper's 11 x 39 highway grid: y in [-11, 11] m in 2 m rows, 39 columns of 3.5 m from ``x0_m``."""
        x0 = check_finite("x0_m", x0_m)
        return cls((x0, x0 + 39 * 3.5), (-11.0, 11.0), 3.5, 2.0)

    @property
    def n_x(self) -> int:
        """Number of columns (forward)."""
        return cell_count(self.x_range_m, self.cell_x_m)

    @property
    def n_y(self) -> int:
        """Number of rows (lateral)."""
        return cell_count(self.y_range_m, self.cell_y_m)

    @property
    def shape(self) -> tuple[int, int]:
        """``(n_y, n_x)``."""
        return self.n_y, self.n_x

    def cell_boxes(self) -> NDArray[np.float64]:
        """``[x_lo, y_lo, x_hi, y_hi]`` of every cell, shape (n_y * n_x, 4)."""
        row, col = np.divmod(np.arange(self.n_y * self.n_x), self.n_x)
        x_lo = self.x_range_m[0] + col * self.cell_x_m
        y_lo = self.y_range_m[0] + row * self.cell_y_m
        return np.stack([x_lo, y_lo, x_lo + self.cell_x_m, y_lo + self.cell_y_m], axis=1)

    def regions(self) -> Regions:
        """The cells as regions (one box each)."""
        return Regions(self.cell_boxes())

    def body_regions(self, body: Body, heading_rad: float = 0.0) -> Regions:
        """Regions swept by ``body`` (fixed heading) while its centre stays in each cell."""
        hx, hy = _body_half_extents(body, np.array(check_finite("heading_rad", heading_rad)))
        pad = np.array([-hx, -hy, hx, hy])
        return Regions(self.cell_boxes() + pad)


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class PathGrid:
    """Grid of cells along a path: ``[s_lo, s_hi]`` x lateral ``[d_lo, d_hi]``.

    Cell ``(row, col)`` (row lateral, from ``d_range_m[0]`` up; column along the path) has
    flat index ``row * n_s + col``; arrays reshape to ``(n_d, n_s)``.

    Parameters
    ----------
    path : Path
        Reference path (e.g. the ego's planned path of Example 2).
    s_range_m : (float, float)
        Arc-length extent [m], within ``[0, path.length_m]``.
    d_range_m : (float, float)
        Lateral extent [m] (left positive).
    ds_m, dd_m : float
        Cell size along and across the path [m]; must divide the extents.
    """

    path: Path
    s_range_m: tuple[float, float]
    d_range_m: tuple[float, float]
    ds_m: float
    dd_m: float

    def __post_init__(self) -> None:
        if not isinstance(self.path, Path):
            raise ReachConfigError("path", self.path, "a Path")
        s = check_interval("s_range_m", *self.s_range_m)
        d = check_interval("d_range_m", *self.d_range_m)
        if s[0] < 0.0 or s[1] > self.path.length_m + 1e-9:
            raise ReachConfigError("s_range_m", self.s_range_m, f"a range within [0, {self.path.length_m:g}] m")
        check_multiple("ds_m", s[1] - s[0], check_positive("ds_m", self.ds_m))
        check_multiple("dd_m", d[1] - d[0], check_positive("dd_m", self.dd_m))
        object.__setattr__(self, "s_range_m", s)
        object.__setattr__(self, "d_range_m", d)

    @property
    def n_s(self) -> int:
        """Number of cells along the path."""
        return cell_count(self.s_range_m, self.ds_m)

    @property
    def n_d(self) -> int:
        """Number of cells across the path."""
        return cell_count(self.d_range_m, self.dd_m)

    @property
    def shape(self) -> tuple[int, int]:
        """``(n_d, n_s)``."""
        return self.n_d, self.n_s

    def _cells(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        row, col = np.divmod(np.arange(self.n_d * self.n_s), self.n_s)
        s_lo = self.s_range_m[0] + col * self.ds_m
        d_lo = self.d_range_m[0] + row * self.dd_m
        return s_lo, s_lo + self.ds_m, d_lo, d_lo + self.dd_m

    def regions(self) -> Regions:
        """Boxes enclosing every cell."""
        return swept_regions(self.path, *self._cells())

    def body_regions(self, body: Body) -> Regions:
        """Boxes enclosing ``body`` (heading along the path) with its centre anywhere in each cell."""
        return swept_regions(self.path, *self._cells(), body=body)

    def cell_of(self, s_m: ArrayLike, d_m: ArrayLike = 0.0) -> NDArray[np.int64]:
        """Flat cell index of path coordinates; ``-1`` outside the grid."""
        s = np.asarray(s_m, dtype=float)
        d = np.asarray(d_m, dtype=float)
        col = np.floor((s - self.s_range_m[0]) / self.ds_m).astype(np.int64)
        row = np.floor((d - self.d_range_m[0]) / self.dd_m).astype(np.int64)
        inside = (col >= 0) & (col < self.n_s) & (row >= 0) & (row < self.n_d)
        return np.where(inside, row * self.n_s + col, -1)

    def plan_occupancy(self, s_m: ArrayLike, d_m: ArrayLike = 0.0) -> NDArray[np.float64]:
        """Probability per cell and interval of a deterministic plan: the share of time in each cell.

        Parameters
        ----------
        s_m : array_like, shape (n_steps, n_instants)
            Planned arc length at equally spaced instants of every interval [m].
        d_m : array_like, broadcastable to ``s_m``
            Planned lateral offset [m] (default on the path).

        Returns
        -------
        ndarray, shape (n_steps, n_d * n_s)
            Rows sum to the share of instants inside the grid (<= 1); the ``p_ego`` input of
            :func:`reach.collision_probability`.
        """
        s = np.asarray(s_m, dtype=float)
        if s.ndim != 2 or s.shape[1] < 1:
            raise ReachConfigError("s_m", s.shape, "shape (n_steps, n_instants)")
        cells = self.cell_of(s, np.broadcast_to(np.asarray(d_m, dtype=float), s.shape))
        n = self.n_d * self.n_s
        rows = np.repeat(np.arange(s.shape[0]), s.shape[1])
        flat = cells.ravel()
        keep = flat >= 0
        out = np.zeros((s.shape[0], n))
        np.add.at(out, (rows[keep], flat[keep]), 1.0 / s.shape[1])
        return out
