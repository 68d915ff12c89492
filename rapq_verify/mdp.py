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


@dataclass(frozen=True, slots=True)
class ControllerModel:
    """Success probabilities of the low-level controller for each high-level action.

    A move succeeds with ``p_straight_success`` (straight) or ``p_turn_success`` (left,
    right), landing in the intended row of the next column. A failed move slips to one
    of the two rows adjacent to the intended row, with equal probability. The road
    edges act as walls: an intended row off the road becomes the edge row, and a slip
    off the road stays in the edge row. The paper
    (Section III) only requires turns to succeed less often than going straight.
    """

    p_straight_success: float = 0.95
    p_turn_success: float = 0.8

    def __post_init__(self) -> None:
        p_s = probability("controller.p_straight_success", self.p_straight_success)
        p_t = probability("controller.p_turn_success", self.p_turn_success)
        if p_t > p_s:
            raise ConfigError("controller.p_turn_success", p_t,
                              f"a turn success probability <= p_straight_success = {p_s}")
        object.__setattr__(self, "p_straight_success", p_s)
        object.__setattr__(self, "p_turn_success", p_t)

    def success(self, action: Action) -> float:
        """Probability that ``action`` lands in its intended row."""
        return self.p_straight_success if action is Action.STRAIGHT else self.p_turn_success


@dataclass(frozen=True, slots=True)
class Transitions:
    """Transition probabilities in successor-list form.

    Parameters
    ----------
    next_state : ndarray of int, shape (S, A, K)
        Successor state indices; entries with ``exits`` set are ignored.
    prob : ndarray of float, shape (S, A, K)
        :math:`\\bar P(s' \\mid s, a)` per successor; every ``prob[s, a]`` sums to 1.
        Padding entries have probability 0.
    exits : ndarray of bool, shape (S, A, K)
        Successor is "off the grid": the run ends there at no cost.
    """

    next_state: np.ndarray
    prob: np.ndarray
    exits: np.ndarray

    def __post_init__(self) -> None:
        prob = np.asarray(self.prob, dtype=float)
        if prob.ndim != 3 or prob.shape[0] < 1 or prob.shape[1] < 1 or prob.shape[2] < 1:
            raise ConfigError("transitions.prob", prob.shape, "an array of shape (S, A, K) with S, A, K >= 1")
        n_states = prob.shape[0]
        nxt = np.asarray(self.next_state)
        if nxt.shape != prob.shape or not np.issubdtype(nxt.dtype, np.integer):
            raise ConfigError("transitions.next_state", f"{nxt.dtype}{nxt.shape}",
                              f"an integer array of shape {prob.shape}")
        exits = np.asarray(self.exits, dtype=bool)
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
        nxt = np.where(live, nxt, 0).astype(np.intp)
        for name, arr in (("next_state", nxt), ("prob", prob), ("exits", exits)):
            arr = np.array(arr, copy=True)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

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
                     forward_edge: ForwardEdge = "exit") -> Transitions:
    """Transitions of the grid world under ``controller`` (vectorised, no per-cell loops).

    Every action moves one column forward; see :class:`ControllerModel` for the rows.
    ``forward_edge`` says what a move from the last column does: ``"exit"`` leaves the
    preview (terminal, no cost), ``"stay"`` keeps the column (the row still changes).
    The result depends on the grid's shape only and is shared (its arrays are read-only).
    """
    if forward_edge not in ("exit", "stay"):
        raise ConfigError("forward_edge", forward_edge, "'exit' or 'stay'")
    if not isinstance(controller, ControllerModel):
        raise ConfigError("controller", type(controller).__name__, "a ControllerModel")
    return _grid_transitions(grid.rows, grid.cols, controller, forward_edge)


