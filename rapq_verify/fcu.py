"""Feasibility check unit (FCU): collision queries of the tracked ego against the high-risk set.

The paper's FCU (Section IV) checks, every :math:`\\tau_{FCU} \\ll \\tau_{env}`, whether the
tracked vehicle's future footprint meets the high-risk set :math:`R_h` predicted from the
latest preview; an infeasible plan sets :math:`\\Delta = +` and triggers a replan.

Here both sides live in **space-time** ``(x_m, y_m, t_s)``: a high-risk cell valid during
``[t_start_s, t_end_s]`` is an axis-aligned box whose third side is that interval; the ego
at sample time ``t`` is an oriented box (yaw about the vertical) of vanishing thickness at
height ``t``. One FCL broad-phase manager over the risk boxes then answers every
"footprint at time t overlaps a cell that is high-risk at time t" query in one
query. A numpy pre-filter decides every pair it can decide for certain and leaves FCL only
the others: each box's validity interval is matched to the time-ordered samples by binary
search and their space-time bounds must meet; a pair that a separating axis parts by more
than a millimetre does not touch, and one whose footprint, shrunk by a millimetre on every
side, still overlaps the box, at a time more than a microsecond inside the box's interval,
touches. Only pairs within those margins of touching go to FCL's narrow phase, where its
verdict is the one reported; FCL and the separating-axis test agree far inside the margins
(``tests/rapq_verify/test_fcu.py``), so the pre-filter never changes a verdict. The collision
objects are long-lived: those of an :math:`R_h`'s boxes are made when first needed and kept
until the next :math:`R_h` (the broad phase of one risk set, built once per RAU update); the
footprints' are pooled by size and moved in place (their transforms updated).

:func:`overlaps_exact` is the independent reference (separating-axis theorem for two
rectangles, plus interval overlap in time); the tests compare the two on random boxes.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import fcl
import numpy as np

from ._validate import probability
from .errors import ConfigError

__all__ = ["RiskSet", "Footprints", "Witness", "FeasibilityResult", "FeasibilityChecker", "overlaps_exact"]

_SLAB_S = 1e-9  # half-thickness in time of an instantaneous footprint


def _array(name: str, value: object, n: int | None = None, ndim: int = 1) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(name, value, f"an array of {n if n is not None else ''} real numbers".replace("  ", " ")) from None
    if arr.ndim != ndim or (n is not None and arr.shape[0] != n):
        want = f"{n} values" if n is not None else f"a {ndim}-d array"
        raise ConfigError(name, arr.shape, want)
    if not np.isfinite(arr).all():
        raise ConfigError(name, "non-finite entries", "finite numbers")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, slots=True)
class RiskSet:
    """The high-risk set :math:`R_h`: axis-aligned cell boxes, each valid over a time interval.

    Attributes
    ----------
    t_start_s, t_end_s : ndarray, shape (N,)
        Validity interval of each box, ``t_start_s <= t_end_s``.
    x_min_m, x_max_m, y_min_m, y_max_m : ndarray, shape (N,)
        The box, ``min < max``.
    p_collision : ndarray, shape (N,)
        Probability that entering the box during its interval means a collision.
    cells : ndarray of int, shape (N, 2)
        Grid cell ``(row, col)`` of each box (``-1`` if not from a grid).
    """

    t_start_s: np.ndarray
    t_end_s: np.ndarray
    x_min_m: np.ndarray
    x_max_m: np.ndarray
    y_min_m: np.ndarray
    y_max_m: np.ndarray
    p_collision: np.ndarray
    cells: np.ndarray

    def __post_init__(self) -> None:
        n = len(_array("risk_set.t_start_s", self.t_start_s))
        for name in ("t_start_s", "t_end_s", "x_min_m", "x_max_m", "y_min_m", "y_max_m", "p_collision"):
            object.__setattr__(self, name, _array(f"risk_set.{name}", getattr(self, name), n))
        raw = _array("risk_set.cells", self.cells, ndim=np.ndim(self.cells))
        if raw.size % 2 or np.any(raw != np.round(raw)) or np.any(np.abs(raw) > 2**31):
            raise ConfigError("risk_set.cells", self.cells, f"({n}, 2) integer cell indices")
        cells = raw.astype(np.int64).reshape(-1, 2)
        if cells.shape[0] != n:
            raise ConfigError("risk_set.cells", cells.shape, f"({n}, 2) cell indices")
        cells.setflags(write=False)
        object.__setattr__(self, "cells", cells)
        for lo, hi in (("t_start_s", "t_end_s"), ("x_min_m", "x_max_m"), ("y_min_m", "y_max_m")):
            bad = getattr(self, lo) > getattr(self, hi) if lo == "t_start_s" else getattr(self, lo) >= getattr(self, hi)
            if bad.any():
                i = int(np.argmax(bad))
                raise ConfigError(f"risk_set.{lo}[{i}]", float(getattr(self, lo)[i]),
                                  f"a value below {hi}[{i}] = {float(getattr(self, hi)[i])}")
        if np.any((self.p_collision < 0) | (self.p_collision > 1)):
            i = int(np.argmax((self.p_collision < 0) | (self.p_collision > 1)))
            raise ConfigError(f"risk_set.p_collision[{i}]", float(self.p_collision[i]), "a probability in [0, 1]")

    def __len__(self) -> int:
        return int(self.t_start_s.shape[0])

    @classmethod
    def empty(cls) -> "RiskSet":
        """The empty high-risk set (one shared instance: its arrays are read-only)."""
        return _empty_risk_set()


@functools.cache
def _empty_risk_set() -> RiskSet:
    z = np.zeros(0)
    return RiskSet(z, z, z, z, z, z, z, np.zeros((0, 2), dtype=np.int64))


@dataclass(frozen=True, slots=True)
class Footprints:
    """The ego's footprint at sample times: oriented boxes ``length_m x width_m``.

    Attributes
    ----------
    t_s, x_m, y_m, yaw_rad : ndarray, shape (T,)
        Sample times, centre positions and headings.
    length_m, width_m : ndarray, shape (T,)
        Box sizes per sample (a reach tube's hull grows along the horizon).
    """

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    length_m: np.ndarray
    width_m: np.ndarray

    def __post_init__(self) -> None:
        t = _array("footprints.t_s", self.t_s)
        n = t.shape[0]
        object.__setattr__(self, "t_s", t)
        for name in ("x_m", "y_m", "yaw_rad"):
            object.__setattr__(self, name, _array(f"footprints.{name}", getattr(self, name), n))
        for name in ("length_m", "width_m"):
            arr = _array(f"footprints.{name}", getattr(self, name), ndim=np.ndim(getattr(self, name)))
            if arr.shape != (n,):
                try:
                    arr = np.broadcast_to(arr, (n,)).copy()
                except ValueError:
                    raise ConfigError(f"footprints.{name}", arr.shape, f"one size or {n} sizes") from None
                arr.setflags(write=False)
            if (arr <= 0).any():
                raise ConfigError(f"footprints.{name}", float(arr.min()), "positive sizes")
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


@dataclass(frozen=True, slots=True)
class Witness:
    """The first violation: when, where, and how likely.

    Attributes
    ----------
    time_s : float
        Sample time of the first footprint that meets a high-risk box above threshold.
    footprint_index, box_index : int
    cell : tuple of (row, col)
    p_collision : float
    ego_xy_m : tuple of float
    """

    time_s: float
    footprint_index: int
    box_index: int
    cell: tuple[int, int]
    p_collision: float
    ego_xy_m: tuple[float, float]


@dataclass(frozen=True, slots=True)
class FeasibilityResult:
    """Outcome of one feasibility check.

    Attributes
    ----------
    feasible : bool
        ``False`` sets :math:`\\Delta = +` (replan).
    p_violation : float
        Largest collision probability among all overlapping (footprint, box) pairs (0 if none).
    witness : Witness or None
        The earliest overlap above ``p_threshold``.
    n_overlaps : int
        Number of overlapping pairs (any probability).
    pairs : ndarray of int, shape (n_overlaps, 2)
        ``(footprint_index, box_index)`` of every overlap, sorted by time.
    p_threshold : float
    """

    feasible: bool
    p_violation: float
    witness: Witness | None
    n_overlaps: int
    pairs: np.ndarray = field(repr=False)
    p_threshold: float = 0.0


def _rotation_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class _RiskIndex:
    """The broad phase of one :class:`RiskSet`, built once per risk set: box centres and half
    sizes, and each box's FCL object, made when a check first needs it and kept."""

    __slots__ = ("bx", "by", "cx", "cy", "objects", "risk")

    def __init__(self, risk: RiskSet) -> None:
        self.risk = risk
        self.cx, self.cy = (risk.x_min_m + risk.x_max_m) / 2, (risk.y_min_m + risk.y_max_m) / 2
        self.bx, self.by = (risk.x_max_m - risk.x_min_m) / 2, (risk.y_max_m - risk.y_min_m) / 2
        self.objects: dict[int, fcl.CollisionObject] = {}

    def object(self, i: int) -> fcl.CollisionObject:
        obj = self.objects.get(i)
        if obj is None:
            r = self.risk
            size = (float(r.x_max_m[i] - r.x_min_m[i]), float(r.y_max_m[i] - r.y_min_m[i]),
                    float(max(r.t_end_s[i] - r.t_start_s[i], 2 * _SLAB_S)))
            centre = np.array([self.cx[i], self.cy[i], (r.t_end_s[i] + r.t_start_s[i]) / 2])
            obj = self.objects[i] = fcl.CollisionObject(fcl.Box(*size), fcl.Transform(np.eye(3), centre))
        return obj


class FeasibilityChecker:
    """Reusable FCL checker; keeps its collision objects between calls.

    The boxes of the last few risk sets checked keep their FCL objects (:class:`_RiskIndex`,
    one per :math:`R_h`, found by identity); footprint objects are pooled by size and moved.

    Parameters
    ----------
    p_threshold : float
        :math:`\\Delta = +` when an overlap's collision probability exceeds this.
    """

    _KEEP = 4       # risk sets whose objects are kept (a run checks one R_h at a time)

    def __init__(self, p_threshold: float = 0.1) -> None:
        self.p_threshold = probability("p_threshold", p_threshold)
        self._indices: list[_RiskIndex] = []
        self._foot_pool: dict[tuple[float, float], list[fcl.CollisionObject]] = {}
        # the request of the broad-phase callback (contacts enabled): its box-box test decides touching boxes alike
        self._request = fcl.CollisionRequest(num_max_contacts=8, enable_contact=True)
        self.n_narrow = 0          # pairs handed to FCL's narrow phase so far (a diagnostic)

    def _index(self, risk: RiskSet) -> _RiskIndex:
        for index in self._indices:
            if index.risk is risk:
                return index
        index = _RiskIndex(risk)
        self._indices = [index] + self._indices[:self._KEEP - 1]
        return index

    def check(self, footprints: Footprints, risk: RiskSet) -> FeasibilityResult:
        """Check every footprint against every high-risk box valid at its time."""
        if not isinstance(footprints, Footprints):
            raise ConfigError("footprints", type(footprints).__name__, "a Footprints instance")
        if not isinstance(risk, RiskSet):
            raise ConfigError("risk", type(risk).__name__, "a RiskSet instance")
        none = FeasibilityResult(True, 0.0, None, 0, np.zeros((0, 2), dtype=np.int64), self.p_threshold)
        if len(footprints) == 0 or len(risk) == 0:
            return none
        index = self._index(risk)
        f_idx, b_idx = _candidate_pairs(footprints, risk)
        near, sure = _classify(footprints, index, f_idx, b_idx)
        if not near.any():
            return none
        ask = near & ~sure
        if ask.any():
            sure[ask] = self._narrow(footprints, index, f_idx[ask], b_idx[ask])    # FCL's verdict
        keep = np.flatnonzero(sure)
        f_idx, b_idx = f_idx[keep], b_idx[keep]
        order = np.lexsort((b_idx, f_idx, footprints.t_s[f_idx]))
        pairs = np.empty((keep.size, 2), dtype=np.int64)
        pairs[:, 0], pairs[:, 1] = f_idx[order], b_idx[order]
        return _result(footprints, risk, pairs, self.p_threshold)

    def _narrow(self, footprints: Footprints, index: _RiskIndex, feet: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        """FCL's verdict on each pair ``(feet[i], boxes[i])``: one box-box narrow-phase query each."""
        self.n_narrow += int(feet.size)
        used: dict[tuple[float, float], int] = {}
        placed: dict[int, fcl.CollisionObject] = {}
        out = np.zeros(feet.size, dtype=bool)
        for i, (f, b) in enumerate(zip(feet.tolist(), boxes.tolist(), strict=True)):
            obj = placed.get(f)
            if obj is None:
                key = (float(footprints.length_m[f]), float(footprints.width_m[f]))
                same = self._foot_pool.setdefault(key, [])
                j = used.get(key, 0)
                used[key] = j + 1
                tf = fcl.Transform(_rotation_z(float(footprints.yaw_rad[f])),
                                   np.array([footprints.x_m[f], footprints.y_m[f], footprints.t_s[f]]))
                if j < len(same):
                    obj = same[j]
                    obj.setTransform(tf)
                else:
                    obj = fcl.CollisionObject(fcl.Box(key[0], key[1], 2 * _SLAB_S), tf)
                    same.append(obj)
                placed[f] = obj
            out[i] = fcl.collide(obj, index.object(b), self._request, fcl.CollisionResult()) > 0
        return out


def _candidates(footprints: Footprints, risk: RiskSet) -> np.ndarray:
    """(T, N) mask of (footprint, box) pairs whose axis-aligned space-time bounds meet."""
    r = 0.5 * np.hypot(footprints.length_m, footprints.width_m)[:, None]
    t = footprints.t_s[:, None]
    x = footprints.x_m[:, None]
    y = footprints.y_m[:, None]
    return ((risk.t_start_s[None, :] <= t + _SLAB_S) & (t - _SLAB_S <= risk.t_end_s[None, :])
            & (risk.x_min_m[None, :] <= x + r) & (x - r <= risk.x_max_m[None, :])
            & (risk.y_min_m[None, :] <= y + r) & (y - r <= risk.y_max_m[None, :]))


def _candidate_pairs(footprints: Footprints, risk: RiskSet) -> tuple[np.ndarray, np.ndarray]:
    """Footprint and box indices of the ``True`` entries of :func:`_candidates`, in any order.

    Footprints sampled in time order (as every tracked run is) are matched to each box's
    validity interval by binary search, and only those pairs are tested in space: the same
    comparisons as :func:`_candidates` on a few pairs per box instead of all of them.
    """
    t = footprints.t_s
    if t.size > 1 and np.any(t[1:] < t[:-1]):
        f_idx, b_idx = np.nonzero(_candidates(footprints, risk))
        return f_idx, b_idx
    # t_start <= t + slab and t - slab <= t_end: both sides are monotone in t, so each box
    # meets a contiguous run [lo, hi) of the sorted footprints
    lo = np.searchsorted(t + _SLAB_S, risk.t_start_s, side="left")
    hi = np.searchsorted(t - _SLAB_S, risk.t_end_s, side="right")
    counts = np.maximum(hi - lo, 0)
    b = np.repeat(np.arange(len(risk)), counts)
    f = np.repeat(lo - np.cumsum(counts) + counts, counts) + np.arange(b.size)
    r = 0.5 * np.hypot(footprints.length_m, footprints.width_m)          # per footprint, then per pair
    x, y = footprints.x_m, footprints.y_m
    near = ((risk.x_min_m[b] <= (x + r)[f]) & ((x - r)[f] <= risk.x_max_m[b])
            & (risk.y_min_m[b] <= (y + r)[f]) & ((y - r)[f] <= risk.y_max_m[b]))
    return f[near], b[near]


_SAT_MARGIN_M = 1e-3
"""The pre-filter's spatial margin: a pair parted by more than this is apart, one that overlaps with the
footprint shrunk by this is in contact; FCL's box-box test agrees with the separating-axis test to far
below it (``tests/rapq_verify/test_fcu.py``: beyond 1e-6 m)."""

_TIME_MARGIN_S = 1e-6
"""A pair decided in contact without FCL has its sample time this far inside the box's interval."""


def _classify(footprints: Footprints, index: _RiskIndex, f: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Of the pairs ``(f[i], b[i])`` (met in time): ``near``, those whose rectangles, the footprint grown by
    :data:`_SAT_MARGIN_M`, no separating axis parts (every pair FCL can find in contact), and ``sure``,
    those in contact beyond doubt (the footprint shrunk by the margin overlaps, the sample time is
    :data:`_TIME_MARGIN_S` inside the box's interval); FCL decides ``near & ~sure``.

    One separating-axis evaluation serves both: along each of the four axes the gap (centre
    distance minus the two half extents) is compared with the margin's own projection, ``m (|c| + |s|)``
    on the box's axes and ``m`` on the footprint's.
    """
    yaw = footprints.yaw_rad[f]
    cs, sn = np.cos(yaw), np.sin(yaw)
    c, s = np.abs(cs), np.abs(sn)
    hl, hw = footprints.length_m[f] / 2, footprints.width_m[f] / 2
    dx, dy = index.cx[b] - footprints.x_m[f], index.cy[b] - footprints.y_m[f]
    bx, by = index.bx[b], index.by[b]
    gap_box = np.maximum(np.abs(dx) - (bx + hl * c + hw * s), np.abs(dy) - (by + hl * s + hw * c))
    gap_foot = np.maximum(np.abs(dx * cs + dy * sn) - (hl + bx * c + by * s),
                          np.abs(dy * cs - dx * sn) - (hw + bx * s + by * c))
    m_box = _SAT_MARGIN_M * (c + s)
    near = (gap_box <= m_box) & (gap_foot <= _SAT_MARGIN_M)
    t, risk = footprints.t_s[f], index.risk
    sure = near & (gap_box <= -m_box) & (gap_foot <= -_SAT_MARGIN_M) & (hl > _SAT_MARGIN_M) & (hw > _SAT_MARGIN_M) \
        & (risk.t_start_s[b] + _TIME_MARGIN_S <= t) & (t <= risk.t_end_s[b] - _TIME_MARGIN_S)
    return near, sure


def _result(footprints: Footprints, risk: RiskSet, pairs: np.ndarray, p_threshold: float) -> FeasibilityResult:
    if pairs.shape[0] == 0:
        return FeasibilityResult(True, 0.0, None, 0, pairs, p_threshold)
    p = risk.p_collision[pairs[:, 1]]
    above = np.nonzero(p > p_threshold)[0]
    witness = None
    if above.size:
        f, b = (int(v) for v in pairs[above[0]])
        witness = Witness(time_s=float(footprints.t_s[f]), footprint_index=f, box_index=b,
                          cell=(int(risk.cells[b, 0]), int(risk.cells[b, 1])), p_collision=float(risk.p_collision[b]),
                          ego_xy_m=(float(footprints.x_m[f]), float(footprints.y_m[f])))
    return FeasibilityResult(feasible=witness is None, p_violation=float(p.max()), witness=witness,
                             n_overlaps=int(pairs.shape[0]), pairs=pairs, p_threshold=p_threshold)


def overlaps_exact(footprints: Footprints, risk: RiskSet) -> np.ndarray:
    """Reference: boolean (T, N) matrix of overlaps by the separating-axis theorem.

    Footprint ``j`` and box ``i`` overlap when ``t_start_s[i] <= t_s[j] <= t_end_s[i]`` and
    the oriented rectangle and the axis-aligned rectangle are not separated along any of
    the four edge normals (two of each rectangle).
    """
    t = footprints.t_s[:, None]
    in_time = (risk.t_start_s[None, :] <= t + _SLAB_S) & (t - _SLAB_S <= risk.t_end_s[None, :])
    c, s = np.cos(footprints.yaw_rad)[:, None], np.sin(footprints.yaw_rad)[:, None]
    hl, hw = footprints.length_m[:, None] / 2, footprints.width_m[:, None] / 2
    dx = (risk.x_min_m + risk.x_max_m)[None, :] / 2 - footprints.x_m[:, None]
    dy = (risk.y_min_m + risk.y_max_m)[None, :] / 2 - footprints.y_m[:, None]
    bx, by = (risk.x_max_m - risk.x_min_m)[None, :] / 2, (risk.y_max_m - risk.y_min_m)[None, :] / 2
    # box axes (x, y): footprint's projected half extent
    sep_x = np.abs(dx) > bx + hl * np.abs(c) + hw * np.abs(s)
    sep_y = np.abs(dy) > by + hl * np.abs(s) + hw * np.abs(c)
    # footprint axes u = (c, s), v = (-s, c): box's projected half extent
    sep_u = np.abs(dx * c + dy * s) > hl + bx * np.abs(c) + by * np.abs(s)
    sep_v = np.abs(-dx * s + dy * c) > hw + bx * np.abs(s) + by * np.abs(c)
    return in_time & ~(sep_x | sep_y | sep_u | sep_v)
