"""The local MDP: grid transitions, the paper's 11 x 39 grid, terminal structure, errors."""

from __future__ import annotations

import numpy as np
import pytest

from rapq_verify.errors import ConfigError
from rapq_verify.highway import paper_highway
from rapq_verify.mdp import ControllerModel, GridSpec, LocalMDP, Transitions, grid_transitions
from rapq_verify.rewards import paper_reward_model
from rapq_verify.safety import Action, SafetyState


def test_grid_transitions_are_stochastic_and_follow_the_controller() -> None:
    grid = GridSpec(rows=5, cols=4)
    ctrl = ControllerModel(p_straight_success=0.9, p_turn_success=0.6)
    tr = grid_transitions(grid, ctrl)
    assert np.allclose(tr.prob.sum(axis=2), 1.0)
    dense = tr.dense()
    s = grid.state(2, 1)
    # straight: 0.9 ahead, 0.05 to each neighbouring row
    assert dense[s, Action.STRAIGHT.index, grid.state(2, 2)] == pytest.approx(0.9)
    assert dense[s, Action.STRAIGHT.index, grid.state(1, 2)] == pytest.approx(0.05)
    assert dense[s, Action.STRAIGHT.index, grid.state(3, 2)] == pytest.approx(0.05)
    # left (+1 row): 0.6 to row 3, failures slip to rows 2 and 4
    assert dense[s, Action.LEFT.index, grid.state(3, 2)] == pytest.approx(0.6)
    assert dense[s, Action.LEFT.index, grid.state(2, 2)] == pytest.approx(0.2)
    assert dense[s, Action.LEFT.index, grid.state(4, 2)] == pytest.approx(0.2)
    # the road edge is a wall: right from row 0 stays in row 0 (clipped target and slip)
    s0 = grid.state(0, 0)
    assert dense[s0, Action.RIGHT.index, grid.state(0, 1)] == pytest.approx(0.6 + 0.2)
    assert dense[s0, Action.RIGHT.index, grid.state(1, 1)] == pytest.approx(0.2)
    # moving on from the last column leaves the grid
    last = grid.state(2, 3)
    assert tr.exits[last].all() and dense[last].sum() == 0.0
    # turns succeed less often than going straight
    assert ctrl.success(Action.LEFT) < ctrl.success(Action.STRAIGHT)


def test_stay_edge_keeps_the_last_column() -> None:
    grid = GridSpec(rows=3, cols=2)
    tr = grid_transitions(grid, forward_edge="stay")
    assert not tr.exits.any()
    assert tr.dense()[grid.state(1, 1), Action.STRAIGHT.index, grid.state(1, 1)] == pytest.approx(0.95)


def test_dense_round_trip() -> None:
    tr = grid_transitions(GridSpec(rows=4, cols=3), forward_edge="stay")
    again = Transitions.from_dense(tr.dense())
    assert np.allclose(again.dense(), tr.dense())


def test_paper_grid_is_constructible_from_its_parameters() -> None:
    scenario = paper_highway()
    mdp = scenario.mdp()
    assert mdp.grid is not None
    assert (mdp.grid.rows, mdp.grid.cols, mdp.n_actions) == (11, 39, 3)
    assert mdp.n_states == 429
    z = mdp.safety_map()
    # lane centres y = -6, 0, 6 are the centres of rows 2, 5, 8
    assert [mdp.grid.centre_m(r, 0)[1] for r in (2, 5, 8)] == [-6.0, 0.0, 6.0]
    assert scenario.start_cell() == (6, 0) and z[6, 0] == SafetyState.CP.code
    # vehicle 1 (static at x = 28, y = -4, 7 m x 4 m) covers columns 7-9 (x centres 24.5-31.5), rows 2-4
    assert (z[2:5, 7:10] == SafetyState.UN.code).all()
    assert not (z[2:5, 6] == SafetyState.UN.code).any() and not (z[2:5, 10] == SafetyState.UN.code).any()
    # vehicle 2 (x = 56 + 2.6 t) meets column c at t = 0.2 c s: columns 18-20
    assert (z[4:7, 18:21] == SafetyState.UN.code).all() and not (z[4:7, 17] == SafetyState.UN.code).any()
    assert z[5, 38] == SafetyState.TG.code
    # the RAU sees vehicle 4 (x = 157.5 - 2.6 t, y = -6) reach the last columns of rows 1-3 (p >= tau_p)
    assert (z[1:4, 37:] == SafetyState.HR.code).all() and z[2, 38] != SafetyState.TG.code
    assert mdp.horizon is None  # not needed for gamma < 1
    assert mdp.with_gamma(1.0).horizon == 38  # every run leaves the 39 columns within 38 steps


