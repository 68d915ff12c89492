"""The paper's Example 1: a 3-lane highway on an 11 x 39 grid (Section V, docs/scenarios.md).

The road is 22 m wide (``y`` in [-11, 11] m, lane centres at -6, 0, 6 m; rows 0 and 10
are the road edges), each cell 2 m wide and 3.5 m long: 0.2 s of travel at 16.75 m/s,
39 columns about 8 s of preview. Column ``c`` of the grid is both a place and a time: the
ego reaches it ``c * 0.2 s`` from now, so a vehicle occupies cell ``(r, c)`` when its
predicted footprint at that time overlaps the cell (constant-velocity prediction).

:func:`highway_local_mdp` builds the local MDP from the risk assessment unit's
occupancy (:mod:`rapq_verify.rau`): safety states by thresholds, road-edge rows at least
``lr``, the last column's lane centres the goal (``tg``), the ego's cell ``cp``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from hybrid import EGO_LENGTH_M, EGO_WIDTH_M, LateralTracker, VehicleState
from hybrid.errors import HybridConfigError

from ._validate import positive, real
from .errors import ConfigError
from .mdp import ControllerModel, GridSpec, LocalMDP, Transitions, grid_transitions
from .rau import PredictedVehicle, RiskThresholds, categorise, cv_occupancy_strips
from .rewards import RewardModel, paper_reward_model
from .safety import SafetyState

__all__ = ["Vehicle", "HighwayScenario", "paper_highway", "highway_occupancy", "highway_local_mdp", "RiskMap",
           "highway_risk_map", "highway_occupancy_strips"]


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
    """Everything needed to build the highway's local MDP and to start a run.

    The ego starts at ``(ego_x_m, ego_y_m)`` with speed ``ego_speed_mps``, heading along
    the road; its side-slip and yaw rate default to Table II's initial values
    (``-0.2 rad``, ``0.7 rad/s``). Its body is ``ego_length_m`` x ``ego_width_m`` [m]
    (3.5 m x 2 m, Section V): the one place the planner, the FCU, the collision check, the
    report and the recording read it from. The planner's risk factor is not part of the
    road: it is :attr:`rapq_verify.pipeline.HighwaySettings.alpha`.
    """

    grid: GridSpec
    ego_x_m: float
    ego_y_m: float
    ego_speed_mps: float
    vehicles: tuple[Vehicle, ...]
    rewards: RewardModel
    gamma: float
    controller: ControllerModel = ControllerModel()
    goal_rows: tuple[int, ...] = (2, 5, 8)
    edge_rows: tuple[int, ...] = (0, 10)
    ego_sideslip_rad: float = -0.2
    ego_yaw_rate_radps: float = 0.7
    ego_length_m: float = EGO_LENGTH_M
    ego_width_m: float = EGO_WIDTH_M

    def __post_init__(self) -> None:
        if not isinstance(self.grid, GridSpec):
            raise ConfigError("grid", type(self.grid).__name__, "a GridSpec")
        for name in ("ego_x_m", "ego_y_m", "ego_sideslip_rad", "ego_yaw_rate_radps"):
            object.__setattr__(self, name, real(name, getattr(self, name)))
        object.__setattr__(self, "ego_speed_mps", positive("ego_speed_mps", self.ego_speed_mps))
        for name in ("ego_length_m", "ego_width_m"):
            object.__setattr__(self, name, positive(name, getattr(self, name)))
        try:                                      # the speed range of the tracked vehicle model
            LateralTracker().params.check_speed(self.ego_speed_mps, "ego_speed_mps")
        except HybridConfigError as err:
            raise ConfigError(err.field, err.value, err.expected) from None
        if not isinstance(self.vehicles, (tuple, list)) or not all(isinstance(v, Vehicle) for v in self.vehicles):
            raise ConfigError("vehicles", self.vehicles, "a tuple of Vehicle")
        object.__setattr__(self, "vehicles", tuple(self.vehicles))
        for name in ("goal_rows", "edge_rows"):
            rows = getattr(self, name)
            if not isinstance(rows, (tuple, list)):
                raise ConfigError(name, rows, f"a tuple of row indices in [0, {self.grid.rows})")
            if any(isinstance(r, bool) or not isinstance(r, (int, np.integer)) or not 0 <= r < self.grid.rows
                   for r in rows):
                raise ConfigError(name, rows, f"row indices in [0, {self.grid.rows})")
            object.__setattr__(self, name, tuple(int(r) for r in rows))
        self.start_cell()  # the ego starts on the road

    def initial_state(self) -> VehicleState:
        """The ego's state at t = 0 (yaw 0, Table II's side-slip and yaw rate by default)."""
        return VehicleState(x_m=self.ego_x_m, y_m=self.ego_y_m, yaw_rad=0.0, sideslip_rad=self.ego_sideslip_rad,
                            yaw_rate_radps=self.ego_yaw_rate_radps, speed_mps=self.ego_speed_mps)

    @property
    def dt_col_s(self) -> float:
        """Time the ego needs to advance one column."""
        return self.grid.cell_length_m / self.ego_speed_mps

    def start_cell(self) -> tuple[int, int]:
        """The ego's cell: its row, and column 0 (the local grid is centred on the ego in ``x``)."""
        g = self.grid
        row = math.floor((self.ego_y_m - g.y_min_m) / g.cell_width_m)
        if not 0 <= row < g.rows:
            raise ConfigError("ego_y_m", self.ego_y_m,
                              f"a lateral position on the road [{g.y_min_m:g}, {g.y_min_m + g.rows * g.cell_width_m:g}) m")
        return row, 0

    def predicted(self, x_m: np.ndarray | None = None, y_m: np.ndarray | None = None,
                  speed_mps: np.ndarray | None = None) -> tuple[PredictedVehicle, ...]:
        """The vehicles as the RAU predicts them (constant velocity, default uncertainty).

        ``x_m``, ``y_m``, ``speed_mps`` (one value per vehicle) replace the scenario's
        initial positions and speeds, e.g. with the traffic observed later in a run.
        """
        x = [v.x_m for v in self.vehicles] if x_m is None else x_m
        y = [v.y_m for v in self.vehicles] if y_m is None else y_m
        speed = [v.speed_mps for v in self.vehicles] if speed_mps is None else speed_mps
        return tuple(PredictedVehicle(float(xi), float(yi), float(vi), veh.length_m, veh.width_m)
                     for xi, yi, vi, veh in zip(x, y, speed, self.vehicles, strict=True))

    def mdp(self, thresholds: RiskThresholds = RiskThresholds()) -> LocalMDP:
        """The local MDP of the road ahead at t = 0, built by the RAU (:func:`highway_local_mdp`)."""
        return highway_local_mdp(self, self.ego_x_m, self.ego_y_m, self.ego_speed_mps, self.predicted(),
                                 thresholds)[0]


