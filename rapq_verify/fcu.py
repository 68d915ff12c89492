"""Feasibility check unit (FCU): collision queries of the tracked ego against the high-risk set.

The paper's FCU (Section IV) checks, every :math:`\\tau_{FCU} \\ll \\tau_{env}`, whether the
tracked vehicle's future footprint meets the high-risk set :math:`R_h` predicted from the
latest preview; an infeasible plan sets :math:`\\Delta = +` and triggers a replan.

Here both sides live in **space-time** ``(x_m, y_m, t_s)``: a high-risk cell valid during
``[t_start_s, t_end_s]`` is an axis-aligned box whose third side is that interval; the ego
at sample time ``t`` is an oriented box (yaw about the vertical) of vanishing thickness at
height ``t``. One FCL broad-phase manager over the risk boxes then answers every
"footprint at time t overlaps a cell that is high-risk at time t" query in one
``collide`` call. A numpy pre-filter hands FCL only the footprints and boxes of pairs that
may touch: each box's validity interval is matched to the time-ordered samples by binary
search, their space-time bounds must meet, and no separating axis may part them by more
than a millimetre. The collision objects and geometries are pooled and reused between
checks (their transforms updated).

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


class FeasibilityChecker:
    """Reusable FCL checker; keeps pools of collision objects between calls.

    Parameters
    ----------
    p_threshold : float
        :math:`\\Delta = +` when an overlap's collision probability exceeds this.
    """

    def __init__(self, p_threshold: float = 0.1) -> None:
        self.p_threshold = probability("p_threshold", p_threshold)
        self._box_pool: dict[tuple[float, float, float], list[tuple[fcl.Box, fcl.CollisionObject]]] = {}
        self._foot_pool: dict[tuple[float, float, float], list[tuple[fcl.Box, fcl.CollisionObject]]] = {}

    def _objects(self, pool: dict, sizes: np.ndarray, centres: np.ndarray,
                 yaws: np.ndarray | None) -> list[tuple[fcl.Box, fcl.CollisionObject]]:
        """Collision objects for the boxes, reusing pooled objects of the same size."""
        used: dict[tuple[float, float, float], int] = {}
        objs = []
        for i in range(sizes.shape[0]):
            key = (float(sizes[i, 0]), float(sizes[i, 1]), float(sizes[i, 2]))
            same = pool.setdefault(key, [])
            j = used.get(key, 0)
            used[key] = j + 1
            tf = fcl.Transform(_rotation_z(float(yaws[i])) if yaws is not None else np.eye(3), centres[i])
            if j < len(same):
                same[j][1].setTransform(tf)
            else:
                geom = fcl.Box(*key)  # one geometry per object: contacts name their geometry
                same.append((geom, fcl.CollisionObject(geom, tf)))
            objs.append(same[j])
        return objs

    def check(self, footprints: Footprints, risk: RiskSet) -> FeasibilityResult:
        """Check every footprint against every high-risk box valid at its time."""
        if not isinstance(footprints, Footprints):
            raise ConfigError("footprints", type(footprints).__name__, "a Footprints instance")
        if not isinstance(risk, RiskSet):
            raise ConfigError("risk", type(risk).__name__, "a RiskSet instance")
        none = FeasibilityResult(True, 0.0, None, 0, np.zeros((0, 2), dtype=np.int64), self.p_threshold)
        if len(footprints) == 0 or len(risk) == 0:
            return none
        # numpy pre-filter: only footprints and boxes of pairs whose space-time AABBs (a
        # footprint's: its circumscribed square) meet, and that no separating axis parts by
        # more than a millimetre, are handed to FCL; no other pair can collide.
        f_idx, b_idx = _candidate_pairs(footprints, risk)
        near = _touching(footprints, risk, f_idx, b_idx)
        f_idx, b_idx = f_idx[near], b_idx[near]
        if f_idx.size == 0:
            return none
        return _result(footprints, risk, self._collide(footprints, risk, np.unique(f_idx), np.unique(b_idx)),
                       self.p_threshold)

    def _collide(self, footprints: Footprints, risk: RiskSet, feet: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        """``(footprint, box)`` index pairs of the footprints ``feet`` and boxes ``boxes`` that FCL finds in
        contact, sorted by the footprint's time, then by index."""
        b_sizes = np.column_stack([risk.x_max_m[boxes] - risk.x_min_m[boxes],
                                   risk.y_max_m[boxes] - risk.y_min_m[boxes],
                                   np.maximum(risk.t_end_s[boxes] - risk.t_start_s[boxes], 2 * _SLAB_S)])
        b_centres = np.column_stack([(risk.x_max_m[boxes] + risk.x_min_m[boxes]) / 2,
                                     (risk.y_max_m[boxes] + risk.y_min_m[boxes]) / 2,
                                     (risk.t_end_s[boxes] + risk.t_start_s[boxes]) / 2])
        f_sizes = np.column_stack([footprints.length_m[feet], footprints.width_m[feet],
                                   np.full(feet.size, 2 * _SLAB_S)])
        f_centres = np.column_stack([footprints.x_m[feet], footprints.y_m[feet], footprints.t_s[feet]])
        box_objects = self._objects(self._box_pool, b_sizes, b_centres, None)
        foot_objects = self._objects(self._foot_pool, f_sizes, f_centres, footprints.yaw_rad[feet])
        index = {id(g): ("b", int(i)) for i, (g, _o) in zip(boxes, box_objects)}
        index.update({id(g): ("f", int(i)) for i, (g, _o) in zip(feet, foot_objects)})
        m_boxes = fcl.DynamicAABBTreeCollisionManager()
        m_boxes.registerObjects([o for _g, o in box_objects])
        m_boxes.setup()
        m_feet = fcl.DynamicAABBTreeCollisionManager()
        m_feet.registerObjects([o for _g, o in foot_objects])
        m_feet.setup()
        # every box-box contact names its two geometries; the cap is far above any count here
        request = fcl.CollisionRequest(num_max_contacts=8 * feet.size * boxes.size + 8, enable_contact=True)
        data = fcl.CollisionData(request=request)
        m_feet.collide(m_boxes, data, fcl.defaultCollisionCallback)
        found = set()
        for contact in data.result.contacts:
            k1, i1 = index[id(contact.o1)]
            _k2, i2 = index[id(contact.o2)]
            found.add((i1, i2) if k1 == "f" else (i2, i1))
        return np.array(sorted(found, key=lambda fb: (footprints.t_s[fb[0]], fb[0], fb[1])),
                        dtype=np.int64).reshape(-1, 2)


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
        return np.nonzero(_candidates(footprints, risk))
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
"""Footprints grown by this on every side for :func:`_touching`; FCL's box-box test agrees with the
separating-axis test to far below it (``tests/rapq_verify/test_fcu.py``: beyond 1e-6 m)."""


