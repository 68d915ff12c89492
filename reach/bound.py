"""Sound upper bounds of occupancy and collision probabilities: probability-weighted reach boxes.

The Markov chain's cell distributions are estimates: inside a cell the chain forgets where
the state is, so its probabilities are not bounds. This module propagates instead a finite
set of *weighted boxes* ``(alpha, [s_lo, s_hi] x [v_lo, v_hi], m)`` that over-approximates
the participant's stochastic model at the state and the input level:

- **Exact probability splits.** The initial state is uniform on a box, split into
  sub-boxes of exactly known probability; the input ``u`` is drawn uniformly from its
  input cell at every step, split into ``n_input_splits`` sub-intervals of probability
  exactly ``1 / n_input_splits`` each.
- **Sound state enclosure.** For a model whose exact solution is monotone in ``(s0, v0, u)``
  (:attr:`reach.AlthoffLongitudinalModel.exact_monotone`), every state reachable from a
  box under an input in a sub-interval lies in the box spanned by the solutions from the
  lower corner with the lowest input and from the upper corner with the highest input
  (comparison principle), at every instant of the step.
- **Sound input enclosure.** The next input cell is drawn from
  ``(1 - p_r) Gamma_free + p_r Gamma_restricted`` with ``p_r`` the curve restriction at the
  continuous end state: the accepted lateral acceleration level is drawn afresh (exact
  probabilities), and given the level the whole end box is free, restricted or both (exact
  extremes of the speed limit over the box's positions,
  :meth:`reach.DriverModel.speed_limit_range_mps`). The input is
  ``u = edges[alpha] + w U`` with ``U`` uniform and independent of the past, so splitting
  ``U`` stays exact. Two couplings (:attr:`TubeSettings.coupling`):

  - ``"per_cell"`` (default): a box holds one weight ``m[alpha]`` per input cell. The
    children of ``(box, alpha, piece of U)`` get the next cells' weights
    ``m[alpha] / n_input_splits * sum_k p_k column_k[b, alpha]`` with ``column_k`` the free
    or the restricted column when the level's status is certain and their elementwise
    maximum when the box straddles the level's speed limit. That maximum duplicates
    weight, so the weights may sum to more than 1, but no input-cell range widens a box.
  - ``"quantile"``: drawing the next cell by inverse CDF with one uniform ``Q``
    (:class:`_InputSplits`), every piece of ``Q`` gets an exact probability and the range
    of input cells the quantile can take for any input cell of the box's range and any
    admissible status; a box then holds an input-cell range ``[a_lo, a_hi]``. No weight
    is ever duplicated (the weights sum to at most 1), but the ranges widen the boxes.

- **Rounding.** The exact solution is evaluated in floating point, so box corners are off
  by rounding (about 1e-13 m and m/s after 18 steps). Decisions absorb it with a slack of
  :data:`ROUNDING_SLACK` (1e-9): a level's restriction status counts a box as "both" when a
  corner is within the slack of the speed limit, and the contact test enlarges bodies by the
  slack in metres (:func:`reach.contact_table`).
- **Merging and pruning.** Boxes whose lower corners fall in the same quantum
  (``s_quantum_m`` x ``v_quantum_mps``), and for ``"quantile"`` have the same input-cell
  range, are replaced by their hull with the summed weights (per input cell for
  ``"per_cell"``); boxes lighter than ``prune_below`` are dropped and their weight is added
  to every later bound (it may be anywhere). Boxes entirely past the partition's position
  range have left (positions never decrease) and are dropped.

By induction every trajectory of the model belongs, at every instant, to some box whose
weight bounds the probability of the trajectories it holds, so for any target set ``A``

.. math:: P(x(t) \\in A) \\le \\sum_{\\text{boxes } B \\cap A \\ne \\emptyset} m_B + m_{pruned}(t).

Lateral strips are independent of ``(s, v)`` with exact probabilities, so a target given per
(position, strip) is bounded by ``sum_B m_B sum_k p_strip(k) [B meets A_k]``. The weights are
stored per instant on a grid of position bins (:class:`ReachTube`), independent of the target,
so one tube serves every ego plan.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, overload

import numpy as np
from numpy.typing import NDArray

from reach._validate import check_count, check_nonnegative, check_positive
from reach.driver import DriverModel
from reach.errors import ReachConfigError
from reach.path import Path
from reach.prediction import Participant, PredictionSettings

__all__ = ["TubeSettings", "HypothesisTube", "ReachTube", "reach_tube"]

ROUNDING_SLACK = 1e-9
"""Slack [m, m/s] that covers the floating-point rounding of box corners in the tube's decisions."""

