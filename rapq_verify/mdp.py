"""The local MDP of the road ahead (the paper's Definition 2).

A local MDP :math:`\\mu_k = (S_k, \\mathcal{A}, \\bar P, \\bar R_k, \\gamma)` here is

* a finite state set (for the grid: ``m x n`` cells, rows lateral, columns forward,
  state index ``s = row * n + col``);
* the actions :class:`~rapq_verify.safety.Action` ``{straight, left, right}``;
* stationary, known transition probabilities in *successor-list* form
  (:class:`Transitions`: for every ``(s, a)`` up to ``K`` successors with their
  probabilities);
* costs drawn from the :class:`~rapq_verify.rewards.RewardModel` distribution of the
  safety state of the next cell;
* a discount factor :math:`\\gamma \\in (0, 1]`.

Cells whose safety state is in ``absorbing`` (by default ``un`` and ``tg``) are
*terminal*: entering one incurs its cost and ends the run (its value is 0). On the grid a
move past the last column *exits* the preview: the run ends at no cost.

The ground MDP of Definition 1 is a sequence of such local MDPs that share the
transitions and differ in their safety maps (:meth:`LocalMDP.with_safety`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Iterable, Literal

import numpy as np

from hybrid.manoeuvre import ManoeuvreOutcomes
from hybrid.reference import smoothstep

from ._validate import positive, positive_int, probability, real
from .errors import ConfigError
from .rewards import RewardModel
from .safety import Action, SafetyState

__all__ = [
    "GridSpec",
    "ControllerModel",
    "Transitions",
    "grid_transitions",
    "LocalMDP",
]

ForwardEdge = Literal["exit", "stay"]
_HAZARD_OF_CODE = np.array([z.is_hazard for z in SafetyState])       # indexed by SafetyState.code


@dataclass(frozen=True, slots=True)
class GridSpec:
    """Geometry of the ``rows x cols`` grid of the road ahead.

    Parameters
    ----------
    rows : int
        Number of lateral cells ``m`` (row 0 at the lowest ``y``).
    cols : int
        Number of forward cells ``n`` (column 0 holds the ego's current position).
    cell_width_m : float
        Lateral size of a cell.
    cell_length_m : float
        Forward size of a cell (the distance travelled in one planning step).
    y_min_m : float
        Lateral coordinate of the lower edge of row 0.
    x_min_m : float
        Forward coordinate of the rear edge of column 0.
    """

    rows: int
    cols: int
    cell_width_m: float = 2.0
    cell_length_m: float = 3.5
    y_min_m: float = -11.0
    x_min_m: float = -1.75

    def __post_init__(self) -> None:
        object.__setattr__(self, "rows", positive_int("grid.rows", self.rows))
        object.__setattr__(self, "cols", positive_int("grid.cols", self.cols))
        object.__setattr__(self, "cell_width_m", positive("grid.cell_width_m", self.cell_width_m))
        object.__setattr__(self, "cell_length_m", positive("grid.cell_length_m", self.cell_length_m))
        for name in ("y_min_m", "x_min_m"):
            object.__setattr__(self, name, real(f"grid.{name}", getattr(self, name)))

    @property
    def n_states(self) -> int:
        """Number of cells ``m * n``."""
        return self.rows * self.cols

    def state(self, row: int, col: int) -> int:
        """State index of cell ``(row, col)``."""
        if not (0 <= row < self.rows and 0 <= col < self.cols):
            raise ConfigError("cell", (row, col), f"a cell inside the {self.rows} x {self.cols} grid")
        return row * self.cols + col

    def cell(self, state: int) -> tuple[int, int]:
        """Cell ``(row, col)`` of state index ``state``."""
        if not 0 <= state < self.n_states:
            raise ConfigError("state", state, f"a state index in [0, {self.n_states})")
        return divmod(int(state), self.cols)

    def centre_m(self, row: int, col: int) -> tuple[float, float]:
        """Centre ``(x_m, y_m)`` of cell ``(row, col)``."""
        return (self.x_min_m + (col + 0.5) * self.cell_length_m,
                self.y_min_m + (row + 0.5) * self.cell_width_m)

    def cell_at(self, x_m: float, y_m: float) -> tuple[int, int]:
        """The cell containing the point ``(x_m, y_m)``; raises if it is off the grid."""
        col = math.floor((x_m - self.x_min_m) / self.cell_length_m)
        row = math.floor((y_m - self.y_min_m) / self.cell_width_m)
        if not (0 <= row < self.rows and 0 <= col < self.cols):
            raise ConfigError("point", (x_m, y_m), "a point on the grid")
        return row, col


ControllerSource = Literal["constant", "measured"]


@dataclass(frozen=True, slots=True)
class ControllerModel:
    """What the low-level controller makes of each high-level action.

    ``straight`` moves one column forward in the same row. ``left`` and ``right`` are
    lane-change *manoeuvres*: one row over, across ``turn_columns`` columns,
    :math:`(r, c) \\to (r \\pm 1, c + k)` (docs/manoeuvre-mdp.md). A move lands in its
    intended row with ``p_straight_success`` (straight) or ``p_turn_success`` (left,
    right); otherwise it ends in one of the two rows adjacent to the intended one. A
    failed straight move goes either way with equal probability; a failed turn ends
    *short* (in the row it started from) with probability ``p_turn_short`` and
    *overshoots* by one row otherwise. The road edges act as walls: an intended row off
    the road becomes the edge row, and a slip off the road stays in the edge row.

    Parameters
    ----------
    p_straight_success, p_turn_success : float
        Success probabilities; the paper (Section III) only requires turns to succeed no
        more often than going straight.
    turn_columns : int
        Columns ``k`` a lane change takes (the paper's grid moves a row per column, ``k = 1``).
    p_turn_short : float
        Share of failed turns that end in the start row.
    source : {"constant", "measured"}
        Where the numbers come from: set by hand, or measured by closed-loop simulation of
        the tracked vehicle (:func:`rapq_verify.manoeuvres.controller_model`).
    turn_sweep : tuple of (lo, hi) or None
        Lateral extent of the ego's body in each of the ``turn_columns`` columns of a
        successful left lane change, in rows relative to the start row's centre (a right
        one is its mirror image), e.g. from the tracked vehicle
        (:func:`hybrid.manoeuvre.lane_change_sweep`). ``None``: the ideal profile with the
        footprint width (:func:`sweep_pattern`).
    evidence : hybrid.manoeuvre.ManoeuvreOutcomes or None
        The closed-loop measurement behind measured probabilities (counts, intervals).
    """

    p_straight_success: float = 0.95
    p_turn_success: float = 0.8
    turn_columns: int = 1
    p_turn_short: float = 0.5
    source: ControllerSource = "constant"
    turn_sweep: tuple[tuple[float, float], ...] | None = None
    evidence: ManoeuvreOutcomes | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.source not in ("constant", "measured"):
            raise ConfigError("controller.source", self.source, "'constant' or 'measured'")
        object.__setattr__(self, "turn_columns", positive_int("controller.turn_columns", self.turn_columns))
        if self.turn_sweep is not None:
            try:
                sweep = tuple((float(lo), float(hi)) for lo, hi in self.turn_sweep)
            except (TypeError, ValueError):
                sweep = ()
            if len(sweep) != self.turn_columns or not all(math.isfinite(lo) and math.isfinite(hi) and lo <= hi
                                                          for lo, hi in sweep):
                raise ConfigError("controller.turn_sweep", self.turn_sweep,
                                  f"{self.turn_columns} finite (lo, hi) row extents, one per column of a lane change")
            object.__setattr__(self, "turn_sweep", sweep)
        p_s = probability("controller.p_straight_success", self.p_straight_success)
        p_t = probability("controller.p_turn_success", self.p_turn_success)
        if p_t > p_s and self.source == "constant":       # measured rates are what they are
            raise ConfigError("controller.p_turn_success", p_t,
                              f"a turn success probability <= p_straight_success = {p_s}")
        object.__setattr__(self, "p_straight_success", p_s)
        object.__setattr__(self, "p_turn_success", p_t)
        object.__setattr__(self, "p_turn_short", probability("controller.p_turn_short", self.p_turn_short))

    def success(self, action: Action) -> float:
        """Probability that ``action`` lands in its intended row."""
        return self.p_straight_success if action is Action.STRAIGHT else self.p_turn_success

    def columns(self, action: Action) -> int:
        """Columns the manoeuvre of ``action`` takes (1 for straight)."""
        return 1 if action is Action.STRAIGHT else self.turn_columns

    def outcomes(self, action: Action) -> tuple[tuple[int, float], ...]:
        """``(row offset from the start row, probability)`` of each end row of ``action``.

        The intended row first; a straight slip goes to either side, a turn ends short
        (offset 0) or overshoots (offset 2 in the turn's direction).
        """
        step = action.row_step
        p = self.success(action)
        if step == 0:
            return ((0, p), (-1, (1.0 - p) / 2), (1, (1.0 - p) / 2))
        return ((step, p), (0, (1.0 - p) * self.p_turn_short), (2 * step, (1.0 - p) * (1.0 - self.p_turn_short)))


_DEFAULT = np.zeros(0, dtype=np.intp)
"""Stands for an optional array of :class:`Transitions` not given (so that the attribute, which
``__post_init__`` always fills, is typed as an array); ``None`` is accepted as well."""
_DEFAULT.setflags(write=False)


def _not_given() -> np.ndarray:
    return _DEFAULT


def _absent(value: object) -> bool:
    return value is None or value is _DEFAULT


def _checked_successors(prob_in: object, next_in: object, exits_in: object,
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:class:`Transitions`' ``prob``, ``next_state`` and ``exits`` checked; the successor index of
    an entry that is neither live nor an exit naming a state set to 0."""
    prob = np.asarray(prob_in, dtype=float)
    if prob.ndim != 3 or prob.shape[0] < 1 or prob.shape[1] < 1 or prob.shape[2] < 1:
        raise ConfigError("transitions.prob", prob.shape, "an array of shape (S, A, K) with S, A, K >= 1")
    n_states = prob.shape[0]
    nxt = np.asarray(next_in)
    if nxt.shape != prob.shape or not np.issubdtype(nxt.dtype, np.integer):
        raise ConfigError("transitions.next_state", f"{nxt.dtype}{nxt.shape}", f"an integer array of shape {prob.shape}")
    exits = np.asarray(exits_in, dtype=bool)
    if exits.shape != prob.shape:
        raise ConfigError("transitions.exits", exits.shape, f"a boolean array of shape {prob.shape}")
    if not np.all(np.isfinite(prob)) or np.any(prob < 0):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(prob) | (prob < 0))[0])
        raise ConfigError(f"transitions.prob[{bad}]", float(prob[bad]), "a finite probability >= 0")
    sums = prob.sum(axis=2)
    worst = np.unravel_index(np.argmax(np.abs(sums - 1.0)), sums.shape)
    if abs(sums[worst] - 1.0) > 1e-9:
        raise ConfigError(f"transitions.prob[s={worst[0]}, a={worst[1]}]", float(sums[worst]),
                          "probabilities summing to 1 (tolerance 1e-9)")
    live = (prob > 0) & ~exits
    if np.any(live & ((nxt < 0) | (nxt >= n_states))):
        bad = tuple(int(i) for i in np.argwhere(live & ((nxt < 0) | (nxt >= n_states)))[0])
        raise ConfigError(f"transitions.next_state[{bad}]", int(nxt[bad]), f"a state index in [0, {n_states})")
    # an exit keeps its successor index when it names a state (the row it leaves in)
    keep = live | (exits & (nxt >= 0) & (nxt < n_states))
    return prob, np.where(keep, nxt, 0).astype(np.intp), exits


