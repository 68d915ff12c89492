"""The paper's Example 1: a 3-lane highway on an 11 x 39 grid (Section V, NOTES §3).

The road is 22 m wide (``y`` in [-11, 11] m, lane centres at -6, 0, 6 m; rows 0 and 10
are the road edges), each cell 2 m wide and 3.5 m long: 0.2 s of travel at 16.75 m/s,
39 columns about 8 s of preview. Column ``c`` of the grid is both a place and a time: the
ego reaches it ``c * 0.2 s`` from now, so a vehicle occupies cell ``(r, c)`` when its
predicted footprint at that time overlaps the cell (constant-velocity prediction).

:func:`static_safety_map` is the deterministic categorisation used before the risk
assessment unit exists: occupied cells are ``un``; cells within ``hr_margin_cells``
(Chebyshev distance) of an occupied cell are ``hr``, within ``lr_margin_cells`` ``lr``;
road-edge rows are ``lr``; the goal is the last column's lane centres (``tg``); the ego's
cell is ``cp``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ._validate import positive, real
from .mdp import ControllerModel, GridSpec, LocalMDP
from .rewards import RewardModel, paper_reward_model
from .safety import SafetyState

__all__ = ["Vehicle", "HighwayScenario", "paper_highway", "static_safety_map"]


@dataclass(frozen=True, slots=True)
class Vehicle:
    """Another road user: centre position, speed along ``x`` and footprint."""

    x_m: float
    y_m: float
    speed_mps: float = 0.0
    length_m: float = 7.0
    width_m: float = 4.0

    def __post_init__(self) -> None:
        for name in ("x_m", "y_m", "speed_mps"):
            object.__setattr__(self, name, real(f"vehicle.{name}", getattr(self, name)))
        for name in ("length_m", "width_m"):
            object.__setattr__(self, name, positive(f"vehicle.{name}", getattr(self, name)))


@dataclass(frozen=True, slots=True)
class HighwayScenario:
    """Everything needed to build the highway's local MDP at one instant."""

    grid: GridSpec
    ego_x_m: float
    ego_y_m: float
    ego_speed_mps: float
    vehicles: tuple[Vehicle, ...]
    rewards: RewardModel
    gamma: float
    alpha: float
    controller: ControllerModel = ControllerModel()
    goal_rows: tuple[int, ...] = (2, 5, 8)
    edge_rows: tuple[int, ...] = (0, 10)
    hr_margin_cells: int = 1
    lr_margin_cells: int = 2

    @property
    def dt_col_s(self) -> float:
        """Time the ego needs to advance one column."""
        return self.grid.cell_length_m / self.ego_speed_mps

    def start_cell(self) -> tuple[int, int]:
        """The ego's cell (column 0 is centred on the ego)."""
        return self.grid.cell_at(self.ego_x_m, self.ego_y_m)

    def mdp(self) -> LocalMDP:
        """The local MDP of the road ahead."""
        safety = static_safety_map(self)
        return LocalMDP.on_grid(self.grid, safety, self.rewards, self.gamma, controller=self.controller)


def paper_highway(rewards: RewardModel | None = None) -> HighwayScenario:
    """Example 1 at t = 0 with the paper's positions, speeds and parameters (NOTES §3).

    Vehicle 1's speed is not given in the paper; it is a static obstacle here.
    """
    grid = GridSpec(rows=11, cols=39, cell_width_m=2.0, cell_length_m=3.5, y_min_m=-11.0, x_min_m=-1.75)
    vehicles = (Vehicle(28.0, -4.0, 0.0), Vehicle(56.0, 0.0, 2.6),
                Vehicle(164.5, 6.0, -2.6), Vehicle(157.5, -6.0, -2.6))
    return HighwayScenario(grid=grid, ego_x_m=0.0, ego_y_m=1.0, ego_speed_mps=16.75, vehicles=vehicles,
                           rewards=rewards if rewards is not None else paper_reward_model(),
                           gamma=0.3, alpha=0.2)


def static_safety_map(scenario: HighwayScenario) -> np.ndarray:
    """Safety map (rows, cols) of :class:`SafetyState` codes; see the module docstring."""
    grid = scenario.grid
    cols = np.arange(grid.cols)
    t_s = (grid.x_min_m + (cols + 0.5) * grid.cell_length_m - scenario.ego_x_m) / scenario.ego_speed_mps
    x_lo = grid.x_min_m + cols * grid.cell_length_m
    y_lo = grid.y_min_m + np.arange(grid.rows) * grid.cell_width_m
    occupied = np.zeros((grid.rows, grid.cols), dtype=bool)
    for v in scenario.vehicles:
        x_c = v.x_m + v.speed_mps * t_s                                   # (cols,)
        in_x = (x_c + v.length_m / 2 > x_lo) & (x_c - v.length_m / 2 < x_lo + grid.cell_length_m)
        in_y = (v.y_m + v.width_m / 2 > y_lo) & (v.y_m - v.width_m / 2 < y_lo + grid.cell_width_m)
        occupied |= in_y[:, None] & in_x[None, :]
    z = np.full(occupied.shape, SafetyState.SA.code, dtype=np.int8)
    for rows in scenario.edge_rows:
        z[rows, :] = SafetyState.LR.code
    if occupied.any():
        near = lambda k: ndimage.binary_dilation(occupied, structure=np.ones((3, 3)), iterations=k) if k > 0 else occupied
        z[near(scenario.lr_margin_cells)] = SafetyState.LR.code
        z[near(scenario.hr_margin_cells)] = SafetyState.HR.code
    z[list(scenario.goal_rows), -1] = SafetyState.TG.code
    z[occupied] = SafetyState.UN.code
    row, col = scenario.start_cell()
    z[row, col] = SafetyState.CP.code
    return z