def paper_highway(rewards: RewardModel | None = None) -> HighwayScenario:
    """Example 1 at t = 0 with the paper's positions, speeds and parameters (docs/scenarios.md).

    Vehicle 1's speed is not given in the paper; it is a static obstacle here.
    """
    grid = GridSpec(rows=11, cols=39, cell_width_m=2.0, cell_length_m=3.5, y_min_m=-11.0, x_min_m=-1.75)
    vehicles = (Vehicle(28.0, -4.0, 0.0), Vehicle(56.0, 0.0, 2.6),
                Vehicle(164.5, 6.0, -2.6), Vehicle(157.5, -6.0, -2.6))
    return HighwayScenario(grid=grid, ego_x_m=0.0, ego_y_m=1.0, ego_speed_mps=16.75, vehicles=vehicles,
                           rewards=rewards if rewards is not None else paper_reward_model(),
                           gamma=0.3)


def highway_occupancy(scenario: HighwayScenario, ego_x_m: float, speed_mps: float,
                      vehicles: tuple[PredictedVehicle, ...]) -> tuple[GridSpec, np.ndarray, np.ndarray, float]:
    """The ego-centred space-time grid and its occupancy ``p[k, row, col]``.

    Column ``c`` is centred ``c`` cells ahead of the ego and reached after ``c * dt_col``;
    returns the grid, ``p`` (cell during interval ``k``), the interval centres relative to
    now and the column period ``dt_col = cell_length / speed``.
    """
    grid, p, _strips, times, dt_col = highway_occupancy_strips(scenario, ego_x_m, speed_mps, vehicles, 1)
    return grid, p, times, dt_col


def highway_occupancy_strips(scenario: HighwayScenario, ego_x_m: float, speed_mps: float,
                             vehicles: tuple[PredictedVehicle, ...], strips: int,
                             ) -> tuple[GridSpec, np.ndarray, np.ndarray | None, np.ndarray, float]:
    """:func:`highway_occupancy` plus, for ``strips = m > 1``, the occupancy of the rows' ``m`` strips each.

    Returns ``(grid, p, p_strips, times, dt_col)``; ``p_strips`` has shape (T, rows * m, cols)
    (:func:`rapq_verify.rau.strip_grid`), ``None`` for ``m = 1``. The arrays are read-only:
    the last few results are kept, keyed by every argument, since a replan reads the same
    preview as the risk assessment of the same instant.
    """
    return _occupancy_strips(scenario.grid, float(ego_x_m), float(speed_mps), tuple(vehicles), int(strips))