def _checked_sweep(sweep_in: np.ndarray, delay_in: np.ndarray, prob: np.ndarray, nxt: np.ndarray,
                   exits: np.ndarray, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:class:`Transitions`' ``sweep_state`` and ``sweep_delay`` checked (default: the successor itself
    at delay 0, none for an exit or a padding entry); padding entries' states set to 0."""
    if _absent(sweep_in) != _absent(delay_in):
        raise ConfigError("transitions.sweep_state", "only one of sweep_state, sweep_delay", "both or neither")
    if _absent(sweep_in):
        return nxt[..., None], np.where(exits | (prob == 0), -1, 0)[..., None]
    n_states = prob.shape[0]
    sweep, delay = np.asarray(sweep_in), np.asarray(delay_in)
    if sweep.ndim != 4 or sweep.shape[:3] != prob.shape or delay.shape != sweep.shape \
            or not np.issubdtype(sweep.dtype, np.integer) or not np.issubdtype(delay.dtype, np.integer):
        raise ConfigError("transitions.sweep_state", f"{sweep.shape}", f"integer arrays of shape {prob.shape + ('J',)}")
    used = delay >= 0
    if np.any(used & ((sweep < 0) | (sweep >= n_states))) \
            or np.any(delay >= steps[None, :, None, None]) or np.any(delay < -1):
        raise ConfigError("transitions.sweep_state", "an index or delay out of range",
                          f"states in [0, {n_states}) and delays in [-1, steps)")
    return np.where(used, sweep, 0), delay


