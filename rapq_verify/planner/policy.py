"""Greedy plans: from a Q result to the waypoint sequence of the grid."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid.reference import LateralReference

from ..errors import ConfigError
from ..mdp import GridSpec, LocalMDP
from ..safety import Action, SafetyState
from .result import QResult

__all__ = ["Move", "Plan", "Shield", "shield_of", "plan_path", "plan_reference"]


@dataclass(frozen=True, slots=True)
class Move:
    """One executed action of a plan: from ``(row, col)`` to ``end_row`` across ``columns`` columns."""

    action: Action
    row: int
    col: int
    end_row: int
    columns: int


@dataclass(frozen=True, slots=True)
class Plan:
    """The planned path: the most likely run of the greedy policy from a start cell.

    Attributes
    ----------
    cells : tuple of (row, col)
        The cells the actions end in, the start first (a lane change of ``k`` columns
        jumps ``k`` columns).
    actions : tuple of Action
        Action taken in each cell but the last.
    moves : tuple of Move
        The same actions with their start cell, end row and columns (also the last
        action when it leaves the grid).
    waypoints_m : ndarray, shape (C, 2)
        The planned centre line at every column centre from the start to the last
        column the plan reaches: each move follows the quintic smoothstep from its start
        row's centre to its end row's centre across its columns (the profile the tracked
        reference uses, :func:`plan_reference`).
    end : {"goal", "unsafe", "exit", "terminal", "horizon"}
        Why the path ends: a ``tg`` cell, an ``un`` cell, leaving the grid, another
        absorbing state, or the step limit.
    expected_cost : float
        :math:`V(s_0)`, the risk-averse cost-to-go of the start cell.
    shielded : bool
        The plan was chosen under a :class:`Shield` from a state it declares safe: its
        intended path avoids every ``hr`` and ``un`` cell it sweeps up to the end of the
        preview. ``False``: no such path existed (or no shield was used).
    """

    cells: tuple[tuple[int, int], ...]
    actions: tuple[Action, ...]
    waypoints_m: np.ndarray
    end: str
    expected_cost: float
    moves: tuple[Move, ...] = ()
    shielded: bool = False

    @property
    def reached_goal(self) -> bool:
        return self.end == "goal"


def plan_reference(grid: GridSpec, start_row: int, moves: tuple[Move, ...], start_y_m: float | None = None,
                   settle_columns: int = 1) -> LateralReference:
    """The plan's centre line :math:`Y_p(x)`: the start row's centre plus one smoothstep per move.

    A move from column ``c`` over ``k`` columns spans :math:`[x_c, x_c + kL]` (``x_c`` the
    column's centre) between its rows' centres: the same profile the local MDP's swept
    cells are computed from (:func:`rapq_verify.mdp.sweep_pattern`), so the reference
    the vehicle tracks is the plan.

    ``start_y_m`` is where the vehicle actually is when the plan starts (default: the start
    row's centre). An offset from the row's centre is not stepped but blended in: when the
    first lane change starts within ``settle_columns`` columns of the plan's start, it starts
    at the plan's start instead, from ``start_y_m``, and ends where it ends; otherwise a move
    from ``start_y_m`` to the row's centre over ``settle_columns`` columns comes first.
    Either is gentler than a lane change.
    """
    centre = grid.centre_m(start_row, 0)[1]
    x0 = grid.centre_m(start_row, moves[0].col if moves else 0)[0]          # where the plan starts
    rows = [(grid.centre_m(mv.row, mv.col)[0], mv.columns * grid.cell_length_m, (mv.end_row - mv.row) * grid.cell_width_m)
            for mv in moves if mv.end_row != mv.row]
    y0 = centre if start_y_m is None else float(start_y_m)
    offset = centre - y0
    if abs(offset) > 1e-9 * grid.cell_width_m:
        if rows and rows[0][0] - x0 < settle_columns * grid.cell_length_m:
            x1, first_length, first_delta = rows[0]
            rows[0] = (x0, x1 - x0 + first_length, first_delta + offset)
        else:
            rows.insert(0, (x0, settle_columns * grid.cell_length_m, offset))
    start, length, delta = (np.array([r[i] for r in rows], dtype=float) for i in range(3))
    return LateralReference(initial_y_m=y0, start_x_m=start, length_m=length, delta_y_m=delta,
                            arrival_delay_m=np.zeros(len(rows)))


#: Safety codes a shielded path may not sweep or pass through: ``hr`` and ``un`` (indexed by code).
_BLOCKS = np.array([z in (SafetyState.HR, SafetyState.UN) for z in SafetyState])


@dataclass(frozen=True, slots=True)
class Shield:
    """Which actions keep a path free of high risk to the end of the preview.

    An action is *allowed* in a state when its intended outcome (the most likely
    successor) sweeps no ``hr`` or ``un`` cell (:attr:`LocalMDP.swept_safety`) and ends
    off the grid, in a ``tg`` cell, or in a *safe* state: one that is not itself ``hr`` or
    ``un`` and has an allowed action. This is the set of intended paths the FCU would
    find free of :math:`R_h` cells; a post-posed shield in the sense of Alshiekh et al.
    (AAAI 2018): the planner's ranking (its Q) is kept, and only actions that leave no
    such path are overridden.

    Attributes
    ----------
    safe : ndarray of bool, shape (S,)
    allowed : ndarray of bool, shape (S, A)
    """

    safe: np.ndarray
    allowed: np.ndarray

    def restricted(self, state: int, keep: np.ndarray) -> "Shield":
        """The same shield with only the actions ``keep`` (bool, shape (A,)) of ``state`` allowed.

        For a state whose actions are known to fare worse than the model says (e.g. the
        vehicle's actual, unsettled state at the plan's start); states before it are not
        revisited, so use it for a plan's start.
        """
        allowed = self.allowed.copy()
        allowed[state] &= np.asarray(keep, dtype=bool)
        safe = self.safe.copy()
        if self.allowed[state].any():       # a state without actions (a goal) keeps its own safety
            safe[state] = bool(allowed[state].any())
        for arr in (safe, allowed):
            arr.setflags(write=False)
        return Shield(safe=safe, allowed=allowed)


def shield_of(mdp: LocalMDP) -> Shield:
    """The :class:`Shield` of a grid-world ``mdp``: one backward sweep over its columns, vectorised per column.

    With ``forward_edge = "stay"`` a move from the last column stays in it; such a state is
    then safe only if it is a goal (the shield asks for a path that ends).
    """
    grid = mdp.grid
    if grid is None:
        raise ConfigError("mdp.grid", None, "a grid-world MDP (LocalMDP.on_grid) to shield")
    tr = mdp.transitions
    n_s, n_a = mdp.n_states, mdp.n_actions
    s_index, a_index = np.arange(n_s)[:, None], np.arange(n_a)[None, :]
    intended = np.argmax(tr.prob, axis=2)                                                  # (S, A)
    swept = mdp.swept_safety[s_index, a_index, intended]                                    # (S, A, J)
    used = tr.sweep_delay[s_index, a_index, intended] >= 0
    clear = ~(_BLOCKS[swept] & used).any(axis=2)
    nxt = tr.next_state[s_index, a_index, intended]
    leaves = tr.exits[s_index, a_index, intended]
    goal = mdp.safety == SafetyState.TG.code
    passable = ~_BLOCKS[mdp.safety] & ~(mdp.terminal & ~goal)
    ok = clear & passable[:, None]
    # column-major copies: one contiguous block per column for the backward pass
    by_col = np.arange(n_s).reshape(grid.rows, grid.cols).T.copy()                         # (cols, rows)
    ok_c, leaves_c, nxt_c = ok[by_col], leaves[by_col], nxt[by_col]                         # (cols, rows, A)
    safe = goal.copy()
    allowed_c = np.zeros(ok_c.shape, dtype=bool)
    for col in range(grid.cols - 1, -1, -1):        # every action moves at least one column forward
        allowed_c[col] = ok_c[col] & (leaves_c[col] | safe[nxt_c[col]])
        safe[by_col[col]] |= allowed_c[col].any(axis=1)
    allowed = np.empty((n_s, n_a), dtype=bool)
    allowed[by_col] = allowed_c
    for arr in (safe, allowed):
        arr.setflags(write=False)
    return Shield(safe=safe, allowed=allowed)


def plan_path(mdp: LocalMDP, result: QResult, start: tuple[int, int], max_steps: int | None = None,
              rng: np.random.Generator | None = None, shield: Shield | None = None) -> Plan:
    """Follow the greedy policy from ``start``.

    Without ``rng`` the path takes each action's most likely successor (the intended
    move). With ``rng`` it is one sampled run of the policy in the MDP: every move lands
    where :math:`\\bar P(\\cdot\\mid s, a)` puts it, i.e. with the low-level controller's
    failures (the paper's "randomness in traversing between the waypoints").

    With ``shield`` (:func:`shield_of`), in every state the shield calls safe the path takes
    the allowed action of least Q instead of the policy's; elsewhere the policy's.

    Parameters
    ----------
    mdp : LocalMDP
        A grid-world MDP (:meth:`LocalMDP.on_grid`), the one ``result`` solves.
    result : QResult
        Its solution (:func:`~rapq_verify.planner.solve`).
    start : (int, int)
        ``(row, column)`` of the ego's cell.
    max_steps : int, optional
        Most moves taken (default: the number of states; every plan ends before).
    rng : numpy.random.Generator, optional
        Draw each move's outcome (a sampled run) instead of taking the intended one.
    shield : Shield, optional
        Keep the path clear of high risk where the shield can (see above).

    Returns
    -------
    Plan
        The cells, actions, moves, waypoints [m], how the plan ends and its expected cost.
    """
    if rng is not None and not isinstance(rng, np.random.Generator):
        raise ConfigError("rng", rng, "a numpy.random.Generator or None")
    grid = mdp.grid
    if grid is None:
        raise ConfigError("mdp.grid", None, "a grid-world MDP (LocalMDP.on_grid) to plan waypoints on")
    state = grid.state(*start)
    if result.q.shape != (mdp.n_states, mdp.n_actions):
        raise ConfigError("result.q", result.q.shape, f"a Q of shape {(mdp.n_states, mdp.n_actions)}")
    tr = mdp.transitions
    limit = mdp.n_states if max_steps is None else int(max_steps)
    actions = tuple(Action)
    cells = [grid.cell(state)]
    taken: list[Action] = []
    moves: list[Move] = []
    end = "horizon"
    shielded = shield is not None and bool(shield.safe[state])
    for _ in range(limit):
        if mdp.terminal[state]:
            break
        a = int(result.policy[state])
        if shield is not None and shield.safe[state] and not shield.allowed[state, a]:
            a = int(np.argmin(np.where(shield.allowed[state], result.q[state], np.inf)))
        k = int(np.argmax(tr.prob[state, a])) if rng is None else int(rng.choice(tr.prob.shape[2], p=tr.prob[state, a]))
        taken.append(actions[a])
        row, col = grid.cell(state)
        end_row = grid.cell(int(tr.next_state[state, a, k]))[0]
        moves.append(Move(actions[a], row, col, end_row, int(tr.steps[a])))
        if tr.exits[state, a, k]:
            end = "exit"
            break
        state = int(tr.next_state[state, a, k])
        cells.append(grid.cell(state))
    code = int(mdp.safety[state])
    if mdp.terminal[state]:
        end = {SafetyState.TG.code: "goal", SafetyState.UN.code: "unsafe"}.get(code, "terminal")
    last_col = min(grid.cols - 1, moves[-1].col + moves[-1].columns) if moves else start[1]
    x_cols = np.array([grid.centre_m(0, c)[0] for c in range(start[1], last_col + 1)])
    waypoints = np.column_stack([x_cols, plan_reference(grid, start[0], tuple(moves)).y_m(x_cols)])
    return Plan(cells=tuple(cells), actions=tuple(taken), waypoints_m=waypoints, end=end,
                expected_cost=float(result.values[grid.state(*start)]), moves=tuple(moves), shielded=shielded)