Coupling = Literal["per_cell", "quantile"]
"""How a tube carries the input cell (:class:`TubeSettings`): one weight per input cell on a
shared box (``"per_cell"``), or one input-cell range per box coupled by quantiles (``"quantile"``)."""


@dataclass(frozen=True, slots=True)
class TubeSettings:
    """Resolution of the weighted-box over-approximation.

    The defaults take a few seconds (bicycle) and about 10 s (side car, two paths) for
    the T-intersection's 18 steps; finer quanta tighten the bound slowly at a much higher
    cost (docs/reach.md).

    Parameters
    ----------
    n_input_splits : int
        Sub-intervals of equal probability per input cell and step.
    initial_splits : (int, int)
        Sub-boxes of the initial box in position and speed.
    s_quantum_m, v_quantum_mps : float
        Boxes whose lower corners fall in the same quantum [m] x [m/s] are merged into their hull.
    prune_below : float
        Boxes lighter than this are dropped (their weight is added to the bound).
    bin_m : float
        Width of the position bins [m] on which the weights are stored per instant.
    coupling : {"per_cell", "quantile"}
        ``"per_cell"`` (default): a box holds one weight per input cell and its children
        share the box of the states; the next cell's weights are exact where every state
        of the box is free or every state restricted for a level, and the elementwise
        maximum of the free and restricted columns where the box straddles the level's
        speed limit (weights may then sum to more than 1). ``"quantile"``: one input-cell
        range per box, the next cell coupled by quantiles (no weight duplicated, but the
        ranges widen the boxes near the speed limit). docs/reach.md compares them.
    lateral_splits : int
        Sub-strips per lateral strip in the contact test. The lateral offset is uniform in
        its strip and independent of ``(s, v)``, so each sub-strip has the exact probability
        ``p_strip / lateral_splits``; narrower sub-strips shrink the contact margin
        (docs/reach.md: with exact positions, 1 sub-strip gives 1.43 times the side car's
        Monte Carlo probability, 4 sub-strips 1.23 times).
    """

    n_input_splits: int = 4
    initial_splits: tuple[int, int] = (10, 4)
    s_quantum_m: float = 1.0
    v_quantum_mps: float = 0.25
    prune_below: float = 1e-8
    bin_m: float = 0.25
    lateral_splits: int = 4
    coupling: Coupling = "per_cell"

    def __post_init__(self) -> None:
        check_count("n_input_splits", self.n_input_splits)
        check_count("lateral_splits", self.lateral_splits)
        if self.coupling not in ("per_cell", "quantile"):
            raise ReachConfigError("coupling", self.coupling, "'per_cell' or 'quantile'")
        if len(self.initial_splits) != 2:
            raise ReachConfigError("initial_splits", self.initial_splits, "two counts (position, speed)")
        for k, n in enumerate(self.initial_splits):
            check_count(f"initial_splits[{k}]", n)
        check_positive("s_quantum_m", self.s_quantum_m)
        check_positive("v_quantum_mps", self.v_quantum_mps)
        check_nonnegative("prune_below", self.prune_below)
        check_positive("bin_m", self.bin_m)


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class HypothesisTube:
    """Weighted position intervals of one path hypothesis at every instant ``i T / n_substeps``.

    Attributes
    ----------
    lo_bin, hi_bin : tuple of ndarray of int
        Per instant, the first and last position bin of every weighted interval.
    weight : tuple of ndarray
        Per instant, the weights (sum >= the probability still inside the position range).
    pruned_mass : ndarray, shape (n_instants,)
        Weight pruned up to each instant (added to every bound at that instant).
    n_boxes : ndarray of int, shape (n_steps + 1,)
        Number of weighted boxes after each step (diagnostic).
    """

    lo_bin: tuple[NDArray[np.int64], ...]
    hi_bin: tuple[NDArray[np.int64], ...]
    weight: tuple[NDArray[np.float64], ...]
    pruned_mass: NDArray[np.float64]
    n_boxes: NDArray[np.int64]

    def bound(self, hits: NDArray[np.bool_], p_strip: NDArray[np.float64]) -> NDArray[np.float64]:
        """Upper bound per instant of the probability of a target.

        Parameters
        ----------
        hits : ndarray of bool, shape (n_instants, n_bins, n_strips)
            ``hits[i, b, k]``: some body with its centre in position bin ``b`` and strip
            ``k`` can meet the target at instant ``i`` (a conservative table).
        p_strip : ndarray, shape (n_strips,)
        """
        n_inst = len(self.weight)
        if hits.shape[0] != n_inst:
            raise ReachConfigError("hits", hits.shape, f"{n_inst} instants")
        count = np.concatenate([np.zeros((n_inst, 1, hits.shape[2])), np.cumsum(hits, axis=1)], axis=1)
        n_bins = hits.shape[1]
        out = np.empty(n_inst)
        for i in range(n_inst):
            lo, hi, w = self.lo_bin[i], self.hi_bin[i], self.weight[i]
            keep = lo < n_bins
            lo, hi, w = lo[keep], np.minimum(hi[keep], n_bins - 1), w[keep]
            met = (count[i, hi + 1] - count[i, lo]) > 0  # (n_intervals, n_strips)
            out[i] = float(w @ (met.astype(float) @ p_strip)) + self.pruned_mass[i]
        return np.clip(out, 0.0, 1.0)


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class ReachTube:
    """Sound weighted over-approximation of a participant (one :class:`HypothesisTube` per path).

    Attributes
    ----------
    participant : Participant
    settings : PredictionSettings
    tube_settings : TubeSettings
    hypotheses : tuple of HypothesisTube
        Conditional on each hypothesis; weighted by the hypothesis' probability.
    """

    participant: Participant
    settings: PredictionSettings
    tube_settings: TubeSettings
    hypotheses: tuple[HypothesisTube, ...]

    @property
    def bin_edges_m(self) -> NDArray[np.float64]:
        """Edges of the position bins [m] (from the partition's lower position bound)."""
        lo, hi = self.settings.partition.s_range_m
        n = int(np.ceil((hi - lo) / self.tube_settings.bin_m - 1e-9))
        return lo + self.tube_settings.bin_m * np.arange(n + 1, dtype=np.float64)

    def lateral_cells(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Sub-strips of the contact test: lower and upper lateral bounds [m] and exact probabilities.

        Strip ``k`` is split into ``lateral_splits`` equal sub-strips (index
        ``k * lateral_splits + j``), each of probability ``p_strip[k] / lateral_splits``
        (the offset is uniform in its strip).
        """
        n = self.tube_settings.lateral_splits
        d_lo, d_hi = self.participant.strips.bounds_m()
        frac = np.arange(n + 1) / n
        edges = d_hi[:, None] - (d_hi - d_lo)[:, None] * frac[None, :]  # left to right, as the strips
        p = np.repeat(np.asarray(self.participant.strips.p_strip) / n, n)
        return edges[:, 1:].ravel(), edges[:, :-1].ravel(), p

    def bound(self, hits: tuple[NDArray[np.bool_], ...]) -> NDArray[np.float64]:
        """Upper bound per instant of the probability of a target given per hypothesis (:meth:`HypothesisTube.bound`).

        Parameters
        ----------
        hits : tuple of ndarray of bool, shape (n_instants, n_bins, n_sub_strips) each
            One contact table per hypothesis, over the sub-strips of :meth:`lateral_cells`.
        """
        if len(hits) != len(self.hypotheses):
            raise ReachConfigError("hits", len(hits), f"{len(self.hypotheses)} tables (one per hypothesis)")
        p_strip = self.lateral_cells()[2]
        total = sum(h.p_weight * t.bound(table, p_strip)
                    for h, t, table in zip(self.participant.hypotheses, self.hypotheses, hits, strict=True))
        return np.clip(np.asarray(total, dtype=float), 0.0, 1.0)


def _initial_boxes(
    participant: Participant, settings: PredictionSettings, tube: TubeSettings
) -> tuple[NDArray, ...]:
    n_s, n_v = tube.initial_splits
    s_edges = np.linspace(*participant.initial_s_m, n_s + 1)
    v_edges = np.linspace(*participant.initial_v_mps, n_v + 1)
    i_s, i_v = np.divmod(np.arange(n_s * n_v), n_v)
    p_in = participant.input_distribution()
    alphas = np.flatnonzero(p_in > 0.0)
    a = np.repeat(alphas, n_s * n_v)
    tile = lambda x: np.tile(x, alphas.size)  # noqa: E731
    mass = np.repeat(p_in[alphas], n_s * n_v) / (n_s * n_v)
    return (a, a.copy(), tile(s_edges[i_s]), tile(s_edges[i_s + 1]), tile(v_edges[i_v]), tile(v_edges[i_v + 1]), mass)


def _bins(values: NDArray[np.float64], s0: float, bin_m: float) -> NDArray[np.int64]:
    return np.floor((values - s0) / bin_m).astype(np.int64)


def _aggregate(lo: NDArray[np.int64], hi: NDArray[np.int64], w: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
    """Sum the weights of equal (lo, hi) bin pairs."""
    if lo.size == 0:
        return lo, hi, w
    span = int(hi.max()) + 2
    uniq, inverse = np.unique(lo * span + hi, return_inverse=True)
    return uniq // span, uniq % span, np.bincount(inverse, weights=w)


def _merge(keys: NDArray[np.int64], *arrays: NDArray) -> tuple[NDArray, ...]:
    """Per group of equal keys: first of ``a_lo, a_hi``, hull of the box, summed weight."""
    a_lo, a_hi, s_lo, s_hi, v_lo, v_hi, m = arrays
    order = np.argsort(keys, kind="stable")
    k = keys[order]
    start = np.flatnonzero(np.concatenate([[True], k[1:] != k[:-1]]))
    return (
        a_lo[order][start],
        a_hi[order][start],
        np.minimum.reduceat(s_lo[order], start),
        np.maximum.reduceat(s_hi[order], start),
        np.minimum.reduceat(v_lo[order], start),
        np.maximum.reduceat(v_hi[order], start),
        np.add.reduceat(m[order], start),
    )


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class _InputSplits:
    """Exact coupling of the next input cell, tabulated per (input-cell range, restriction status).

    The driver's accepted lateral acceleration is drawn afresh at every step (level ``k``
    with probability ``p_lat_accel[k]``); given the level, a state is restricted when its
    speed exceeds ``v_lim(s; a_k)``. Over a box the level is *free* (no state too fast),
    *restricted* (every state too fast) or *both*. Given the level, the next input cell is
    the ``Q``-quantile of ``Gamma_free[:, a]`` or ``Gamma_restricted[:, a]`` with
    ``Q ~ U(0, 1)`` independent of the past (inverse-CDF sampling). For ``a`` in
    ``[a_lo, a_hi]`` and the candidate matrices of the status, the quantile lies between
    the quantiles of the pointwise largest and smallest candidate CDF; each piece of ``Q``
    between consecutive candidate CDF values has an exact probability and an input-cell
    range ``[b_lo, b_hi]``.
    """

    mass: NDArray[np.float64]  # (n_combos, n_pieces)
    b_lo: NDArray[np.int64]
    b_hi: NDArray[np.int64]

    FREE, RESTRICTED, BOTH = 0, 1, 2

    @classmethod
    def build(cls, free: NDArray[np.float64], restricted: NDArray[np.float64]) -> "_InputSplits":
        n_u = free.shape[0]
        cdf = np.cumsum(np.stack([free, restricted]), axis=1)
        cdf[:, -1, :] = 1.0  # (2, n_u (b), n_u (a))
        n_pieces = 4 * n_u + 1
        n_combo = n_u * n_u * 3
        mass = np.zeros((n_combo, n_pieces))
        b_lo = np.zeros((n_combo, n_pieces), dtype=np.int64)
        b_hi = np.zeros((n_combo, n_pieces), dtype=np.int64)
        for a_lo in range(n_u):
            for a_hi in range(a_lo, n_u):
                for status, rows in ((cls.FREE, [0]), (cls.RESTRICTED, [1]), (cls.BOTH, [0, 1])):
                    cands = cdf[rows][:, :, a_lo : a_hi + 1]  # (n_rows, n_u, n_a)
                    f_max = cands.max(axis=(0, 2))
                    f_min = cands.min(axis=(0, 2))
                    cuts = np.unique(np.concatenate([[0.0], f_max, f_min, [1.0]]))
                    q = 0.5 * (cuts[:-1] + cuts[1:])
                    idx = cls.combo(a_lo, a_hi, status, n_u)
                    mass[idx, : q.size] = np.diff(cuts)
                    b_lo[idx, : q.size] = np.minimum((f_max[None, :] < q[:, None]).sum(axis=1), n_u - 1)
                    b_hi[idx, : q.size] = np.minimum((f_min[None, :] < q[:, None]).sum(axis=1), n_u - 1)
        return cls(mass, b_lo, b_hi)

    @overload
    @staticmethod
    def combo(a_lo: int, a_hi: int, status: int, n_u: int) -> int: ...

    @overload
    @staticmethod
    def combo(
        a_lo: NDArray[np.int64], a_hi: NDArray[np.int64], status: NDArray[np.int64], n_u: int
    ) -> NDArray[np.int64]: ...

    @staticmethod
    def combo(
        a_lo: int | NDArray[np.int64], a_hi: int | NDArray[np.int64], status: int | NDArray[np.int64], n_u: int
    ) -> int | NDArray[np.int64]:
        """Row of the tables for input-cell range ``[a_lo, a_hi]`` and restriction status (elementwise on arrays)."""
        return (a_lo * n_u + a_hi) * 3 + status

    @classmethod
    def statuses(
        cls, driver: DriverModel, path: Path, s_lo: NDArray[np.float64], s_hi: NDArray[np.float64],
        v_lo: NDArray[np.float64], v_hi: NDArray[np.float64],
    ) -> NDArray[np.int64]:
        """Restriction status of every level over each box: shape (n_levels, n_boxes)."""
        v_min, v_max = driver.speed_limit_range_mps(path, s_lo, s_hi)
        some = v_hi[None] + ROUNDING_SLACK > v_min  # some state of the box too fast for the level
        every = v_lo[None] - ROUNDING_SLACK > v_max  # every state too fast
        return np.where(every, cls.RESTRICTED, np.where(some, cls.BOTH, cls.FREE))


def _hypothesis_tube(participant: Participant, path: Path, settings: PredictionSettings, tube: TubeSettings) -> HypothesisTube:
    model, driver, inputs, part = participant.model, participant.driver, settings.inputs, settings.partition
    free, restricted = driver.free_and_restricted(inputs)
    splits = _InputSplits.build(free, restricted)
    n_u = inputs.n_u
    p_level = np.asarray(driver.p_lat_accel)
    u_edges = inputs.edges
    u_width = float(u_edges[1] - u_edges[0])
    n_split = tube.n_input_splits
    times = settings.dt_s * np.arange(settings.n_substeps + 1) / settings.n_substeps
    s0, s_end = part.s_range_m
    v_top = part.v_range_mps[1]
    a_lo, a_hi, s_lo, s_hi, v_lo, v_hi, m = _initial_boxes(participant, settings, tube)
    los: list[NDArray] = []
    his: list[NDArray] = []
    ws: list[NDArray] = []
    pruned_at: list[float] = []
    n_boxes = [a_lo.size]
    pruned = 0.0

    def record(lo_s: NDArray, hi_s: NDArray, w: NDArray) -> None:
        lo_b, hi_b, w_b = _aggregate(_bins(lo_s, s0, tube.bin_m), _bins(hi_s, s0, tube.bin_m), w)
        los.append(lo_b)
        his.append(hi_b)
        ws.append(w_b)
        pruned_at.append(pruned)

    record(s_lo, s_hi, m)
    qs, qv = tube.s_quantum_m, tube.v_quantum_mps
    n_qs = int(np.ceil((s_end - s0) / qs)) + 2
    n_qv = int(np.ceil(v_top / qv)) + 2
    for _ in range(settings.n_steps):
        # u = edges[alpha] + u_width * U with U ~ U(0, 1) independent of alpha: split U exactly
        q = np.tile(np.arange(n_split), a_lo.size)
        rep = lambda x: np.repeat(x, n_split)  # noqa: E731
        u_lo = u_edges[rep(a_lo)] + u_width * q / n_split
        u_hi = u_edges[rep(a_hi)] + u_width * (q + 1) / n_split
        sl, vl = model.trajectory(rep(s_lo), rep(v_lo), u_lo, times)
        sh, vh = model.trajectory(rep(s_hi), rep(v_hi), u_hi, times)
        w = rep(m) / n_split
        ca_lo, ca_hi = rep(a_lo), rep(a_hi)
        for j in range(1, times.size):
            record(sl[j], sh[j], w)
        # next input cell: quantile pieces over the whole end box and input range
        inside = sl[-1] < s_end + ROUNDING_SLACK  # boxes entirely past the range have left for good
        e_sl, e_sh, e_vl, e_vh = sl[-1][inside], sh[-1][inside], vl[-1][inside], np.minimum(vh[-1][inside], v_top)
        status = _InputSplits.statuses(driver, path, e_sl, e_sh, e_vl, e_vh)  # (n_levels, n_inside)
        combo = _InputSplits.combo(ca_lo[inside][None], ca_hi[inside][None], status, n_u)
        # (n_inside, n_levels * n_pieces): level probability x quantile piece probability
        wb = (w[inside, None, None] * p_level[None, :, None] * splits.mass[combo.T]).reshape(combo.shape[1], -1)
        nb_lo = splits.b_lo[combo.T].reshape(wb.shape)
        nb_hi = splits.b_hi[combo.T].reshape(wb.shape)
        light = wb < tube.prune_below
        pruned += float(wb[light].sum())
        keep = ~light
        # the end box of each kept (box, level, piece) child
        cs_lo, cs_hi, cv_lo, cv_hi = (np.broadcast_to(x[:, None], wb.shape)[keep] for x in (e_sl, e_sh, e_vl, e_vh))
        nb_lo, nb_hi, wb = nb_lo[keep], nb_hi[keep], wb[keep]
        keys = (((nb_lo * n_u + nb_hi) * n_qs + np.floor((cs_lo - s0) / qs).astype(np.int64)) * n_qv
                + np.floor(cv_lo / qv).astype(np.int64))
        a_lo, a_hi, s_lo, s_hi, v_lo, v_hi, m = _merge(keys, nb_lo, nb_hi, cs_lo, cs_hi, cv_lo, cv_hi, wb)
        n_boxes.append(a_lo.size)
    freeze = lambda xs: tuple(x.copy() for x in xs)  # noqa: E731
    return HypothesisTube(freeze(los), freeze(his), freeze(ws), np.array(pruned_at), np.array(n_boxes))


def _hypothesis_tube_per_cell(
    participant: Participant, path: Path, settings: PredictionSettings, tube: TubeSettings
) -> HypothesisTube:
    """Boxes with one weight per input cell (``coupling="per_cell"``, module docstring)."""
    model, driver, inputs, part = participant.model, participant.driver, settings.inputs, settings.partition
    free, restricted = driver.free_and_restricted(inputs)
    # columns by restriction status of a level over the box: free, restricted, or either (elementwise max)
    by_status = np.stack([free, restricted, np.maximum(free, restricted)])  # (status, b, a)
    p_level = np.asarray(driver.p_lat_accel)
    u_edges = inputs.edges
    u_width = float(u_edges[1] - u_edges[0])
    n_split = tube.n_input_splits
    times = settings.dt_s * np.arange(settings.n_substeps + 1) / settings.n_substeps
    s0, s_end = part.s_range_m
    v_top = part.v_range_mps[1]
    n_s, n_v = tube.initial_splits
    s_edges = np.linspace(*participant.initial_s_m, n_s + 1)
    v_edges = np.linspace(*participant.initial_v_mps, n_v + 1)
    i_s, i_v = np.divmod(np.arange(n_s * n_v), n_v)
    s_lo, s_hi, v_lo, v_hi = s_edges[i_s], s_edges[i_s + 1], v_edges[i_v], v_edges[i_v + 1]
    weights = np.tile(participant.input_distribution() / (n_s * n_v), (n_s * n_v, 1))  # (n_boxes, n_u)
    los: list[NDArray] = []
    his: list[NDArray] = []
    ws: list[NDArray] = []
    pruned_at: list[float] = []
    n_boxes = [s_lo.size]
    pruned = 0.0

    def record(lo_s: NDArray, hi_s: NDArray, w: NDArray) -> None:
        lo_b, hi_b, w_b = _aggregate(_bins(lo_s, s0, tube.bin_m), _bins(hi_s, s0, tube.bin_m), w)
        los.append(lo_b)
        his.append(hi_b)
        ws.append(w_b)
        pruned_at.append(pruned)

    record(s_lo, s_hi, weights.sum(axis=1))
    qs, qv = tube.s_quantum_m, tube.v_quantum_mps
    n_qs = int(np.ceil((s_end - s0) / qs)) + 2
    n_qv = int(np.ceil(v_top / qv)) + 2
    # any grouping is sound (a hull holds its boxes); the quanta bound what a hull adds
    q_s = lambda x: np.clip(np.floor((x - s0) / qs), 0, n_qs - 1).astype(np.int64)  # noqa: E731
    q_v = lambda x: np.clip(np.floor(x / qv), 0, n_qv - 1).astype(np.int64)  # noqa: E731
    for _ in range(settings.n_steps):
        box, a = np.nonzero(weights > 0.0)  # one child group per (box, input cell) with weight
        q = np.tile(np.arange(n_split), box.size)
        box, a = np.repeat(box, n_split), np.repeat(a, n_split)
        w = weights[box, a] / n_split  # u = edges[a] + width U, U split into n_split exact pieces
        sl, vl = model.trajectory(s_lo[box], v_lo[box], u_edges[a] + u_width * q / n_split, times)
        sh, vh = model.trajectory(s_hi[box], v_hi[box], u_edges[a] + u_width * (q + 1) / n_split, times)
        for j in range(1, times.size):
            record(sl[j], sh[j], w)
        inside = sl[-1] < s_end + ROUNDING_SLACK  # boxes entirely past the range have left for good
        a, w = a[inside], w[inside]
        e_sl, e_sh, e_vl, e_vh = sl[-1][inside], sh[-1][inside], vl[-1][inside], np.minimum(vh[-1][inside], v_top)
        status = _InputSplits.statuses(driver, path, e_sl, e_sh, e_vl, e_vh)  # (n_levels, n)
        # next input cell b: at most w sum_k p_k column[status_k][b, a] (exact unless a level is "both")
        nxt = w[:, None] * np.einsum("k,knb->nb", p_level, by_status[status, :, a[None, :]])
        light = nxt.sum(axis=1) < tube.prune_below
        pruned += float(nxt[light].sum())
        keep = ~light
        keys = q_s(e_sl[keep]) * n_qv + q_v(e_vl[keep])
        order = np.argsort(keys, kind="stable")
        k_sorted = keys[order]
        start = np.flatnonzero(np.concatenate([[True], k_sorted[1:] != k_sorted[:-1]]))
        s_lo = np.minimum.reduceat(e_sl[keep][order], start)
        s_hi = np.maximum.reduceat(e_sh[keep][order], start)
        v_lo = np.minimum.reduceat(e_vl[keep][order], start)
        v_hi = np.maximum.reduceat(e_vh[keep][order], start)
        weights = np.add.reduceat(nxt[keep][order], start, axis=0)
        n_boxes.append(s_lo.size)
    freeze = lambda xs: tuple(x.copy() for x in xs)  # noqa: E731
    return HypothesisTube(freeze(los), freeze(his), freeze(ws), np.array(pruned_at), np.array(n_boxes))


def reach_tube(participant: Participant, settings: PredictionSettings, tube: TubeSettings = TubeSettings()) -> ReachTube:
    """Build the sound weighted over-approximation of ``participant`` (module docstring).

    Instants are ``i T / n_substeps``, ``i = 0 .. n_steps * n_substeps`` (the instants of
    ``Phi([0, T])`` and of the Monte Carlo reference).

    Parameters
    ----------
    participant : Participant
        Model (exact and monotone), driver, initial box, paths.
    settings : PredictionSettings
        Step, horizon, instants, input cells and the position range.
    tube : TubeSettings
        Resolution of the boxes.

    Raises
    ------
    ReachConfigError
        If the participant's model has no exact monotone solution.
    """
    if not isinstance(tube, TubeSettings):
        raise ReachConfigError("tube", tube, "a TubeSettings")
    participant.check_against(settings)
    if not participant.model.exact_monotone:
        raise ReachConfigError("participant.model", participant.model, "a model with an exact monotone solution")
    build = _hypothesis_tube_per_cell if tube.coupling == "per_cell" else _hypothesis_tube
    tubes = tuple(build(participant, h.path, settings, tube) for h in participant.hypotheses)
    return ReachTube(participant, settings, tube, tubes)