def _checked_sweep_parts(extent_in: np.ndarray, centre_in: np.ndarray,
                         shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """:class:`Transitions`' ``sweep_extent`` (default: whole rows) and ``sweep_centre`` (default:
    every entry) checked against the sweep's ``shape``."""
    if _absent(extent_in):
        extent = np.broadcast_to(np.array([0.0, 1.0]), shape + (2,))
    else:
        extent = np.asarray(extent_in, dtype=float)
        if extent.shape != shape + (2,):
            raise ConfigError("transitions.sweep_extent", f"{extent.shape}", f"an array of shape {shape + (2,)}")
        if not np.all(np.isfinite(extent)) or np.any(extent[..., 0] < 0) or np.any(extent[..., 1] > 1) \
                or np.any(extent[..., 0] >= extent[..., 1]):
            raise ConfigError("transitions.sweep_extent", "a fraction out of range", "row fractions 0 <= lo < hi <= 1")
    if _absent(centre_in):
        return extent, np.ones(shape, dtype=bool)
    centre = np.asarray(centre_in)
    if centre.shape != shape or centre.dtype != bool:
        raise ConfigError("transitions.sweep_centre", f"{centre.dtype}{centre.shape}", f"a boolean array of shape {shape}")
    return extent, centre


@dataclass(frozen=True, slots=True)
class Transitions:
    """Transition probabilities in successor-list form.

    Parameters
    ----------
    next_state : ndarray of int, shape (S, A, K)
        Successor state indices. For an entry with ``exits`` set, the cell of the last
        column in the row it leaves the grid in (kept when it is a valid index, else 0);
        it carries no value.
    prob : ndarray of float, shape (S, A, K)
        :math:`\\bar P(s' \\mid s, a)` per successor; every ``prob[s, a]`` sums to 1.
        Padding entries have probability 0.
    exits : ndarray of bool, shape (S, A, K)
        Successor is "off the grid": the run ends there, at no cost beyond the cells swept
        on the way.
    steps : ndarray of int, shape (A,), optional
        Columns (discount periods) each action takes: the value of the successor is
        discounted by :math:`\\gamma^{steps}`. Default 1 for every action.
    sweep_state, sweep_delay : ndarray of int, shape (S, A, K, J), optional
        The cells whose cost successor ``k`` of ``(s, a)`` pays, and after how many
        periods (cost discounted by :math:`\\gamma^{delay}`); ``delay = -1`` marks
        padding. Default: the successor itself with delay 0 (none for an exit), the
        one-step model of the paper.
    sweep_extent : ndarray of float, shape (S, A, K, J, 2), optional
        The part of each swept cell's row that the footprint covers, as ``(lo, hi)``
        fractions of the row width from its lower edge, ``0 <= lo < hi <= 1``. Default:
        the whole row ``(0, 1)``. The risk assessment may charge a swept cell with the
        risk of that part only (:attr:`LocalMDP.sweep_safety`).
    sweep_centre : ndarray of bool, shape (S, A, K, J), optional
        The swept entries where the ego's centre is: per column of a manoeuvre, the cell
        its reference centre line is in at the column's middle, one cell per column as in
        the paper's one cell per step. Such a cell pays its cost whatever its state; the
        others only when they are a hazard (:attr:`LocalMDP.swept_charged`). Default:
        every swept entry (with the default sweep, the landing cell).

    Attributes
    ----------
    partial_entries : tuple of ndarray
        ``np.nonzero`` of the used swept entries that cover only part of their cell's row.
    """

    next_state: np.ndarray
    prob: np.ndarray
    exits: np.ndarray
    steps: np.ndarray = field(default_factory=_not_given)
    sweep_state: np.ndarray = field(default_factory=_not_given)
    sweep_delay: np.ndarray = field(default_factory=_not_given)
    sweep_extent: np.ndarray = field(default_factory=_not_given)
    sweep_centre: np.ndarray = field(default_factory=_not_given)
    partial_entries: tuple[np.ndarray, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        prob, nxt, exits = _checked_successors(self.prob, self.next_state, self.exits)
        steps = np.ones(prob.shape[1], dtype=np.intp) if _absent(self.steps) else np.asarray(self.steps)
        if steps.shape != (prob.shape[1],) or not np.issubdtype(steps.dtype, np.integer) or np.any(steps < 1):
            raise ConfigError("transitions.steps", self.steps, f"{prob.shape[1]} integers >= 1 (columns per action)")
        sweep, delay = _checked_sweep(self.sweep_state, self.sweep_delay, prob, nxt, exits, steps)
        extent, centre = _checked_sweep_parts(self.sweep_extent, self.sweep_centre, sweep.shape)
        for name, arr in (("next_state", nxt), ("prob", prob), ("exits", exits), ("steps", steps.astype(np.intp)),
                          ("sweep_state", sweep.astype(np.intp)), ("sweep_delay", delay.astype(np.intp)),
                          ("sweep_extent", extent), ("sweep_centre", centre & (delay >= 0))):
            arr = np.array(arr, copy=True)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        part = ((extent[..., 0] > 1e-9) | (extent[..., 1] < 1.0 - 1e-9)) & (self.sweep_delay >= 0)
        entries = np.nonzero(part)
        for arr in entries:
            arr.setflags(write=False)
        object.__setattr__(self, "partial_entries", entries)

    @property
    def n_states(self) -> int:
        return self.prob.shape[0]

    @property
    def n_actions(self) -> int:
        return self.prob.shape[1]

    @classmethod
    def from_dense(cls, p: np.ndarray) -> "Transitions":
        """From a dense array ``p[s, a, s']`` of shape (S, A, S)."""
        p = np.asarray(p, dtype=float)
        if p.ndim != 3 or p.shape[0] != p.shape[2]:
            raise ConfigError("transitions", p.shape, "a dense array of shape (S, A, S)")
        k = max(1, int((p != 0).sum(axis=2).max()))
        order = np.argsort(~(p != 0), axis=2, kind="stable")[:, :, :k]
        prob = np.take_along_axis(p, order, axis=2)
        return cls(next_state=order, prob=prob, exits=np.zeros(prob.shape, dtype=bool))

    def dense(self) -> np.ndarray:
        """The dense array ``p[s, a, s']`` (exit probability omitted)."""
        out = np.zeros((self.n_states, self.n_actions, self.n_states))
        s, a, k = np.nonzero((self.prob > 0) & ~self.exits)
        np.add.at(out, (s, a, self.next_state[s, a, k]), self.prob[s, a, k])
        return out


def grid_transitions(grid: GridSpec, controller: ControllerModel = ControllerModel(),
                     forward_edge: ForwardEdge = "exit", footprint_width_m: float | None = None) -> Transitions:
    """Transitions of the grid world under ``controller`` (vectorised, no per-cell loops).

    ``straight`` moves one column forward; ``left``/``right`` move one row over across
    ``controller.turn_columns = k`` columns, ending in a row given by
    :meth:`ControllerModel.outcomes`. With ``k = 1`` this is the paper's grid: a move pays
    the cost of the cell it lands in. With ``k > 1`` a manoeuvre pays the cost of every
    cell the ego's footprint (``footprint_width_m`` wide, default one cell) sweeps while
    its centre follows the quintic smoothstep from the start row's centre to the end
    row's centre over ``k`` columns (:func:`sweep_pattern`), the cell of column ``c + j``
    discounted by :math:`\\gamma^{j - 1}`, and the successor's value by :math:`\\gamma^k`.
    In each column the cell of the centre line at the column's middle is marked
    (:attr:`Transitions.sweep_centre`, :func:`centre_offsets`): it pays its cost whatever its
    state, the other swept cells only when they are a hazard.

    ``forward_edge`` says what a move past the last column does: ``"exit"`` leaves the
    preview (terminal, no cost beyond the cells swept inside the grid), ``"stay"`` ends
    in the last column. The result depends on the grid's shape only and is shared (its
    arrays are read-only).
    """
    if forward_edge not in ("exit", "stay"):
        raise ConfigError("forward_edge", forward_edge, "'exit' or 'stay'")
    if not isinstance(controller, ControllerModel):
        raise ConfigError("controller", type(controller).__name__, "a ControllerModel")
    ratio = 1.0 if footprint_width_m is None else positive("footprint_width_m", footprint_width_m) / grid.cell_width_m
    return _grid_transitions(grid.rows, grid.cols, controller, forward_edge, ratio)


def sweep_pattern(delta_rows: int, columns: int, width_ratio: float = 1.0) -> tuple[tuple[int, ...], ...]:
    """Row offsets swept in each of the ``columns`` columns of a manoeuvre of ``delta_rows`` rows.

    The footprint's centre follows :math:`y = \\Delta\\,\\sigma(x / (kL))` (rows, from the
    start row's centre), :math:`\\sigma(\\xi) = 10\\xi^3 - 15\\xi^4 + 6\\xi^5`, the same
    profile as the tracked reference (:func:`hybrid.manoeuvre.lane_change_reference`);
    its lateral extent is ``width_ratio`` rows. Column ``j`` (1-based) covers
    :math:`x \\in [(j - \\frac12)L, (j + \\frac12)L]`; a row is swept when the footprint
    overlaps it by more than 1e-9 rows while the centre is in the column.
    """
    return rows_of_extents(sweep_extents(delta_rows, columns, width_ratio))


def sweep_extents(delta_rows: int, columns: int, width_ratio: float = 1.0) -> tuple[tuple[float, float], ...]:
    """The footprint's lateral extent ``(lo, hi)`` (rows from the start row's centre) per column of
    :func:`sweep_pattern`'s manoeuvre."""
    half = width_ratio / 2.0
    extents = []
    for j in range(1, columns + 1):
        y = delta_rows * smoothstep(np.array([(j - 0.5) / columns, (j + 0.5) / columns]))
        extents.append((float(y.min()) - half, float(y.max()) + half))
    return tuple(extents)


def centre_offsets(delta_rows: int, columns: int) -> tuple[int, ...]:
    """Per column ``j = 1..columns`` of a manoeuvre of ``delta_rows`` rows, the row offset
    (from the start row) of the reference centre line at the column's middle, :math:`x = jL`.

    The centre is at :math:`y = \\Delta\\,\\sigma(j/k)` rows; a centre exactly on a row
    boundary counts in the row towards the manoeuvre's end. The last column is the end row.
    """
    sign = 1 if delta_rows >= 0 else -1
    return tuple(sign * math.floor(abs(delta_rows) * float(smoothstep(np.array(j / columns))) + 0.5)
                 for j in range(1, columns + 1))


def rows_of_extents(extents: Iterable[tuple[float, float]]) -> tuple[tuple[int, ...], ...]:
    """Per column, the row offsets that the lateral extent ``(lo, hi)`` (in rows) overlaps by more than 1e-9."""
    return tuple(tuple(o for o, _, _ in column) for column in slices_of_extents(extents))


def slices_of_extents(extents: Iterable[tuple[float, float]]) -> tuple[tuple[tuple[int, float, float], ...], ...]:
    """Per column, ``(offset, lo, hi)`` for every row the lateral extent ``(lo, hi)`` overlaps by more than 1e-9.

    Extents are in rows from the start row's centre; ``lo, hi`` of a slice are the covered
    part of row ``offset`` as fractions of the row from its lower edge (``0 <= lo < hi <= 1``).
    """
    out = []
    for lo, hi in extents:
        column = []
        for o in range(math.floor(lo) - 1, math.ceil(hi) + 2):
            a, b = max(lo, o - 0.5), min(hi, o + 0.5)
            if b - a > 1e-9:
                column.append((o, min(max(a - o + 0.5, 0.0), 1.0), min(max(b - o + 0.5, 0.0), 1.0)))
        out.append(tuple(column))
    return tuple(out)


@functools.lru_cache(maxsize=64)
def _grid_transitions(m: int, n: int, controller: ControllerModel, forward_edge: ForwardEdge,
                      width_ratio: float) -> Transitions:
    rows, cols = np.divmod(np.arange(m * n), n)
    actions = tuple(Action)
    steps = np.array([controller.columns(a) for a in actions])
    outcomes = [controller.outcomes(a) for a in actions]
    n_k = max(len(o) for o in outcomes)
    prob = np.zeros((m * n, len(actions), n_k))
    end_row = np.zeros(prob.shape, dtype=np.intp)
    for a, (action, outs) in enumerate(zip(actions, outcomes, strict=True)):
        target = np.clip(rows + action.row_step, 0, m - 1)
        for k, (offset, p) in enumerate(outs):
            prob[:, a, k] = p
            # the intended row is clipped to the road first, then the slip around it
            end_row[:, a, k] = np.clip(target + (offset - action.row_step), 0, m - 1)
    next_col = cols[:, None, None] + steps[None, :, None]
    exits = np.broadcast_to(next_col >= n, prob.shape).copy()
    if forward_edge == "stay":
        exits[:] = False
    nxt = end_row * n + np.minimum(next_col, n - 1)
    if controller.turn_columns == 1:
        return Transitions(next_state=nxt, prob=prob, exits=exits, steps=steps)
    # swept cells: one pattern per (row change, columns), placed at every start cell
    delta = end_row - rows[:, None, None]
    patterns = {(d, int(s)): slices_of_extents(sweep_extents(d, int(s), width_ratio))
                for d in np.unique(delta).tolist() for s in set(steps.tolist())}
    if controller.turn_sweep is not None:          # a successful lane change sweeps what the tracked body does
        k = controller.turn_columns
        patterns[(1, k)] = slices_of_extents(controller.turn_sweep)
        patterns[(-1, k)] = slices_of_extents((-hi, -lo) for lo, hi in controller.turn_sweep)
    n_j = max(sum(len(col) for col in pat) for pat in patterns.values())
    sweep = np.zeros(prob.shape + (n_j,), dtype=np.intp)
    delay = np.full(prob.shape + (n_j,), -1, dtype=np.intp)
    extent = np.zeros(prob.shape + (n_j, 2))
    extent[..., 1] = 1.0
    centre = np.zeros(prob.shape + (n_j,), dtype=bool)
    for (d, s), pattern in patterns.items():
        slot = 0
        for j, (slices, mid) in enumerate(zip(pattern, centre_offsets(d, s), strict=True), start=1):
            col = cols + j
            # the slice nearest the centre line (the tracked body always contains it in practice)
            nearest = min((o for o, _, _ in slices), key=lambda o: abs(o - mid))
            for o, lo, hi in slices:
                on_road = (rows + o >= 0) & (rows + o < m)        # off the road: the edge row, all of it
                row = np.clip(rows + o, 0, m - 1)
                inside = col < n
                mask = (delta == d) & (steps[None, :, None] == s) & inside[:, None, None]
                sweep[..., slot] = np.where(mask, (row * n + np.minimum(col, n - 1))[:, None, None], sweep[..., slot])
                delay[..., slot] = np.where(mask, j - 1, delay[..., slot])
                part = mask & on_road[:, None, None]
                extent[..., slot, 0] = np.where(part, lo, extent[..., slot, 0])
                extent[..., slot, 1] = np.where(part, hi, extent[..., slot, 1])
                centre[..., slot] |= mask & (o == nearest)
                slot += 1
    return Transitions(next_state=nxt, prob=prob, exits=exits, steps=steps, sweep_state=sweep, sweep_delay=delay,
                       sweep_extent=extent, sweep_centre=centre)


@dataclass(frozen=True, slots=True)
class LocalMDP:
    r"""A local MDP: transitions, the safety state of each state, costs and discount.

    Parameters
    ----------
    transitions : Transitions
        :math:`\\bar P(s' \\mid s, a)`.
    safety : ndarray of int8, shape (S,)
        Safety state code (:attr:`SafetyState.code`) of every state.
    rewards : RewardModel
        Cost distribution per safety state of the next state.
    gamma : float
        Discount factor in ``(0, 1]``. ``gamma = 1`` needs every run to end: the
        non-terminal states must form no cycle (see :attr:`horizon`).

    Attributes
    ----------
    terminal : ndarray of bool, shape (S,)
        States whose safety state is absorbing.
    horizon : int or None
        For ``gamma = 1``: the longest number of steps before every run ends. For
        ``gamma < 1`` it is not needed (certificates use :math:`1/(1-\gamma)`) and is ``None``.
    absorbing : frozenset of SafetyState
        Safety states that end a run (default ``{un, tg}``; may be empty).
    grid : GridSpec or None
        The grid geometry when the MDP is a grid world (``S = rows * cols``).
    sweep_safety : ndarray of int8, shape (S, A, K, J), optional
        The safety state whose cost each swept entry of :attr:`Transitions.sweep_state`
        pays, when it differs from its cell's: the risk of the part of the cell that the
        footprint covers (:attr:`Transitions.sweep_extent`). Default: the cell's
        ``safety[sweep_state]``. Read it as :attr:`swept_safety`.
    """

    transitions: Transitions
    safety: np.ndarray
    rewards: RewardModel
    gamma: float
    absorbing: frozenset = frozenset({SafetyState.UN, SafetyState.TG})
    grid: GridSpec | None = None
    sweep_safety: np.ndarray | None = field(default=None, repr=False)
    terminal: np.ndarray = field(init=False, repr=False, compare=False)
    horizon: int | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.transitions, Transitions):
            raise ConfigError("transitions", type(self.transitions).__name__, "a Transitions instance")
        if not isinstance(self.rewards, RewardModel):
            raise ConfigError("rewards", type(self.rewards).__name__, "a RewardModel")
        gamma = self.gamma
        if isinstance(gamma, bool) or not isinstance(gamma, (int, float, np.integer, np.floating)) \
                or not (0.0 < float(gamma) <= 1.0):
            raise ConfigError("gamma", gamma, "a discount factor in (0, 1]")
        object.__setattr__(self, "gamma", real("gamma", gamma))
        try:
            absorbing = frozenset(SafetyState(z) for z in self.absorbing)
        except ValueError:
            raise ConfigError("absorbing", self.absorbing,
                              f"safety states among {[z.value for z in SafetyState]}") from None
        object.__setattr__(self, "absorbing", absorbing)
        n_states = self.transitions.n_states
        safety = _code_array("safety", self.safety, (n_states,), f"{n_states} safety-state codes")
        object.__setattr__(self, "safety", safety)
        if self.sweep_safety is not None:
            shape = self.transitions.sweep_state.shape
            object.__setattr__(self, "sweep_safety", _code_array("sweep_safety", self.sweep_safety, shape,
                                                                 f"safety-state codes of shape {shape}"))
        if self.grid is not None and self.grid.n_states != n_states:
            raise ConfigError("grid", f"{self.grid.rows} x {self.grid.cols}",
                              f"a grid of {n_states} cells to match the transitions")
        terminal = np.isin(safety, [z.code for z in absorbing])
        terminal.setflags(write=False)
        object.__setattr__(self, "terminal", terminal)
        horizon = _longest_run(self.transitions, terminal) if self.gamma == 1.0 else None
        object.__setattr__(self, "horizon", horizon)
        if self.gamma == 1.0 and horizon is None:
            raise ConfigError(
                "gamma", self.gamma,
                "gamma < 1, or gamma = 1 with absorbing cells that end every run "
                "(the non-absorbing states contain a cycle, so the undiscounted cost is unbounded)")

    @property
    def n_states(self) -> int:
        return self.transitions.n_states

    @property
    def n_actions(self) -> int:
        return self.transitions.n_actions

    @property
    def swept_safety(self) -> np.ndarray:
        """The safety code each swept entry pays, shape (S, A, K, J) (padding entries: their cell's)."""
        if self.sweep_safety is not None:
            return self.sweep_safety
        return self.safety[self.transitions.sweep_state]

    @property
    def swept_charged(self) -> np.ndarray:
        """Which swept entries pay their cost, shape (S, A, K, J).

        An entry pays where the ego's centre is (:attr:`Transitions.sweep_centre`, one cell
        per column) and wherever the footprint touches a hazard (``un``, ``hr``, ``lr``,
        :attr:`SafetyState.is_hazard`, in :attr:`swept_safety`). A safe sliver that the
        body's margin reaches into pays nothing: counting it would charge a straight move,
        whose body overlaps three rows, more safe-cell draws per column than the paper's
        one. Padding entries are ``False``.
        """
        tr = self.transitions
        return (tr.sweep_delay >= 0) & (tr.sweep_centre | _HAZARD_OF_CODE[self.swept_safety])

    @classmethod
    def on_grid(cls, grid: GridSpec, safety_map: np.ndarray, rewards: RewardModel, gamma: float, *,
                controller: ControllerModel = ControllerModel(), forward_edge: ForwardEdge = "exit",
                absorbing: Iterable[SafetyState] = (SafetyState.UN, SafetyState.TG),
                footprint_width_m: float | None = None) -> "LocalMDP":
        """The grid-world local MDP with the safety map ``safety_map`` of shape (rows, cols).

        ``safety_map`` holds :class:`SafetyState` values, their string values or codes;
        see :func:`grid_transitions` for ``controller``, ``forward_edge`` and ``footprint_width_m``.
        """
        if not isinstance(grid, GridSpec):
            raise ConfigError("grid", type(grid).__name__, "a GridSpec")
        return cls(transitions=grid_transitions(grid, controller, forward_edge, footprint_width_m),
                   safety=_safety_codes(safety_map, (grid.rows, grid.cols)).ravel(),
                   rewards=rewards, gamma=gamma, absorbing=frozenset(absorbing), grid=grid)

    def with_safety(self, safety_map: np.ndarray) -> "LocalMDP":
        """The next local MDP of the ground MDP: same transitions, a new safety map (swept entries pay their cells')."""
        shape = (self.grid.rows, self.grid.cols) if self.grid is not None else (self.n_states,)
        return LocalMDP(transitions=self.transitions, safety=_safety_codes(safety_map, shape).ravel(),
                        rewards=self.rewards, gamma=self.gamma, absorbing=self.absorbing, grid=self.grid)

    def with_rewards(self, rewards: RewardModel) -> "LocalMDP":
        """The same MDP with other cost distributions."""
        return LocalMDP(transitions=self.transitions, safety=self.safety, rewards=rewards,
                        gamma=self.gamma, absorbing=self.absorbing, grid=self.grid, sweep_safety=self.sweep_safety)

    def with_gamma(self, gamma: float) -> "LocalMDP":
        """The same MDP with another discount factor."""
        return LocalMDP(transitions=self.transitions, safety=self.safety, rewards=self.rewards,
                        gamma=gamma, absorbing=self.absorbing, grid=self.grid, sweep_safety=self.sweep_safety)

    def safety_map(self) -> np.ndarray:
        """Safety codes shaped (rows, cols) for a grid, (S,) otherwise."""
        return self.safety.reshape(self.grid.rows, self.grid.cols) if self.grid is not None else self.safety


def _code_array(name: str, value: object, shape: tuple[int, ...], what: str) -> np.ndarray:
    """``value`` as a read-only int8 array of safety codes of ``shape`` (raises ConfigError naming ``name``)."""
    arr = np.asarray(value)
    if arr.shape != shape or not np.issubdtype(arr.dtype, np.integer) or arr.min() < 0 or arr.max() >= len(SafetyState):
        raise ConfigError(name, f"{arr.dtype}{arr.shape}", f"{what} in [0, {len(SafetyState)})")
    arr = arr.astype(np.int8)
    arr.setflags(write=False)
    return arr


def _safety_codes(safety_map: object, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(safety_map)
    if arr.shape != shape:
        raise ConfigError("safety_map", arr.shape, f"an array of shape {shape}")
    if np.issubdtype(arr.dtype, np.integer):
        if arr.size and (arr.min() < 0 or arr.max() >= len(SafetyState)):
            raise ConfigError("safety_map", int(arr.max() if arr.max() >= len(SafetyState) else arr.min()),
                              f"safety codes in [0, {len(SafetyState)})")
        return arr.astype(np.int8)
    lookup = {z.value: z.code for z in SafetyState}
    lookup.update({z: z.code for z in SafetyState})
    flat = arr.ravel()
    try:
        codes = np.fromiter((lookup[v] for v in flat.tolist()), dtype=np.int8, count=flat.size)
    except (KeyError, TypeError):
        bad = next(v for v in flat.tolist() if not isinstance(v, (str, SafetyState)) or v not in lookup)
        raise ConfigError("safety_map", bad, f"safety states among {[z.value for z in SafetyState]}") from None
    return codes.reshape(shape)


def _longest_run(transitions: Transitions, terminal: np.ndarray) -> int | None:
    """Longest number of steps through non-terminal states before a run must end.

    Returns the largest height ``h`` over non-terminal states, where a state all of
    whose possible successors are terminal or exits has height 0; ``None`` when the
    non-terminal states contain a cycle (some run can go on forever). Peels the graph
    level by level, vectorised over states.
    """
    live = (transitions.prob > 0) & ~transitions.exits
    live &= ~terminal[transitions.next_state]
    live &= ~terminal[:, None, None]
    n_states = transitions.n_states
    pending = ~terminal.copy()
    succ = transitions.next_state
    height = -1
    while pending.any():
        # a pending state is ready when none of its live successors is pending
        blocked = (live & pending[succ]).any(axis=(1, 2))
        ready = pending & ~blocked
        if not ready.any():
            return None
        pending &= ~ready
        height += 1
        if height > n_states:
            return None
    return max(height, 0)