def test_horizon_detects_cycles_and_terminal_cells() -> None:
    grid = GridSpec(rows=3, cols=3)
    z = np.full((3, 3), "sa", dtype=object)
    with pytest.raises(ConfigError, match="contain a cycle"):
        LocalMDP.on_grid(grid, z, paper_reward_model(), 1.0, forward_edge="stay")
    z[:, 2] = "tg"
    ended = LocalMDP.on_grid(grid, z, paper_reward_model(), 1.0, forward_edge="stay")
    assert ended.horizon == 1


def test_with_safety_keeps_transitions_and_changes_terminals() -> None:
    mdp = paper_highway().mdp()
    z = np.full((11, 39), SafetyState.SA.code, dtype=np.int8)
    nxt = mdp.with_safety(z)
    assert nxt.transitions is mdp.transitions and not nxt.terminal.any()


@pytest.mark.parametrize("make, match", [
    (lambda: GridSpec(rows=0, cols=39), r"grid\.rows = 0: expected a positive integer"),
    (lambda: GridSpec(rows=11, cols=-3), r"grid\.cols = -3: expected a positive integer"),
    (lambda: GridSpec(rows=11, cols=39, cell_width_m=0.0), r"grid\.cell_width_m = 0\.0"),
    (lambda: GridSpec(rows=11, cols=39, cell_length_m=float("nan")), r"grid\.cell_length_m = nan"),
    (lambda: ControllerModel(p_straight_success=1.2), r"controller\.p_straight_success = 1\.2"),
    (lambda: ControllerModel(p_straight_success=0.7, p_turn_success=0.9), r"controller\.p_turn_success = 0\.9"),
])
def test_bad_grid_and_controller(make, match) -> None:
    with pytest.raises(ConfigError, match=match):
        make()


def _dense_two_state(row_sum: float = 1.0) -> np.ndarray:
    p = np.zeros((2, 1, 2))
    p[0, 0, 1] = row_sum
    p[1, 0, 0] = 1.0
    return p


def test_transition_rows_must_sum_to_one() -> None:
    with pytest.raises(ConfigError, match=r"transitions\.prob\[s=0, a=0\] = 0\.9: expected probabilities summing to 1"):
        Transitions.from_dense(_dense_two_state(0.9))
    p = _dense_two_state()
    p[1, 0, 0] = -0.5
    p[1, 0, 1] = 1.5
    with pytest.raises(ConfigError, match=r"transitions\.prob\[.*\] = -0\.5: expected a finite probability >= 0"):
        Transitions.from_dense(p)
    p = _dense_two_state()
    p[0, 0, 1] = np.nan
    with pytest.raises(ConfigError, match=r"= nan: expected a finite probability"):
        Transitions.from_dense(p)
    with pytest.raises(ConfigError, match=r"transitions\.next_state\[.*\] = 7"):
        Transitions(next_state=np.array([[[7]]]), prob=np.ones((1, 1, 1)), exits=np.zeros((1, 1, 1), bool))


@pytest.mark.parametrize("gamma, match", [
    (0.0, r"gamma = 0\.0: expected a discount factor in \(0, 1\]"),
    (-0.3, r"gamma = -0\.3: expected a discount factor"),
    (1.5, r"gamma = 1\.5: expected a discount factor"),
    (float("nan"), r"gamma = nan"),
    (1.0, r"gamma = 1\.0: expected gamma < 1, or gamma = 1 with absorbing cells"),
])
def test_bad_gamma(gamma, match) -> None:
    tr = Transitions.from_dense(_dense_two_state())
    with pytest.raises(ConfigError, match=match):
        LocalMDP(transitions=tr, safety=np.array([1, 1]), rewards=paper_reward_model(), gamma=gamma,
                 absorbing=frozenset())


def test_gamma_one_is_accepted_with_absorbing_cells() -> None:
    tr = Transitions.from_dense(_dense_two_state())
    mdp = LocalMDP(transitions=tr, safety=np.array([SafetyState.SA.code, SafetyState.TG.code]),
                   rewards=paper_reward_model(), gamma=1.0)
    assert mdp.horizon == 0 and mdp.terminal.tolist() == [False, True]


def test_bad_safety_maps() -> None:
    grid = GridSpec(rows=2, cols=2)
    with pytest.raises(ConfigError, match=r"safety_map = \(3,\): expected an array of shape \(2, 2\)"):
        LocalMDP.on_grid(grid, np.zeros(3, dtype=int), paper_reward_model(), 0.5)
    with pytest.raises(ConfigError, match=r"safety_map = 'xx'"):
        LocalMDP.on_grid(grid, np.array([["sa", "xx"], ["sa", "sa"]]), paper_reward_model(), 0.5)
    with pytest.raises(ConfigError, match=r"safety_map = 9"):
        LocalMDP.on_grid(grid, np.array([[0, 9], [0, 0]]), paper_reward_model(), 0.5)
    with pytest.raises(ConfigError, match=r"absorbing = "):
        LocalMDP.on_grid(grid, np.zeros((2, 2), dtype=int), paper_reward_model(), 0.5, absorbing=("nope",))  # type: ignore[arg-type]