@functools.lru_cache(maxsize=64)
def _grid_transitions(m: int, n: int, controller: ControllerModel, forward_edge: ForwardEdge) -> Transitions:
    rows, cols = np.divmod(np.arange(m * n), n)
    actions = tuple(Action)
    step = np.array([a.row_step for a in actions])
    p_ok = np.array([controller.success(a) for a in actions])
    target = np.clip(rows[:, None] + step[None, :], 0, m - 1)          # (S, A)
    cand = np.stack([target, target - 1, target + 1], axis=2)           # (S, A, 3)
    prob = np.broadcast_to(np.stack([p_ok, (1 - p_ok) / 2, (1 - p_ok) / 2], axis=1)[None], cand.shape)
    cand = np.clip(cand, 0, m - 1)
    next_col = cols + 1
    exits = np.broadcast_to((next_col >= n)[:, None, None], cand.shape)
    if forward_edge == "stay":
        next_col = np.minimum(next_col, n - 1)
        exits = np.zeros(cand.shape, dtype=bool)
    nxt = cand * n + next_col[:, None, None]
    return Transitions(next_state=nxt, prob=prob, exits=exits)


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
    """

    transitions: Transitions
    safety: np.ndarray
    rewards: RewardModel
    gamma: float
    absorbing: frozenset = frozenset({SafetyState.UN, SafetyState.TG})
    grid: GridSpec | None = None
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
        safety = np.asarray(self.safety)
        n_states = self.transitions.n_states
        if safety.shape != (n_states,) or not np.issubdtype(safety.dtype, np.integer) \
                or safety.min() < 0 or safety.max() >= len(SafetyState):
            raise ConfigError("safety", f"{safety.dtype}{safety.shape}",
                              f"{n_states} safety-state codes in [0, {len(SafetyState)})")
        safety = safety.astype(np.int8)
        safety.setflags(write=False)
        object.__setattr__(self, "safety", safety)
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

    @classmethod
    def on_grid(cls, grid: GridSpec, safety_map: np.ndarray, rewards: RewardModel, gamma: float, *,
                controller: ControllerModel = ControllerModel(), forward_edge: ForwardEdge = "exit",
                absorbing: Iterable[SafetyState] = (SafetyState.UN, SafetyState.TG)) -> "LocalMDP":
        """The grid-world local MDP with the safety map ``safety_map`` of shape (rows, cols).

        ``safety_map`` holds :class:`SafetyState` values, their string values or codes.
        """
        if not isinstance(grid, GridSpec):
            raise ConfigError("grid", type(grid).__name__, "a GridSpec")
        return cls(transitions=grid_transitions(grid, controller, forward_edge),
                   safety=_safety_codes(safety_map, (grid.rows, grid.cols)).ravel(),
                   rewards=rewards, gamma=gamma, absorbing=frozenset(absorbing), grid=grid)

    def with_safety(self, safety_map: np.ndarray) -> "LocalMDP":
        """The next local MDP of the ground MDP: same transitions, a new safety map."""
        shape = (self.grid.rows, self.grid.cols) if self.grid is not None else (self.n_states,)
        return LocalMDP(transitions=self.transitions, safety=_safety_codes(safety_map, shape).ravel(),
                        rewards=self.rewards, gamma=self.gamma, absorbing=self.absorbing, grid=self.grid)

    def with_rewards(self, rewards: RewardModel) -> "LocalMDP":
        """The same MDP with other cost distributions."""
        return LocalMDP(transitions=self.transitions, safety=self.safety, rewards=rewards,
                        gamma=self.gamma, absorbing=self.absorbing, grid=self.grid)

    def with_gamma(self, gamma: float) -> "LocalMDP":
        """The same MDP with another discount factor."""
        return LocalMDP(transitions=self.transitions, safety=self.safety, rewards=self.rewards,
                        gamma=gamma, absorbing=self.absorbing, grid=self.grid)

    def safety_map(self) -> np.ndarray:
        """Safety codes shaped (rows, cols) for a grid, (S,) otherwise."""
        return self.safety.reshape(self.grid.rows, self.grid.cols) if self.grid is not None else self.safety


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
