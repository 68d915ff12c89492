"""Greedy plans: from a Q result to the waypoint sequence of the grid."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..mdp import LocalMDP
from ..safety import Action, SafetyState
from .result import QResult

__all__ = ["Plan", "plan_path"]


@dataclass(frozen=True, slots=True)
class Plan:
    """The planned path: the most likely run of the greedy policy from a start cell.

    Attributes
    ----------
    cells : tuple of (row, col)
        Visited cells, the start first.
    actions : tuple of Action
        Action taken in each cell but the last.
    waypoints_m : ndarray, shape (len(cells), 2)
        Cell centres ``(x_m, y_m)``.
    end : {"goal", "unsafe", "exit", "terminal", "horizon"}
        Why the path ends: a ``tg`` cell, an ``un`` cell, leaving the grid, another
        absorbing state, or the step limit.
    expected_cost : float
        :math:`V(s_0)`, the risk-averse cost-to-go of the start cell.
    """

    cells: tuple[tuple[int, int], ...]
    actions: tuple[Action, ...]
    waypoints_m: np.ndarray
    end: str
    expected_cost: float

    @property
    def reached_goal(self) -> bool:
        return self.end == "goal"


def plan_path(mdp: LocalMDP, result: QResult, start: tuple[int, int], max_steps: int | None = None,
              rng: np.random.Generator | None = None) -> Plan:
    """Follow the greedy policy from ``start``.

    Without ``rng`` the path takes each action's most likely successor (the intended
    move). With ``rng`` it is one sampled run of the policy in the MDP: every move lands
    where :math:`\\bar P(\\cdot\\mid s, a)` puts it, i.e. with the low-level controller's
    failures (the paper's "randomness in traversing between the waypoints").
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
    end = "horizon"
    for _ in range(limit):
        if mdp.terminal[state]:
            break
        a = int(result.policy[state])
        k = int(np.argmax(tr.prob[state, a])) if rng is None else int(rng.choice(tr.prob.shape[2], p=tr.prob[state, a]))
        taken.append(actions[a])
        if tr.exits[state, a, k]:
            end = "exit"
            break
        state = int(tr.next_state[state, a, k])
        cells.append(grid.cell(state))
    code = int(mdp.safety[state])
    if mdp.terminal[state]:
        end = {SafetyState.TG.code: "goal", SafetyState.UN.code: "unsafe"}.get(code, "terminal")
    waypoints = np.array([grid.centre_m(r, c) for r, c in cells])
    return Plan(cells=tuple(cells), actions=tuple(taken), waypoints_m=waypoints, end=end,
                expected_cost=float(result.values[grid.state(*start)]))