@lru_cache(maxsize=8)
def _occupancy_strips(base: GridSpec, ego_x_m: float, speed_mps: float, vehicles: tuple[PredictedVehicle, ...],
                      strips: int) -> tuple[GridSpec, np.ndarray, np.ndarray | None, np.ndarray, float]:
    grid = GridSpec(rows=base.rows, cols=base.cols, cell_width_m=base.cell_width_m, cell_length_m=base.cell_length_m,
                    y_min_m=base.y_min_m, x_min_m=ego_x_m - base.cell_length_m / 2)
    dt_col = grid.cell_length_m / speed_mps
    times = dt_col * np.arange(grid.cols)
    p, p_strips = cv_occupancy_strips(grid, times, dt_col, vehicles, strips)
    for arr in (p, p_strips, times):
        if arr is not None:
            arr.setflags(write=False)
    return grid, p, p_strips, times, dt_col


def _body_diagonal(p: np.ndarray, reach: int) -> np.ndarray:
    """Per (row, col), the largest probability over the intervals in which the ego's body overlaps the column."""
    cols = np.arange(p.shape[2])
    diag = p[cols, :, cols].T                                                         # (rows, cols)
    for j in range(1, reach + 1):        # the body overlaps column c while the ego is in columns c -+ j
        diag[:, j:] = np.maximum(diag[:, j:], p[cols[:-j], :, cols[j:]].T)
        diag[:, :-j] = np.maximum(diag[:, :-j], p[cols[j:], :, cols[:-j]].T)
    return diag


@dataclass(frozen=True, slots=True)
class RiskMap:
    """What the ego's body risks in each cell of the preview, read along the space-time diagonal.

    Attributes
    ----------
    grid : GridSpec
        The ego-centred grid.
    cells : ndarray, shape (rows, cols)
        Occupancy probability of cell ``(row, c)`` over the intervals in which the ego's body
        overlaps column ``c`` (the ego in column ``c`` at ``c * dt_col``).
    strips : ndarray, shape (rows * m, cols), or None
        The same for each of the ``m`` strips of every row (``None``: ``m = 1``).
    """

    grid: GridSpec
    cells: np.ndarray
    strips: np.ndarray | None

    @property
    def strips_per_row(self) -> int:
        return 1 if self.strips is None else self.strips.shape[0] // self.grid.rows


def highway_risk_map(scenario: HighwayScenario, ego_x_m: float, speed_mps: float,
                     vehicles: tuple[PredictedVehicle, ...], ego_length_m: float | None = None,
                     strips: int = 1) -> RiskMap:
    """The :class:`RiskMap` of the ego-centred preview (see :func:`highway_local_mdp` for ``ego_length_m``)."""
    grid, p, p_strips, _times, _dt = highway_occupancy_strips(scenario, ego_x_m, speed_mps, vehicles, strips)
    reach = 0 if ego_length_m is None else math.ceil(positive("ego_length_m", ego_length_m)
                                                       / (2 * grid.cell_length_m) - 1e-12)
    return RiskMap(grid, _body_diagonal(p, reach), None if p_strips is None else _body_diagonal(p_strips, reach))