def _touching(footprints: Footprints, risk: RiskSet, f: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Of the pairs ``(f[i], b[i])`` (met in time), those whose rectangles, the footprint grown by
    :data:`_SAT_MARGIN_M`, no separating axis parts: every pair FCL can find in contact, and
    hardly more (the circumscribed squares of :func:`_candidate_pairs` are far looser)."""
    yaw = footprints.yaw_rad[f]
    c, s = np.abs(np.cos(yaw)), np.abs(np.sin(yaw))
    cs, sn = np.cos(yaw), np.sin(yaw)
    hl = footprints.length_m[f] / 2 + _SAT_MARGIN_M
    hw = footprints.width_m[f] / 2 + _SAT_MARGIN_M
    dx = (risk.x_min_m[b] + risk.x_max_m[b]) / 2 - footprints.x_m[f]
    dy = (risk.y_min_m[b] + risk.y_max_m[b]) / 2 - footprints.y_m[f]
    bx, by = (risk.x_max_m[b] - risk.x_min_m[b]) / 2, (risk.y_max_m[b] - risk.y_min_m[b]) / 2
    return ((np.abs(dx) <= bx + hl * c + hw * s) & (np.abs(dy) <= by + hl * s + hw * c)
            & (np.abs(dx * cs + dy * sn) <= hl + bx * c + by * s)
            & (np.abs(-dx * sn + dy * cs) <= hw + bx * s + by * c))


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
