"""Any traffic simulator's state -> the local MDP, the high-risk set and a risk-averse decision.

The adapter's public entry point for environments other than the project's own
simulations (highway-env, CARLA, SUMO, CommonRoad; docs/highway-env.md). A user hands
over what every simulator knows at one instant:

* the **lanes** (:class:`Lane`: centre ``y`` and width, any number, any widths);
* the **other vehicles** (:class:`TrafficVehicle`: centre, velocity with its lateral part,
  heading, length and width);
* the **ego** (:class:`EgoState`: centre, speed, heading, length and width),

all in one right-handed road frame: ``x`` along the road in the direction of travel,
``y`` to the *left*. :func:`traffic_local_mdp` returns the ego-centred local MDP of the
road ahead (rows lateral, columns forward, :mod:`rapq_verify.mdp`) built by the RAU
(:mod:`rapq_verify.rau`, :func:`rapq_verify.highway.highway_local_mdp`), the ego's cell,
and the high-risk set :math:`R_h` the FCU checks a trajectory against.

How the instant becomes the MDP:

* **Rows** span the lanes from the lowest lane edge to the highest, ``rows_per_lane``
  rows of the narrowest lane's width; each row belongs to the lane holding its centre.
  **Goal rows** are the rows at a lane centre (within half a row), **edge rows** (at least
  ``lr``) the rows whose centre lies in no lane: both follow from the lanes given (with
  abutting lanes there are no edge rows; a lane's outer rows are ordinary road).
* **Vehicles are inflated by the ego's body**: each vehicle's footprint is its heading-
  rotated rectangle's axis-aligned bound grown by the ego's own bound (a Minkowski sum
  of boxes), so the ego is its centre point in the MDP and in the FCU's check. Along the
  road the point crosses the whole cell during its interval; across it, the ego drives
  on its row's centre line, so the vehicle's inflated width is reduced by the row's width
  (the RAU grows a row by the footprint): a vehicle occupies a row exactly when its body
  meets the ego's body centred on the row (at least a point, for rows wider than both
  bodies together). A lane change therefore sweeps a full row's width around its centre
  line: while the centre is between two rows' centres the manoeuvre is charged for both
  rows (the union of their occupancies covers every position in between), and the FCU's
  footprint of the ego is as wide as a row for the same reason.
* **Prediction**: constant velocity, lateral part included, with Gaussian uncertainty
  (:class:`~rapq_verify.rau.PredictedVehicle`); a vehicle moving sideways stops on the
  centre of the next lane in its direction (lane changes end there; vehicles stay on the
  road).
* **Columns**: ``ceil(preview_m / cell_length_m)`` cells ahead of the ego; column ``c`` is
  reached ``c * cell_length_m / speed`` from now (the paper's space-time diagonal).

:func:`plan_traffic` is the per-decision planner: it picks the fastest candidate speed at
which the planner's shield finds a path free of high risk to the end of the preview,
solves the risk-averse MDP at that speed and returns the plan, its target lane and the
speed. :func:`intended_footprints` and :func:`check_intended` are the FCU as a monitor of
any policy: the ego's intended motion against :math:`R_h`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from hybrid.reference import smoothstep

from ._validate import positive, positive_int, real, std_dev
from .errors import ConfigError
from .fcu import FeasibilityChecker, FeasibilityResult, Footprints, RiskSet
from .highway import HighwayScenario, highway_local_mdp, highway_occupancy_strips
from .mdp import ControllerModel, GridSpec, LocalMDP
from .planner import Plan, QResult, plan_path, shield_of, solve
from .rau import PredictedVehicle, RiskThresholds, risk_set
from .rewards import RewardModel, paper_reward_model

__all__ = ["Lane", "TrafficVehicle", "EgoState", "TrafficSettings", "LocalTraffic", "road_layout",
           "predicted_vehicles", "traffic_local_mdp", "TrafficPlan", "plan_traffic", "intended_footprints",
           "check_intended", "REFERENCE_POINT_M"]

REFERENCE_POINT_M = 0.01
"""Side of the box that stands for the ego's centre point in the MDP's sweep and the FCU [m]
(the vehicles carry the ego's body, so the ego is a point; the FCU wants a positive size)."""


@dataclass(frozen=True, slots=True)
class Lane:
    """One lane: its centre line's lateral position and its width.

    Parameters
    ----------
    centre_y_m : float
        Lateral position of the lane's centre [m] (``y`` to the left of the direction of travel).
    width_m : float
        Lane width [m], > 0.
    """

    centre_y_m: float
    width_m: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre_y_m", real("lane.centre_y_m", self.centre_y_m))
        object.__setattr__(self, "width_m", positive("lane.width_m", self.width_m))


@dataclass(frozen=True, slots=True)
class TrafficVehicle:
    """Another road user at one instant.

    Parameters
    ----------
    x_m, y_m : float
        Centre [m] in the road frame.
    vx_mps, vy_mps : float
        Velocity [m/s]: along the road and to the left.
    heading_rad : float
        Heading [rad] from ``+x``, counter-clockwise (to the left).
    length_m, width_m : float
        Footprint [m], > 0.
    """

    x_m: float
    y_m: float
    vx_mps: float
    vy_mps: float = 0.0
    heading_rad: float = 0.0
    length_m: float = 5.0
    width_m: float = 2.0

    def __post_init__(self) -> None:
        for name in ("x_m", "y_m", "vx_mps", "vy_mps", "heading_rad"):
            object.__setattr__(self, name, real(f"vehicle.{name}", getattr(self, name)))
        for name in ("length_m", "width_m"):
            object.__setattr__(self, name, positive(f"vehicle.{name}", getattr(self, name)))


@dataclass(frozen=True, slots=True)
class EgoState:
    """The ego vehicle at one instant.

    Parameters
    ----------
    x_m, y_m : float
        Centre [m] in the road frame.
    speed_mps : float
        Speed along the road [m/s], > 0 (a column of the preview is reached after
        ``cell_length_m / speed_mps``).
    heading_rad : float
        Heading [rad] from ``+x``, counter-clockwise.
    length_m, width_m : float
        Footprint [m], > 0.
    """

    x_m: float
    y_m: float
    speed_mps: float
    heading_rad: float = 0.0
    length_m: float = 5.0
    width_m: float = 2.0

    def __post_init__(self) -> None:
        for name in ("x_m", "y_m", "heading_rad"):
            object.__setattr__(self, name, real(f"ego.{name}", getattr(self, name)))
        for name in ("speed_mps", "length_m", "width_m"):
            object.__setattr__(self, name, positive(f"ego.{name}", getattr(self, name)))


@dataclass(frozen=True, slots=True)
class TrafficSettings:
    """How an instant of traffic becomes the local MDP (see the module docstring).

    Parameters
    ----------
    cell_length_m : float
        Forward size of a cell [m].
    preview_m : float
        Distance ahead of the ego the grid covers [m]: ``ceil(preview_m / cell_length_m)`` columns.
    rows_per_lane : int
        Rows across the narrowest lane (a lane change of the MDP moves one row).
    thresholds : RiskThresholds
        Occupancy thresholds of the safety states.
    rewards : RewardModel
        Cost distributions of the safety states (default: the paper's Example 1).
    gamma : float
        Discount factor of the MDP.
    controller : ControllerModel
        What the env's low-level controller makes of an action; ``turn_columns`` should be
        the columns its lane change takes at the ego's speed.
    sigma_x_m, sigma_y_m, sigma_speed_mps : float
        Prediction uncertainty of every vehicle [m, m, m/s] (:class:`~rapq_verify.rau.PredictedVehicle`).
    lane_change_s : float or None
        How long the env's controller takes for a lane change [s]; with it, a lane change
        of the MDP takes ``ceil(lane_change_s * speed / cell_length_m)`` columns at the
        ego's speed (``controller.turn_columns`` otherwise).
    """

    cell_length_m: float = 5.0
    preview_m: float = 200.0
    rows_per_lane: int = 1
    thresholds: RiskThresholds = RiskThresholds()
    rewards: RewardModel = field(default_factory=paper_reward_model)
    gamma: float = 0.3
    controller: ControllerModel = ControllerModel()
    sigma_x_m: float = 0.25
    sigma_y_m: float = 0.25
    sigma_speed_mps: float = 0.3
    lane_change_s: float | None = None

    def __post_init__(self) -> None:
        if self.lane_change_s is not None:
            object.__setattr__(self, "lane_change_s", positive("traffic.lane_change_s", self.lane_change_s))
        for name in ("cell_length_m", "preview_m", "sigma_x_m", "sigma_y_m"):
            object.__setattr__(self, name, positive(f"traffic.{name}", getattr(self, name)))
        object.__setattr__(self, "sigma_speed_mps", std_dev("traffic.sigma_speed_mps", self.sigma_speed_mps))
        object.__setattr__(self, "rows_per_lane", positive_int("traffic.rows_per_lane", self.rows_per_lane))
        gamma = real("traffic.gamma", self.gamma)
        if not 0.0 < gamma <= 1.0:
            raise ConfigError("traffic.gamma", gamma, "a discount factor in (0, 1]")
        object.__setattr__(self, "gamma", gamma)
        for name, tp in (("thresholds", RiskThresholds), ("rewards", RewardModel), ("controller", ControllerModel)):
            if not isinstance(getattr(self, name), tp):
                raise ConfigError(f"traffic.{name}", type(getattr(self, name)).__name__, f"a {tp.__name__}")

    def controller_at(self, speed_mps: float) -> ControllerModel:
        """The controller model at ``speed_mps``: :attr:`controller` with the lane change's columns at that speed."""
        if self.lane_change_s is None:
            return self.controller
        k = max(1, math.ceil(self.lane_change_s * positive("speed_mps", speed_mps) / self.cell_length_m - 1e-9))
        return self.controller if k == self.controller.turn_columns else \
            dataclasses.replace(self.controller, turn_columns=k, turn_sweep=None)

    @property
    def cols(self) -> int:
        """Columns of the grid."""
        return math.ceil(self.preview_m / self.cell_length_m - 1e-9)


@dataclass(frozen=True, slots=True)
class RoadLayout:
    """The rows of the lanes: the grid's lateral geometry and what each row is.

    Attributes
    ----------
    y_min_m, cell_width_m : float
        Lower edge of row 0 and the row width [m].
    rows : int
    lane_of_row : tuple of int
        The lane (index into the lanes given) holding each row's centre, ``-1`` for none.
    goal_rows, edge_rows : tuple of int
    """

    y_min_m: float
    cell_width_m: float
    rows: int
    lane_of_row: tuple[int, ...]
    goal_rows: tuple[int, ...]
    edge_rows: tuple[int, ...]

    def row_of(self, y_m: float) -> int:
        """The row holding ``y_m`` (clipped to the grid)."""
        return min(max(math.floor((y_m - self.y_min_m) / self.cell_width_m), 0), self.rows - 1)


def _lanes(lanes: object) -> tuple[Lane, ...]:
    if not isinstance(lanes, (tuple, list)) or not lanes or not all(isinstance(v, Lane) for v in lanes):
        raise ConfigError("lanes", lanes, "a non-empty sequence of Lane")
    return tuple(lanes)


@functools.lru_cache(maxsize=64)
def road_layout(lanes: tuple[Lane, ...], rows_per_lane: int = 1) -> RoadLayout:
    """The rows of ``lanes`` (see the module docstring): ``rows_per_lane`` rows of the narrowest lane's width."""
    lanes = _lanes(lanes)
    per_lane = positive_int("traffic.rows_per_lane", rows_per_lane)
    lo = min(ln.centre_y_m - ln.width_m / 2 for ln in lanes)
    hi = max(ln.centre_y_m + ln.width_m / 2 for ln in lanes)
    width = min(ln.width_m for ln in lanes) / per_lane
    rows = math.ceil((hi - lo) / width - 1e-9)
    centres = lo + (np.arange(rows) + 0.5) * width
    lane_of_row, goal = [], []
    for r, yc in enumerate(centres):
        inside = [i for i, ln in enumerate(lanes) if abs(yc - ln.centre_y_m) < ln.width_m / 2 - 1e-9]
        lane_of_row.append(min(inside, key=lambda i: abs(yc - lanes[i].centre_y_m)) if inside else -1)
        if any(abs(yc - ln.centre_y_m) <= width / 2 + 1e-9 for ln in lanes):
            goal.append(r)
    edge = tuple(r for r, lane in enumerate(lane_of_row) if lane < 0)
    return RoadLayout(y_min_m=lo, cell_width_m=width, rows=rows, lane_of_row=tuple(lane_of_row),
                      goal_rows=tuple(goal), edge_rows=edge)


def _box(length_m: float, width_m: float, heading_rad: float) -> tuple[float, float]:
    """Length and width of the axis-aligned bound of a ``length x width`` rectangle turned by ``heading_rad``."""
    c, s = abs(math.cos(heading_rad)), abs(math.sin(heading_rad))
    return length_m * c + width_m * s, length_m * s + width_m * c


def predicted_vehicles(vehicles: tuple[TrafficVehicle, ...] | list[TrafficVehicle],
                       lanes: tuple[Lane, ...] | list[Lane],
                       ego: EgoState, settings: TrafficSettings = TrafficSettings()) -> tuple[PredictedVehicle, ...]:
    """The vehicles as the RAU predicts them: inflated by the ego's body (its width relative to the row's, see the
    module docstring), lateral motion ending on the next lane's centre."""
    if not isinstance(vehicles, (tuple, list)) or not all(isinstance(v, TrafficVehicle) for v in vehicles):
        raise ConfigError("vehicles", vehicles, "a sequence of TrafficVehicle")
    lanes = _lanes(lanes)
    centres = np.sort([ln.centre_y_m for ln in lanes])
    row_width = road_layout(lanes, settings.rows_per_lane).cell_width_m
    ego_l, ego_w = _box(ego.length_m, ego.width_m, ego.heading_rad)
    out = []
    for v in vehicles:
        length, width = _box(v.length_m, v.width_m, v.heading_rad)
        stop = None
        if v.vy_mps > 0:
            ahead = centres[centres > v.y_m + 1e-9]
            stop = float(ahead[0]) if ahead.size else float(centres[-1])
        elif v.vy_mps < 0:
            ahead = centres[centres < v.y_m - 1e-9]
            stop = float(ahead[-1]) if ahead.size else float(centres[0])
        out.append(PredictedVehicle(v.x_m, v.y_m, v.vx_mps, length + ego_l,
                                    max(width + ego_w - row_width, REFERENCE_POINT_M), settings.sigma_x_m,
                                    settings.sigma_y_m, settings.sigma_speed_mps, lateral_speed_mps=v.vy_mps,
                                    y_stop_m=stop))
    return tuple(out)


@dataclass(frozen=True, slots=True)
class LocalTraffic:
    """The local MDP of one instant, the ego's cell and the high-risk set (:func:`traffic_local_mdp`).

    Attributes
    ----------
    mdp : LocalMDP
        The ego-centred local MDP (grid-world, :meth:`~rapq_verify.mdp.LocalMDP.on_grid`).
    start : (int, int)
        The ego's cell ``(row, 0)``.
    grid : GridSpec
        The ego-centred grid (column 0 centred on the ego).
    layout : RoadLayout
        What each row is (lane, goal, edge).
    lanes : tuple of Lane
    risk : RiskSet or None
        :math:`R_h`: every (interval, cell) of occupancy at least ``tau_p``, at absolute times
        (``time_s`` + the interval's offset); ``None`` when not asked for.
    occupancy : ndarray, shape (T, rows, cols)
        Occupancy probability of every cell in every interval (read-only).
    times_s : ndarray, shape (T,)
        Interval centres relative to the instant [s].
    dt_col_s : float
        Time the ego takes to advance one column [s].
    predicted : tuple of PredictedVehicle
        The inflated, predicted vehicles the occupancy is of.
    ego : EgoState
    time_s : float
        The instant [s].
    tau_p : float
        The RAU's risk threshold the states and :math:`R_h` were cut at.
    lane_change_s : float or None
        The settings' lane-change time [s] (:attr:`TrafficSettings.lane_change_s`).
    """

    mdp: LocalMDP
    start: tuple[int, int]
    grid: GridSpec
    layout: RoadLayout
    lanes: tuple[Lane, ...]
    risk: RiskSet | None = field(repr=False)
    occupancy: np.ndarray = field(repr=False)
    times_s: np.ndarray = field(repr=False)
    dt_col_s: float
    predicted: tuple[PredictedVehicle, ...] = field(repr=False)
    ego: EgoState
    time_s: float = 0.0
    tau_p: float = 0.1
    lane_change_s: float | None = None

    def lane_of_row(self, row: int) -> int:
        """The lane of ``row``; a row in no lane (an edge) maps to the lane nearest its centre."""
        lane = self.layout.lane_of_row[row]
        if lane >= 0:
            return lane
        yc = self.grid.centre_m(row, 0)[1]
        return int(np.argmin([abs(yc - ln.centre_y_m) for ln in self.lanes]))


@functools.lru_cache(maxsize=32)
def _scenario(grid: GridSpec, ego_x_m: float, ego_y_m: float, speed_mps: float, settings: TrafficSettings,
              layout: RoadLayout) -> HighwayScenario:
    """The road, costs and controller as :func:`~rapq_verify.highway.highway_local_mdp` takes them (no vehicles:
    the predicted traffic is passed beside it)."""
    return HighwayScenario(grid=grid, ego_x_m=ego_x_m, ego_y_m=ego_y_m, ego_speed_mps=speed_mps, vehicles=(),
                           rewards=settings.rewards, gamma=settings.gamma,
                           controller=settings.controller_at(speed_mps),
                           goal_rows=layout.goal_rows, edge_rows=layout.edge_rows)


def traffic_local_mdp(vehicles: tuple[TrafficVehicle, ...] | list[TrafficVehicle], lanes: tuple[Lane, ...] | list[Lane],
                      ego: EgoState, settings: TrafficSettings = TrafficSettings(), time_s: float = 0.0,
                      high_risk: bool = True) -> LocalTraffic:
    """The local MDP of the road ahead, the ego's cell and the high-risk set, from one instant of traffic.

    Parameters
    ----------
    vehicles : sequence of TrafficVehicle
        The other road users (any number, none included); their footprints are inflated by
        the ego's body.
    lanes : sequence of Lane
        The lanes of the road at the ego (any number, any widths); they set the rows, goal
        rows and edge rows.
    ego : EgoState
        The ego; its centre must lie on the lanes' span and its speed in the tracked vehicle
        model's range (2 to 40 m/s).
    settings : TrafficSettings
        Grid, costs, thresholds, controller and prediction uncertainty.
    time_s : float
        The instant [s]; the high-risk set's validity intervals are absolute times.
    high_risk : bool
        Build :math:`R_h` (``False``: :attr:`LocalTraffic.risk` is ``None``; the planner alone does not need it).

    Returns
    -------
    LocalTraffic
        The MDP, the ego's cell, the grid and layout, :math:`R_h`, the occupancy.

    Examples
    --------
    >>> lanes = [Lane(0.0, 4.0), Lane(4.0, 4.0), Lane(8.0, 4.0)]
    >>> ego = EgoState(x_m=0.0, y_m=4.0, speed_mps=25.0)
    >>> local = traffic_local_mdp([TrafficVehicle(30.0, 4.0, 20.0)], lanes, ego)
    >>> local.grid.rows, local.start
    (3, (1, 0))
    """
    lanes = _lanes(tuple(lanes) if isinstance(lanes, list) else lanes)
    if not isinstance(ego, EgoState):
        raise ConfigError("ego", type(ego).__name__, "an EgoState")
    if not isinstance(settings, TrafficSettings):
        raise ConfigError("settings", type(settings).__name__, "a TrafficSettings")
    return _local_mdp(predicted_vehicles(vehicles, lanes, ego, settings), lanes, ego, settings, real("time_s", time_s),
                      high_risk)


def _local_mdp(predicted: tuple[PredictedVehicle, ...], lanes: tuple[Lane, ...], ego: EgoState,
               settings: TrafficSettings, t0: float, high_risk: bool) -> LocalTraffic:
    """:func:`traffic_local_mdp` of vehicles already predicted (:func:`predicted_vehicles`)."""
    layout = road_layout(lanes, settings.rows_per_lane)
    grid = GridSpec(rows=layout.rows, cols=settings.cols, cell_width_m=layout.cell_width_m,
                    cell_length_m=settings.cell_length_m, y_min_m=layout.y_min_m,
                    x_min_m=-settings.cell_length_m / 2)
    if not layout.y_min_m <= ego.y_m < layout.y_min_m + layout.rows * layout.cell_width_m:
        raise ConfigError("ego.y_m", ego.y_m, f"a lateral position on the lanes [{layout.y_min_m:g}, "
                                              f"{layout.y_min_m + layout.rows * layout.cell_width_m:g}) m")
    scenario = _scenario(grid, ego.x_m, ego.y_m, ego.speed_mps, settings, layout)
    mdp, start = highway_local_mdp(scenario, ego.x_m, ego.y_m, ego.speed_mps, predicted, settings.thresholds,
                                   ego_width_m=layout.cell_width_m)
    local_grid, p, _strips, times, dt_col = highway_occupancy_strips(scenario, ego.x_m, ego.speed_mps, predicted, 1)
    risk = risk_set(local_grid, t0 + times, dt_col, p, settings.thresholds) if high_risk else None
    return LocalTraffic(mdp=mdp, start=start, grid=local_grid, layout=layout, lanes=lanes, risk=risk, occupancy=p,
                        times_s=times, dt_col_s=dt_col, predicted=predicted, ego=ego, time_s=t0,
                        tau_p=settings.thresholds.tau_p, lane_change_s=settings.lane_change_s)


@dataclass(frozen=True, slots=True)
class TrafficPlan:
    """One decision of the risk-averse planner (:func:`plan_traffic`).

    Attributes
    ----------
    speed_mps : float
        The chosen speed [m/s]: the fastest candidate with a high-risk-free path (else the slowest).
    target_lane : int
        The lane (index into the lanes given) the plan is in at the end of its first move
        (or of its moves that start within the look-ahead).
    local : LocalTraffic
        The local MDP at the chosen speed.
    result : QResult
        The planner's solution (with its certificate).
    plan : Plan
        The greedy, shielded path from the ego's cell.
    rejected_speeds_mps : tuple of float
        The faster candidates tried first whose start the shield does not call safe.
    planner_s : float
        Wall time of the decision [s].
    """

    speed_mps: float
    target_lane: int
    local: LocalTraffic = field(repr=False)
    result: QResult = field(repr=False)
    plan: Plan = field(repr=False)
    rejected_speeds_mps: tuple[float, ...]
    planner_s: float


def plan_traffic(vehicles: tuple[TrafficVehicle, ...] | list[TrafficVehicle], lanes: tuple[Lane, ...] | list[Lane],
                 ego: EgoState, alpha: float, speeds_mps: tuple[float, ...] | None = None,
                 settings: TrafficSettings = TrafficSettings(), lookahead_s: float = 0.0,
                 time_s: float = 0.0) -> TrafficPlan:
    """The risk-averse planner's decision at one instant: a speed, a plan and its target lane.

    For each candidate speed, fastest first, the local MDP at that speed
    (:func:`traffic_local_mdp`, the ego moving on at it) is shielded
    (:func:`~rapq_verify.planner.shield_of`); the first whose start the shield calls safe
    (a path free of ``hr`` and ``un`` cells to the end of the preview) is chosen, else the
    slowest. Its MDP is solved at risk factor ``alpha`` (:func:`~rapq_verify.planner.solve`)
    and the greedy path is followed under the shield
    (:func:`~rapq_verify.planner.plan_path`). The target lane is the lane of the end row of
    the plan's first move, or of the last move that starts less than ``lookahead_s`` from
    now (e.g. before the next decision): a lane change the plan puts later is left to a
    later decision (started early, it would sweep cells the plan did not check).

    Parameters
    ----------
    vehicles, lanes, ego, settings, time_s
        As :func:`traffic_local_mdp`.
    alpha : float
        Risk factor, ``>= 0`` (``0``: risk neutral).
    speeds_mps : tuple of float, optional
        Candidate speeds [m/s] (default: the ego's speed only).
    lookahead_s : float
        Moves starting less than this from now [s] set the target lane (0: the first move only).

    Returns
    -------
    TrafficPlan
    """
    t0 = time.perf_counter()
    speeds = (ego.speed_mps,) if speeds_mps is None else tuple(sorted({positive("speeds_mps", s) for s in speeds_mps},
                                                                      reverse=True))
    if not speeds:
        raise ConfigError("speeds_mps", speeds_mps, "one or more candidate speeds in m/s")
    look = real("lookahead_s", lookahead_s)
    lanes = _lanes(tuple(lanes) if isinstance(lanes, list) else lanes)
    if not isinstance(ego, EgoState):
        raise ConfigError("ego", type(ego).__name__, "an EgoState")
    predicted = predicted_vehicles(vehicles, lanes, ego, settings)     # the same at every candidate speed
    rejected = []
    for speed in speeds:
        local = _local_mdp(predicted, lanes, _at_speed(ego, speed), settings, real("time_s", time_s), False)
        shield = shield_of(local.mdp)
        if shield.safe[local.grid.state(*local.start)]:
            break
        rejected.append(speed)               # none safe: the slowest it is (the last one tried)
    chosen = local
    result = solve(chosen.mdp, alpha)
    path = plan_path(chosen.mdp, result, chosen.start, shield=shield)
    row = chosen.start[0]
    for i, move in enumerate(path.moves):
        if i == 0 or (move.col - chosen.start[1]) * chosen.dt_col_s < look:
            row = move.end_row
    return TrafficPlan(speed_mps=chosen.ego.speed_mps, target_lane=chosen.lane_of_row(row), local=chosen,
                       result=result, plan=path, rejected_speeds_mps=tuple(rejected),
                       planner_s=time.perf_counter() - t0)


def _at_speed(ego: EgoState, speed_mps: float) -> EgoState:
    if speed_mps == ego.speed_mps:
        return ego
    return EgoState(ego.x_m, ego.y_m, speed_mps, ego.heading_rad, ego.length_m, ego.width_m)


def intended_footprints(local: LocalTraffic, target_y_m: float, horizon_s: float, dt_s: float) -> Footprints:
    """The ego's intended motion at the instant of ``local``, as the FCU's footprints.

    The ego keeps its speed along ``x`` and moves to ``target_y_m`` (its target lane's
    centre) along the quintic smoothstep, taking ``settings.lane_change_s`` per lane width
    of lateral distance (1 s without it); samples every ``dt_s`` from the instant to
    ``horizon_s`` later [s]. Each footprint is the ego's centre point, as wide as a row
    less a hair (:data:`REFERENCE_POINT_M` each side): between two rows' centres it meets
    both rows' boxes, on a row's centre that row's only (see the module docstring).
    """
    ego = local.ego
    dt = positive("dt_s", dt_s)
    steps = max(1, round(positive("horizon_s", horizon_s) / dt))
    t = np.arange(steps + 1) * dt
    dy = real("target_y_m", target_y_m) - ego.y_m
    lane = min(local.lanes, key=lambda ln: abs(ln.centre_y_m - target_y_m))
    per_lane = 1.0 if local.lane_change_s is None else local.lane_change_s
    duration = per_lane * max(abs(dy) / lane.width_m, 1e-9)
    y = ego.y_m + dy * smoothstep(np.clip(t / duration, 0.0, 1.0))
    return Footprints(t_s=local.time_s + t, x_m=ego.x_m + ego.speed_mps * t, y_m=y, yaw_rad=np.zeros_like(t),
                      length_m=np.full(t.shape, REFERENCE_POINT_M),
                      width_m=np.full(t.shape, local.grid.cell_width_m - 2 * REFERENCE_POINT_M))


def check_intended(local: LocalTraffic, footprints: Footprints,
                   checker: FeasibilityChecker | None = None) -> FeasibilityResult:
    """The FCU's verdict on ``footprints`` (e.g. :func:`intended_footprints`) against the instant's :math:`R_h`.

    ``checker`` (reuse one across checks: it pools its collision objects) defaults to a
    fresh :class:`~rapq_verify.fcu.FeasibilityChecker` whose threshold is the RAU's ``tau_p``.
    """
    if local.risk is None:
        raise ConfigError("local.risk", None, "a LocalTraffic built with high_risk=True")
    if checker is None:
        checker = FeasibilityChecker(local.tau_p)
    return checker.check(footprints, local.risk)