def highway_local_mdp(scenario: HighwayScenario, ego_x_m: float, ego_y_m: float, speed_mps: float,
                      vehicles: tuple[PredictedVehicle, ...], thresholds: RiskThresholds,
                      controller: ControllerModel | None = None, ego_width_m: float | None = None,
                      ego_length_m: float | None = None, strips: int = 1,
                      risk: RiskMap | None = None) -> tuple[LocalMDP, tuple[int, int]]:
    """The ego-centred local MDP at one instant, from predicted traffic, and the ego's cell.

    The MDP reads the occupancy's space-time diagonal (cell ``(row, c)`` during interval
    ``c``); road-edge rows are at least ``lr``; the last column's lane centres are the goal.
    ``controller`` (default the scenario's) says what the actions do: with
    ``turn_columns = k > 1`` a lane change is a manoeuvre over ``k`` columns whose cost is
    that of every cell the ego's footprint (``ego_width_m`` wide, default one cell) sweeps.

    With ``ego_length_m`` the cell's probability is the largest over the intervals in which
    the ego's body overlaps the cell's column (a body of length ``l`` centred in column
    ``k`` reaches ``ceil(l / 2L)`` columns either side): the cells the FCU compares the
    body with. Default: the diagonal alone, the paper's point ego.

    With ``strips = m > 1`` a swept cell that the footprint covers only in part (its edge
    reaching into a neighbouring row) pays the safety state of the strips it covers: the
    largest probability of those of the row's ``m`` strips it overlaps, categorised alike,
    road-edge rows at least ``lr`` (:attr:`LocalMDP.sweep_safety`). Cells covered whole,
    and the cells' own states, are those of the whole cell. The high-risk boxes the FCU
    checks are cut to the same strips (:func:`rapq_verify.rau.risk_set`).

    ``risk``: the :func:`highway_risk_map` of the same arguments, if already computed.
    """
    if risk is None:
        risk = highway_risk_map(scenario, ego_x_m, speed_mps, vehicles, ego_length_m, strips)
    grid = risk.grid
    z = _safety_of(scenario, risk.cells, thresholds)
    goal = np.zeros(z.shape, dtype=bool)
    goal[list(scenario.goal_rows), -1] = True
    z[goal & (z == SafetyState.SA.code)] = SafetyState.TG.code
    row = min(max(int(np.floor((ego_y_m - grid.y_min_m) / grid.cell_width_m)), 0), grid.rows - 1)
    z[row, 0] = SafetyState.CP.code
    tr = grid_transitions(grid, scenario.controller if controller is None else controller, "exit", ego_width_m)
    swept = None
    if risk.strips is not None and tr.sweep_state.shape[3] > 1:
        partial, rows, strip_index = _strip_layout(tr, grid.cols, risk.strips_per_row)
        worst = np.take(np.append(risk.strips.ravel(), 0.0), strip_index).max(axis=0)
        swept = z.ravel()[tr.sweep_state]
        swept[partial] = _safety_of(scenario, worst, thresholds, rows)
    return LocalMDP(transitions=tr, safety=z.ravel(), rewards=scenario.rewards, gamma=scenario.gamma, grid=grid,
                    sweep_safety=swept), (row, 0)


_LAYOUTS: dict[tuple[int, int, int], tuple[Transitions, tuple[np.ndarray, ...], np.ndarray, np.ndarray]] = {}


def _strip_layout(tr: Transitions, cols: int, m: int) -> tuple[tuple[np.ndarray, ...], np.ndarray, np.ndarray]:
    """For the swept entries of ``tr`` that cover part of a row: the entries, their rows, and, shape
    (m, N), the flat indices into a (rows * m, cols) strip map of the strips each covers (by more than
    1e-9 of a row; -1 for a strip not covered: the last element, read from the map with a 0 appended). Depends on
    the (shared, cached) transitions only, so it is computed once per them."""
    key = (id(tr), cols, m)
    hit = _LAYOUTS.get(key)
    if hit is None or hit[0] is not tr:
        partial = tr.partial_entries
        rows, col = np.divmod(tr.sweep_state[partial], cols)
        lo, hi = tr.sweep_extent[partial][:, 0], tr.sweep_extent[partial][:, 1]
        index = np.empty((m, rows.size), dtype=np.intp)
        for i in range(m):                               # strip i of the row covers [i / m, (i + 1) / m]
            covered = (np.minimum(hi, (i + 1) / m) - np.maximum(lo, i / m)) > 1e-9
            index[i] = np.where(covered, (rows * m + i) * cols + col, -1)
        if len(_LAYOUTS) >= 32:
            _LAYOUTS.clear()
        hit = _LAYOUTS[key] = (tr, partial, rows, index)      # the entry keeps tr alive: its id stays its own
    return hit[1], hit[2], hit[3]


def _safety_of(scenario: HighwayScenario, p: np.ndarray, thresholds: RiskThresholds,
               rows: np.ndarray | None = None) -> np.ndarray:
    """Safety codes of probabilities ``p``, road-edge rows (``rows``: the row of each entry) at least ``lr``."""
    z = categorise(p, thresholds)
    n_rows = p.shape[0] if rows is None else int(rows.max(initial=-1)) + 1
    is_edge = np.zeros(max(n_rows, max(scenario.edge_rows, default=-1) + 1), dtype=bool)
    is_edge[list(scenario.edge_rows)] = True
    edge = is_edge[:p.shape[0], None] if rows is None else is_edge[rows]
    z[edge & (z == SafetyState.SA.code)] = SafetyState.LR.code
    return z
