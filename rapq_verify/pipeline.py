"""Example 1 end to end: preview -> RAU -> planner -> LQR-tracked vehicle -> FCU -> replan.

One run (:func:`run_highway`) executes the hybrid automaton of :mod:`hybrid.automaton` with

* **En** (every ``tau_env``): the true traffic moves (constant speed plus a seeded random
  walk of each vehicle's speed), the RAU predicts it from the current observation
  (:func:`rapq_verify.rau.cv_occupancy`) over the preview and builds :math:`R_h`;
* **planner** (``pl`` every ``n tau_env``, and after every ``rpl``): the local MDP of the
  ego-centred 11 x 39 space-time grid (column ``c`` is reached ``c * 3.5 m / v`` from now),
  solved by the risk-averse planner, its greedy path as waypoints;
* **FCU** (at every env transition and on every new plan): the LQR-tracked closed loop
  from the current state along the plan's reference, sampled every ``fcu_dt_s``, as ego
  footprints, and optionally the reach tube of the tracked vehicle, checked against
  :math:`R_h` with FCL (:class:`rapq_verify.fcu.FeasibilityChecker`);
* the safety mode (:func:`safest_lane_manoeuvre`: hold the lane centre, braking or not,
  whose run meets :math:`R_h` least) for ``tau_safe`` after an infeasible plan, then a
  replan.

Randomness (all from one seed): the traffic's speed walk and a lateral disturbance of the
ego; with ``n_samples`` set, also the planner's imagined samples (Algorithm 1).
:func:`run_many` repeats runs with independent seeds and reports the ego path's mean and
[10 %, 90 %] band, collisions with the actual vehicles (exact footprints) and clearances.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

import hybrid
from hybrid import AutomatonTiming, FeasibilityVerdict, HybridAutomaton, VehicleState, Zonotope
from hybrid._checks import steps_of
from hybrid.errors import HybridConfigError
from hybrid.reference import check_accel_fraction

from ._validate import positive, positive_int, probability, real, std_dev
from .errors import ConfigError
from .fcu import FeasibilityChecker, FeasibilityResult, Footprints, RiskSet
from .highway import HighwayScenario, Vehicle, highway_local_mdp, highway_occupancy_strips, paper_highway
from .manoeuvres import ControllerSource, controller_model
from .mdp import ControllerModel, GridSpec, LocalMDP
from .planner import Method, Plan, QResult, Shield, draw_preview_samples, plan_path, plan_reference, shield_of, solve
from .rau import PredictedVehicle, RiskThresholds, risk_set
from .safety import Action

__all__ = ["HighwaySettings", "PlanRecord", "RauRecord", "FcuRecord", "HighwayRun", "HighwayRuns", "run_highway",
           "run_many", "assess_risk", "assess_rau", "plan_mdp", "start_clear", "plan_waypoints", "check_plan", "safest_lane_manoeuvre", "safety_horizon_s"]


MAX_SUCCESS_RUNS = 100_000
"""Largest ``success_runs``. Time and memory grow linearly with it (measured: 20,000 runs per action
take 1.8 s and about 0.4 GB; 400, the default, 30 ms), so far beyond this is a typo, not a measurement."""


MAX_STRIPS_PER_ROW = 64
"""Largest ``strips_per_row``: strips far narrower than the prediction's lateral uncertainty change nothing."""


@dataclass(frozen=True, slots=True)
class HighwaySettings:
    """Settings of an Example 1 run (defaults: the paper's, docs/scenarios.md).

    Parameters
    ----------
    alpha : float
        Risk factor (0: risk neutral).
    horizon_s : float
        Simulated time (12 s).
    tau_env_s, n_plan, tau_safe_s, dt_s : float, int, float, float
        Environment period, plan period in env periods (:math:`\\tau_{pl} = n\\tau_{env}`),
        safety-mode duration, integration step.
    fcu_dt_s : float
        Sampling of the tracked footprint (:math:`\\tau_{FCU} \\ll \\tau_{env}`).
    fcu_horizon_s : float
        How far ahead the FCU checks the tracked plan: the paper's :math:`n\\tau_{env}` = 7.8 s.
    p_threshold : float
        :math:`\\Delta = +` when an overlap with :math:`R_h` has a larger collision probability.
    check_tube : bool
        Also check the reach tube of the tracked vehicle (initial-state and disturbance
        bounds below) against :math:`R_h`.
    tube_initial_m, tube_disturbance : float, tuple
        Half-width of the initial lateral-position box and the disturbance bound :math:`\\bar w`.
    speed_walk_mps : float
        Standard deviation of each vehicle's speed change per ``tau_env`` (true traffic).
    lateral_noise : float
        Standard deviation of the ego's yaw-rate disturbance [rad/s^2].
    n_samples : int or None
        Algorithm 1's imagined samples per (s, a); ``None``: the exact model.
    method : {"vi", "convex"}
        The planner's solver. ``"convex"`` runs the convex program with fallback: an
        instance it refuses or fails on (range, inaccurate status, certificate above
        tolerance, solver error) is solved by value iteration, and the plan records why
        (``QResult.fallback_reason``).
    slip_execution : bool
        The plan handed to the tracker is one sampled run of the greedy policy in the
        local MDP (each move succeeds with the controller's success probability, else
        slips to a neighbouring row). ``False`` (default): the intended moves; the
        randomness of traversing between waypoints is then the tracked vehicle's own
        response to its disturbance, from which the success probabilities are measured.
    controller : {"measured", "constant"}
        Where the local MDP's success probabilities come from: closed-loop simulations of
        the tracked vehicle under ``lateral_noise`` (:mod:`rapq_verify.manoeuvres`), or
        the scenario's constants. Either way a lane change takes the derived number of
        columns ``k``.
    accel_fraction : float
        Lateral-acceleration limit of a lane change, as a fraction of :math:`\\mu g`.
    success_runs : int
        Closed-loop simulations per action behind the measured success probabilities.
    shield : bool
        Plan under the planner's shield (:func:`rapq_verify.planner.shield_of`): where an
        intended path free of ``hr``/``un`` cells to the end of the preview exists, the
        plan takes the allowed action of least risk-averse cost; elsewhere the
        unrestricted policy (whose plan the FCU then flags). A first move that, flown
        from the car's actual (possibly unsettled) state, meets high risk is shielded
        off too (:func:`start_clear`). ``False``: the paper's unrestricted greedy policy.
    strips_per_row : int
        Lateral resolution of the risk assessment: every row's occupancy is also computed
        in this many strips, the high-risk boxes span only the strips above
        :math:`\\tau_p`, and a swept cell the ego's footprint covers only in part pays the
        risk of the strips it covers (:func:`rapq_verify.highway.highway_local_mdp`).
        1: whole cells, as the paper.
    thresholds : RiskThresholds
    """

    alpha: float = 0.2
    horizon_s: float = 12.0
    tau_env_s: float = 0.2
    n_plan: int = 39
    tau_safe_s: float = 1.0
    dt_s: float = 0.02
    fcu_dt_s: float = 0.05
    fcu_horizon_s: float = 7.8
    p_threshold: float = 0.1
    check_tube: bool = True
    tube_initial_m: float = 0.05
    tube_disturbance: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.02)
    speed_walk_mps: float = 0.15
    lateral_noise: float = 0.05
    n_samples: int | None = None
    method: Method = "vi"
    slip_execution: bool = False
    controller: ControllerSource = "measured"
    accel_fraction: float = 0.5
    success_runs: int = 400
    shield: bool = True
    strips_per_row: int = 4
    thresholds: RiskThresholds = RiskThresholds()

    def __post_init__(self) -> None:
        a = real("alpha", self.alpha)
        if a < 0:
            raise ConfigError("alpha", a, "a risk factor >= 0")
        for name in ("horizon_s", "tau_env_s", "tau_safe_s", "dt_s", "fcu_dt_s", "fcu_horizon_s", "tube_initial_m"):
            object.__setattr__(self, name, positive(name, getattr(self, name)))
        positive_int("n_plan", self.n_plan)
        probability("p_threshold", self.p_threshold)
        for name in ("speed_walk_mps", "lateral_noise"):
            object.__setattr__(self, name, std_dev(name, getattr(self, name)))
        if self.n_samples is not None:
            positive_int("n_samples", self.n_samples)
        w = self.tube_disturbance
        if not isinstance(w, (tuple, list)) or len(w) != 4 or any(real("tube_disturbance", x) < 0 for x in w):
            raise ConfigError("tube_disturbance", w, "four bounds >= 0 on [Y, Psi, alpha_T, Psi_dot]")
        object.__setattr__(self, "tube_disturbance", tuple(float(x) for x in w))
        if self.method not in ("vi", "convex"):
            raise ConfigError("method", self.method, "'vi' or 'convex'")
        if self.controller not in ("measured", "constant"):
            raise ConfigError("controller", self.controller, "'measured' or 'constant'")
        if positive_int("success_runs", self.success_runs) > MAX_SUCCESS_RUNS:
            raise ConfigError("success_runs", self.success_runs,
                              f"at most {MAX_SUCCESS_RUNS} closed-loop runs per action")
        for name in ("check_tube", "slip_execution", "shield"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(name, getattr(self, name), "true or false")
        if positive_int("strips_per_row", self.strips_per_row) > MAX_STRIPS_PER_ROW:
            raise ConfigError("strips_per_row", self.strips_per_row, f"at most {MAX_STRIPS_PER_ROW} strips per row")
        if not isinstance(self.thresholds, RiskThresholds):
            raise ConfigError("thresholds", self.thresholds, "a RiskThresholds")
        try:
            object.__setattr__(self, "accel_fraction", check_accel_fraction(self.accel_fraction))
            self.timing()
            steps_of("horizon_s", self.horizon_s, self.dt_s)          # what the automaton and the FCU's
            steps_of("fcu_horizon_s", self.fcu_horizon_s, self.fcu_dt_s)  # closed loop will require
        except HybridConfigError as err:
            raise ConfigError(err.field, err.value, err.expected) from None

    def timing(self) -> AutomatonTiming:
        return AutomatonTiming(tau_env_s=self.tau_env_s, tau_pl_s=self.n_plan * self.tau_env_s,
                               tau_safe_s=self.tau_safe_s, dt_s=self.dt_s)


@dataclass(frozen=True, slots=True)
class PlanRecord:
    """One plan: when, the planner's result (with certificate), its cells and end.

    ``waypoints_m`` is the planned centre line at every column (the reference the
    vehicle tracks, sampled); ``controller`` the local MDP's controller model (lane-change
    columns, success probabilities and where they come from); ``safety_map`` the safety
    codes (rows, cols) of the cells of the MDP that was solved (its swept entries that cover
    a cell in part pay their strips' state, :attr:`rapq_verify.mdp.LocalMDP.sweep_safety`;
    not kept, to keep a record small); ``shielded`` whether the plan follows a path the
    planner's shield found free of high risk to the end of the preview
    (:attr:`rapq_verify.planner.Plan.shielded`). ``cells[0]`` is where the plan starts: the
    ego's cell, or where a lane change under way ends.
    """

    time_s: float
    result: QResult = field(repr=False)
    cells: tuple[tuple[int, int], ...] = field(repr=False)
    end: str
    solve_s: float
    waypoints_m: np.ndarray = field(repr=False)
    controller: ControllerModel = field(repr=False)
    safety_map: np.ndarray = field(repr=False)
    shielded: bool = False


@dataclass(frozen=True, slots=True)
class RauRecord:
    """One risk assessment of a run (at t = 0 and at every env transition): what the planner and the FCU read.

    ``x_min_m`` is the rear edge of the ego-centred grid (the scenario's grid moved to the
    ego); ``occupancy_now`` (rows, cols) each cell's occupancy probability in the preview's
    first interval; ``occupancy_diagonal`` (rows, cols) that of cell ``(r, c)`` in interval
    ``c``, the space-time diagonal the local MDP reads; ``risk`` the high-risk set
    :math:`R_h` the FCU checks until the next assessment. Output code draws these; it never
    recomputes them.
    """

    time_s: float
    x_min_m: float
    occupancy_now: np.ndarray = field(repr=False)
    occupancy_diagonal: np.ndarray = field(repr=False)
    risk: RiskSet = field(repr=False)

    def __post_init__(self) -> None:
        for name in ("occupancy_now", "occupancy_diagonal"):
            arr = np.array(getattr(self, name), dtype=float, copy=True)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)


@dataclass(frozen=True, slots=True)
class FcuRecord:
    """One feasibility check: when, on which plan, the nominal and the tube verdicts.

    ``tube_footprints`` are the boxes checked for the reach tube (one per sample over the
    FCU horizon, absolute times), ``None`` when the tube is not checked.
    """

    time_s: float
    plan_created_s: float
    nominal: FeasibilityResult
    tube: FeasibilityResult | None
    n_risk_boxes: int
    check_s: float
    tube_footprints: Footprints | None = field(default=None, repr=False)

    @property
    def feasible(self) -> bool:
        return self.nominal.feasible and (self.tube is None or self.tube.feasible)

    @property
    def decisive(self) -> FeasibilityResult:
        """The result that decides the record: the nominal run's if it meets R_h, else the tube's
        (the nominal's when no tube was checked)."""
        return self.nominal if not self.nominal.feasible or self.tube is None else self.tube


@dataclass(frozen=True, slots=True)
class _Env:
    """S_k: the true traffic and the high-risk set of its latest prediction."""

    time_s: float
    x_m: np.ndarray
    y_m: np.ndarray
    speed_mps: np.ndarray
    risk: RiskSet = field(default_factory=RiskSet.empty)


@dataclass(frozen=True, slots=True)
class HighwayRun:
    """The outcome of one Example 1 run.

    Attributes
    ----------
    seed : int
    time_s, x_m, y_m, yaw_rad, speed_mps : ndarray, shape (T,)
        The executed ego trajectory (every integration step).
    traffic_x_m, traffic_y_m : ndarray, shape (T, V)
        The actual vehicles at the same times.
    events : tuple of (time_s, label, cause)
        The automaton's transitions (env, pl, rpl) with their causes.
    plans : tuple of PlanRecord
    fcu : tuple of FcuRecord
    collided : bool
        The ego's footprint met an actual vehicle's (exact geometry).
    first_collision_s : float or None
    min_clearance_m : float
        Smallest separating-axis gap between the ego and any vehicle over the run
        (``inf`` without traffic; negative when the footprints overlapped).
    first_off_road_s : float or None
        First time the ego's body (rotated by its yaw) reaches beyond the road's edges (the
        grid's lateral extent); ``None`` if it never does.
    plan_deviation_m : ndarray, shape (T,)
        :math:`|Y - Y_p(X)|` of the tracked vehicle at every sample against the reference it
        is asked to follow: the plan's, or in safety mode the safety manoeuvre's.
    rau : tuple of RauRecord
        Every risk assessment, in time order (the last of an instant is the one in force).
    vehicle_size_m : ndarray, shape (V, 2)
        Length and width [m] of each vehicle of the traffic.
    scenario : HighwayScenario or None
        The road the run was made on (its grid, traffic and the ego's body).
    timings_s : dict
        Seconds spent in RAU, planning and FCU, and in total.
    """

    seed: int
    settings: HighwaySettings
    time_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    speed_mps: np.ndarray
    traffic_x_m: np.ndarray
    traffic_y_m: np.ndarray
    events: tuple[tuple[float, str, str], ...]
    plans: tuple[PlanRecord, ...]
    fcu: tuple[FcuRecord, ...]
    collided: bool
    first_collision_s: float | None
    min_clearance_m: float
    timings_s: dict
    plan_deviation_m: np.ndarray
    first_off_road_s: float | None = None
    rau: tuple[RauRecord, ...] = ()
    vehicle_size_m: np.ndarray | None = None
    scenario: HighwayScenario | None = field(default=None, repr=False)

    def replan_times_s(self) -> np.ndarray:
        """Times of the rpl transitions."""
        return np.array([t for t, label, _ in self.events if label == "rpl"])

    def first_infeasible(self) -> FcuRecord | None:
        """The first FCU check that set Delta = +."""
        return next((r for r in self.fcu if not r.feasible), None)


def _footprints_of(run: hybrid.TrackingTrajectory, t0: float, every: int, length_m: float, width_m: float) -> Footprints:
    idx = np.arange(0, run.time_s.size, every)
    lateral = run.lateral[idx]
    return Footprints(t_s=t0 + run.time_s[idx], x_m=run.x_m[idx], y_m=lateral[:, 0], yaw_rad=lateral[:, 1],
                      length_m=np.full(idx.size, length_m), width_m=np.full(idx.size, width_m))


def assess_risk(scenario: HighwayScenario, settings: HighwaySettings, time_s: float, ego: VehicleState,
                vehicles: tuple[PredictedVehicle, ...]) -> RiskSet:
    """RAU: the high-risk set :math:`R_h` (absolute times) of the preview seen from ``ego`` at ``time_s``."""
    return assess_rau(scenario, settings, time_s, ego, vehicles).risk


def assess_rau(scenario: HighwayScenario, settings: HighwaySettings, time_s: float, ego: VehicleState,
               vehicles: tuple[PredictedVehicle, ...]) -> RauRecord:
    """RAU: the preview seen from ``ego`` at ``time_s``, its occupancy and :math:`R_h`, as a run records it."""
    grid, p, strips, times, dt_col = highway_occupancy_strips(scenario, ego.x_m, ego.speed_mps, vehicles,
                                                              settings.strips_per_row)
    cols = np.arange(grid.cols)
    return RauRecord(time_s=float(time_s), x_min_m=grid.x_min_m, occupancy_now=p[0],
                     occupancy_diagonal=p[cols, :, cols].T,
                     risk=risk_set(grid, time_s + times, dt_col, p, settings.thresholds, strips))


def plan_mdp(scenario: HighwayScenario, settings: HighwaySettings, ego: VehicleState,
             vehicles: tuple[PredictedVehicle, ...], tracker: hybrid.LateralTracker | None = None,
             ) -> tuple[LocalMDP, tuple[int, int], ControllerModel]:
    """The local manoeuvre MDP the planner solves at ``ego``'s state, the ego's cell, and its controller model.

    Lane changes take the columns derived from the tracked vehicle at the ego's speed,
    with the settings' success probabilities (:func:`rapq_verify.manoeuvres.controller_model`);
    the swept cells are those of the ego's body (the scenario's ``ego_length_m`` x ``ego_width_m``)
    widened on each side by the FCU's initial-state margin ``tube_initial_m``, and the
    cells' probabilities are taken over the intervals in which the body overlaps them, as
    the FCU checks it.
    """
    tracker = hybrid.LateralTracker() if tracker is None else tracker
    ego_length_m, ego_width_m = scenario.ego_length_m, scenario.ego_width_m
    controller = controller_model(scenario.grid, tracker, ego.speed_mps, source=settings.controller,
                                  accel_fraction=settings.accel_fraction, constants=scenario.controller,
                                  yaw_accel_noise=settings.lateral_noise, dt_s=settings.dt_s,
                                  n_runs=settings.success_runs, body_length_m=ego_length_m, body_width_m=ego_width_m,
                                  margin_m=settings.tube_initial_m)
    mdp, cell = highway_local_mdp(scenario, ego.x_m, ego.y_m, ego.speed_mps, vehicles, settings.thresholds,
                                  controller=controller, ego_width_m=ego_width_m + 2 * settings.tube_initial_m,
                                  ego_length_m=ego_length_m, strips=settings.strips_per_row)
    return mdp, cell, controller


def start_clear(checker: FeasibilityChecker, tracker: hybrid.LateralTracker, settings: HighwaySettings,
                time_s: float, ego: VehicleState, reference: hybrid.LateralReference, risk: RiskSet,
                until_x_m: float, max_stretch_m: float, ego_length_m: float = hybrid.EGO_LENGTH_M,
                ego_width_m: float = hybrid.EGO_WIDTH_M) -> bool:
    """Whether the FCU passes the start of a plan, flown from the vehicle's *actual* state.

    The local MDP's swept cells assume that a move starts settled on its row's centre.
    After a safety manoeuvre, or from Table II's initial yaw rate, the car may still swing,
    and the plan's reference blends its offset into the first move. The start is the
    reference up to ``until_x_m`` (where the plan's first action ends) or, if later, the
    end of the move under way there, and on until the tracked car has settled on it (its
    body within ``tube_initial_m`` of the reference), at most ``max_stretch_m`` of travel;
    :func:`check_plan` over that stretch (nominal footprint and reach tube) decides. A car
    that stays within ``tube_initial_m`` of the reference over the whole stretch is inside
    the footprint the MDP charged (body plus that margin on the reference): clear, without
    the FCU.
    """
    dt = settings.fcu_dt_s
    steps = max(1, int(np.ceil(max_stretch_m / ego.speed_mps / dt)))
    run = hybrid.simulate_tracking(tracker, reference, ego, steps * dt, dt)
    ends = reference.start_x_m + reference.length_m
    end_x = float(np.max(ends[reference.start_x_m < until_x_m], initial=until_x_m))
    unsettled = hybrid.body_offset_m(run.lateral, run.reference_y_m, ego_length_m) > settings.tube_initial_m
    if not unsettled.any():
        return True
    last = int(np.max(np.nonzero((run.x_m < end_x) | unsettled)[0], initial=0))
    nominal, tube, _fp = check_plan(checker, tracker, settings, time_s, ego, reference, risk, ego_length_m,
                                    ego_width_m, run=run.head(max(last, 1)))
    return nominal.feasible and (tube is None or tube.feasible)


def _settled(tracker: hybrid.LateralTracker, settings: HighwaySettings, ego: VehicleState, centre_m: float,
             stretch_m: float, ego_length_m: float) -> bool:
    """Whether the car, holding ``centre_m``, keeps its body within ``tube_initial_m`` of it over ``stretch_m``.

    The linear loop (eq. 46) is used: a car that close to its row's centre is far from any limit.
    """
    dt = settings.fcu_dt_s
    run = hybrid.simulate_tracking(tracker, hybrid.LateralReference.constant(centre_m), ego,
                                   max(1, int(np.ceil(stretch_m / ego.speed_mps / dt))) * dt, dt, saturate=False)
    return bool(np.all(hybrid.body_offset_m(run.lateral, centre_m, ego_length_m) <= settings.tube_initial_m)) \
        and not run.saturated.any()


def plan_waypoints(scenario: HighwayScenario, settings: HighwaySettings, ego: VehicleState,
                   vehicles: tuple[PredictedVehicle, ...], rng: np.random.Generator,
                   tracker: hybrid.LateralTracker | None = None, active: hybrid.LateralReference | None = None,
                   risk: RiskSet | None = None, checker: FeasibilityChecker | None = None, time_s: float = 0.0,
                   ) -> tuple[np.ndarray, hybrid.LateralReference, QResult, Plan, ControllerModel, LocalMDP]:
    """Planner: the local manoeuvre MDP, its risk-averse solution, the plan and the reference it is.

    Returns the plan's waypoints (its centre line at every column from the ego on), the
    reference the vehicle is to track (the same curve,
    :func:`~rapq_verify.planner.plan_reference`), the planner's result, the plan, the
    controller model of the MDP and the MDP itself (:func:`plan_mdp`).

    ``active`` is the reference the vehicle is tracking now. A lateral move of it that is
    under way is finished, not dropped: the new plan starts from the column and row where
    that move ends (the MDP's state has no notion of half a lane change, and restarting
    one from where the car happens to be would ask for a move the car cannot make).

    With the shield on, a plan whose start the FCU (``checker`` against ``risk``, the
    :math:`R_h` at ``time_s``; default: the RAU's of this preview at time 0 and a fresh
    checker) rejects when flown from the car's actual state (:func:`start_clear`) has its
    first move shielded off and is planned again. A car settled on its row's centre (no
    move under way, its body within ``tube_initial_m`` of the centre line while holding it)
    starts where the MDP's moves start, and its plan is not checked again here.
    """
    tracker = hybrid.LateralTracker() if tracker is None else tracker
    ego_length_m, ego_width_m = scenario.ego_length_m, scenario.ego_width_m
    mdp, cell, controller = plan_mdp(scenario, settings, ego, vehicles, tracker)
    grid = mdp.grid
    assert grid is not None, "plan_mdp builds the MDP on its grid"
    committed = None if active is None else _move_under_way(active, ego.x_m)
    cell, start_y = _start_after(grid, ego, cell, active, committed)
    model = mdp if settings.n_samples is None else draw_preview_samples(mdp, settings.n_samples, rng)
    result = solve(model, settings.alpha, method=settings.method, fallback=True)
    shield = shield_of(mdp) if settings.shield else None
    stretch = (cell[1] + 2 * controller.turn_columns) * grid.cell_length_m
    # a car settled on its row starts where the MDP's moves start: its swept cells hold
    settled = committed is None and shield is not None and _settled(tracker, settings, ego,
                                                                    grid.centre_m(cell[0], 0)[1], stretch, ego_length_m)
    first = None
    while True:
        path = plan_path(mdp, result, cell, rng=rng if settings.slip_execution else None, shield=shield)
        reference = _with_move_under_way(plan_reference(grid, cell[0], path.moves, start_y, controller.turn_columns),
                                         active, committed)
        if first is None:
            first = path, reference
        if not (path.shielded and path.actions):
            if first[0].shielded:       # every first move was shielded off: the first shielded plan it is
                path, reference = first
            break
        if settled:
            break
        risk = assess_risk(scenario, settings, time_s, ego, vehicles) if risk is None else risk
        checker = FeasibilityChecker(settings.p_threshold) if checker is None else checker
        first_end = grid.centre_m(cell[0], cell[1] + path.moves[0].columns)[0]       # the grid is ego-centred
        if start_clear(checker, tracker, settings, time_s, ego, reference, risk, first_end, stretch, ego_length_m,
                       ego_width_m):
            break
        # the first move, flown from where the car actually is, meets high risk: shield it off and plan again
        shield = _without_move(shield, grid.state(*cell), path.actions[0])
    return _centre_line(grid, ego.x_m, path, reference), reference, result, path, controller, mdp


def _without_move(shield: Shield | None, start: int, action: Action) -> Shield:
    """``shield`` with ``action`` no longer allowed at the state ``start``."""
    assert shield is not None, "only a shielded plan is planned again"
    keep = shield.allowed[start].copy()
    keep[list(Action).index(action)] = False
    return shield.restricted(start, keep)


def _centre_line(grid: GridSpec, ego_x_m: float, path: Plan, reference: hybrid.LateralReference) -> np.ndarray:
    """The plan's waypoints: its reference's centre line at every column from the ego to the plan's end, (N, 2) [m]."""
    x_cols = ego_x_m + grid.cell_length_m * np.arange(round((path.waypoints_m[-1, 0] - ego_x_m)
                                                            / grid.cell_length_m) + 1)
    return np.column_stack([x_cols, reference.y_m(x_cols)])


def _start_after(grid: GridSpec, ego: VehicleState, cell: tuple[int, int], active: hybrid.LateralReference | None,
                 committed: tuple[float, float, float] | None) -> tuple[tuple[int, int], float]:
    """The plan's start cell and lateral position [m]: the ego's, or, with a move of ``active`` under
    way (``committed``, from :func:`_move_under_way`), the column and row where that move ends."""
    if active is None or committed is None:
        return cell, ego.y_m
    x_end = committed[0] + committed[1]
    col = min(grid.cols - 1, int(np.ceil((x_end - ego.x_m) / grid.cell_length_m - 1e-9)))
    start_y = float(active.y_m(x_end))
    row = min(max(int(np.floor((start_y - grid.y_min_m) / grid.cell_width_m)), 0), grid.rows - 1)
    return (row, col), start_y


def _with_move_under_way(reference: hybrid.LateralReference, active: hybrid.LateralReference | None,
                         committed: tuple[float, float, float] | None) -> hybrid.LateralReference:
    """``reference`` preceded by the move of ``active`` under way (``committed``, from :func:`_move_under_way`)."""
    if active is None or committed is None:
        return reference
    x0, length, delta = committed
    return hybrid.LateralReference(
        float(active.y_m(x0)), np.concatenate([[x0], reference.start_x_m]),
        np.concatenate([[length], reference.length_m]), np.concatenate([[delta], reference.delta_y_m]),
        np.zeros(reference.start_x_m.size + 1))


def _move_under_way(reference: hybrid.LateralReference, x_m: float) -> tuple[float, float, float] | None:
    """``(start_x_m, length_m, delta_y_m)`` of the move of ``reference`` that ``x_m`` is inside, if any."""
    inside = (reference.start_x_m < x_m) & (x_m < reference.start_x_m + reference.length_m)
    if not inside.any():
        return None
    i = int(np.argmax(inside))
    return float(reference.start_x_m[i]), float(reference.length_m[i]), float(reference.delta_y_m[i])


def check_plan(checker: FeasibilityChecker, tracker: hybrid.LateralTracker, settings: HighwaySettings,
               time_s: float, ego: VehicleState, reference: hybrid.LateralReference, risk: RiskSet,
               ego_length_m: float = hybrid.EGO_LENGTH_M, ego_width_m: float = hybrid.EGO_WIDTH_M,
               run: hybrid.TrackingTrajectory | None = None,
               ) -> tuple[FeasibilityResult, FeasibilityResult | None, Footprints | None]:
    """FCU: the tracked footprint and (optionally) the reach tube over ``fcu_horizon_s`` against ``risk``.

    ``run``: the tracked run of ``reference`` from ``ego`` at ``fcu_dt_s``, if already
    simulated; its length is then the stretch checked.

    Returns the nominal verdict, the tube's verdict and the tube's footprint boxes (both
    ``None`` without ``check_tube``).

    The tube's footprint per sample is the axis-aligned hull of the ego body over the
    tube's interval hull of lateral position and yaw, lengthened by the distance covered
    in one sample (the tube is exact at the samples only).
    """
    if run is None:
        run = hybrid.simulate_tracking(tracker, reference, ego, settings.fcu_horizon_s, settings.fcu_dt_s)
    nominal = checker.check(_footprints_of(run, time_s, 1, ego_length_m, ego_width_m), risk)
    if not settings.check_tube:
        return nominal, None, None
    n = run.time_s.size - 1
    start = Zonotope.box(ego.lateral, np.array([settings.tube_initial_m, 0.0, 0.0, 0.0]))
    tube = hybrid.reach_tube(tracker, reference, start, ego.x_m, ego.speed_mps, settings.fcu_dt_s, n,
                             np.array(settings.tube_disturbance),
                             nominal=None if run.saturated.any() else run)    # no limit reached: the linear run
    lo, hi = tube.interval_hull()
    sin_yaw = np.sin(np.minimum(np.maximum(np.abs(lo[:, 1]), np.abs(hi[:, 1])), np.pi / 2))
    width = (hi[:, 0] - lo[:, 0]) + ego_length_m * sin_yaw + ego_width_m
    length = ego_length_m + ego_width_m * sin_yaw + tube.speed_mps * settings.fcu_dt_s
    fp = Footprints(t_s=time_s + tube.time_s, x_m=tube.x_m, y_m=(lo[:, 0] + hi[:, 0]) / 2,
                    yaw_rad=np.zeros_like(sin_yaw), length_m=length, width_m=width)
    return nominal, checker.check(fp, risk), fp


def safety_horizon_s(settings: HighwaySettings, speed_mps: float, decel_mps2: float) -> float:
    """How far ahead the safety mode compares its candidates: :math:`\\tau_{safe}` plus the time to
    brake to a stop from ``speed_mps`` at ``decel_mps2``, at most ``fcu_horizon_s``, in whole FCU samples.

    After :math:`\\tau_{safe}` the planner takes over with fresh information; a candidate
    is safe when, flown for :math:`\\tau_{safe}`, it still leaves the car the room to stop.
    Judging it over the whole look-ahead instead (as if no replan followed) makes braking
    to a crawl win against any far-away threat.
    """
    horizon = min(settings.fcu_horizon_s, settings.tau_safe_s + speed_mps / decel_mps2)
    return max(1, round(horizon / settings.fcu_dt_s - 1e-9)) * settings.fcu_dt_s


def safest_lane_manoeuvre(checker: FeasibilityChecker, tracker: hybrid.LateralTracker, settings: HighwaySettings,
                          time_s: float, ego: VehicleState, risk: RiskSet, lane_centres_m: tuple[float, ...],
                          ego_length_m: float = hybrid.EGO_LENGTH_M, ego_width_m: float = hybrid.EGO_WIDTH_M,
                          current: hybrid.LateralReference | None = None) -> hybrid.SafetyManoeuvre:
    """Safety mode: the least risky of going on with the plan, or holding a lane centre, braking or not.

    The candidates are the ``current`` plan's reference at constant speed (when given),
    and, towards each lane centre, :class:`hybrid.HoldLaneAndBrake` and the same lateral
    move at constant speed. Each one's tracked trajectory over :func:`safety_horizon_s`
    (simulated at the FCU's sampling step) is checked with the FCU; the smallest violation
    probability wins, then fewer overlaps, then going on with the plan, then holding the
    speed, then the nearest lane. The car brakes only when braking is what the FCU sees as
    safer: braking to the speed floor when holding speed is as safe leaves it crawling
    (below a few m/s it can hardly move sideways, and every later plan starts from the
    crawl). The nearest-lane default of :mod:`hybrid.safety` can steer into, or brake to
    a crawl in front of, oncoming traffic; this one picks what the FCU sees as least risky.
    Candidates are checked in order of preference, and the first one that meets no part
    of :math:`R_h` at all is taken without checking the rest (none of them could beat it).
    """
    candidates: list[tuple[int, float, hybrid.SafetyManoeuvre]] = []
    if current is not None:
        candidates.append((0, 0.0, hybrid.SafetyManoeuvre(current, 0.0, None,
                                                          "go on with the current plan at constant speed")))
    for centre in lane_centres_m:
        braking = hybrid.HoldLaneAndBrake(lane_centres_m=(centre,), params=tracker.params)(None, ego)
        coasting = hybrid.SafetyManoeuvre(braking.reference, 0.0, None,
                                          f"hold lane centre y = {centre:g} m at constant speed")
        candidates += [(1, abs(centre - ego.y_m), coasting), (2, abs(centre - ego.y_m), braking)]
    horizon = safety_horizon_s(settings, ego.speed_mps, hybrid.HoldLaneAndBrake(params=tracker.params).decel_mps2)
    best = None
    for rank, distance, manoeuvre in sorted(candidates, key=lambda c: c[:2]):
        run = hybrid.simulate_tracking(tracker, manoeuvre.reference, ego, horizon, settings.fcu_dt_s,
                                       decel_mps2=manoeuvre.decel_mps2, floor_mps=manoeuvre.floor_mps)
        verdict = checker.check(_footprints_of(run, time_s, 1, ego_length_m, ego_width_m), risk)
        key = (verdict.p_violation, verdict.n_overlaps, rank, distance)
        if best is None or key < best[0]:
            best = (key, manoeuvre)
        if key[:2] == (0.0, 0):          # no later candidate (higher rank or farther) can beat it
            break
    assert best is not None, "a safety manoeuvre needs a current plan or a lane centre"
    (p, n, _, _), manoeuvre = best
    return hybrid.SafetyManoeuvre(manoeuvre.reference, manoeuvre.decel_mps2, manoeuvre.floor_mps,
                                  f"{manoeuvre.description} (least risky of {len(candidates)} manoeuvres over "
                                  f"{horizon:g} s: largest R_h probability {p:.3f}, {n} overlaps)")


def run_highway(scenario: HighwayScenario | None = None, settings: HighwaySettings = HighwaySettings(),
                seed: int = 0) -> HighwayRun:
    """One seeded Example 1 run of the hybrid automaton; see the module docstring.

    The ego's body is the scenario's (``ego_length_m`` x ``ego_width_m``).
    """
    scenario = paper_highway() if scenario is None else scenario
    ego_length_m, ego_width_m = scenario.ego_length_m, scenario.ego_width_m
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ConfigError("seed", seed, "an integer seed")
    loop = _Loop(scenario, settings, np.random.default_rng(int(seed)), ego_length_m, ego_width_m)
    veh = scenario.vehicles
    env0 = _Env(0.0, np.array([v.x_m for v in veh]), np.array([v.y_m for v in veh]),
                np.array([v.speed_mps for v in veh]))
    ego0 = scenario.initial_state()
    t_start = time.perf_counter()
    automaton = HybridAutomaton(planner=loop.planner, feasibility=loop.feasibility, timing=loop.timing,
                                environment_update=loop.environment_update, agent_update=loop.assess,
                                tracker=loop.tracker, safety_mode=loop.safety_mode,
                                flow_disturbance=loop.flow_disturbance if settings.lateral_noise > 0 else None)
    env0 = loop.assess(env0, ego0)
    fragment = automaton.simulate(env0, ego0, settings.horizon_s)
    return _run_record(loop, int(seed), env0, fragment, time.perf_counter() - t_start)


class _Loop:
    """The callables one Example 1 run plugs into the hybrid automaton (RAU, planner, FCU, safety
    mode, environment and disturbance), sharing the run's generator, and what they record."""

    def __init__(self, scenario: HighwayScenario, settings: HighwaySettings, rng: np.random.Generator,
                 ego_length_m: float, ego_width_m: float) -> None:
        self.scenario, self.settings, self.rng = scenario, settings, rng
        self.ego_length_m, self.ego_width_m = ego_length_m, ego_width_m
        self.timing = settings.timing()
        self.tracker = hybrid.LateralTracker()
        self.checker = FeasibilityChecker(settings.p_threshold)
        self.plans: list[PlanRecord] = []
        self.checks: list[FcuRecord] = []
        self.assessments: list[RauRecord] = []
        self.clock = {"rau": 0.0, "plan": 0.0, "fcu": 0.0}
        # the reference the vehicle tracks: the plan the FCU last checked, or the safety manoeuvre
        self.tracked: hybrid.LateralReference | None = None
        self.lane_centres = tuple(scenario.grid.centre_m(r, 0)[1] for r in scenario.goal_rows)

    def _traffic(self, env: _Env) -> tuple[PredictedVehicle, ...]:
        return self.scenario.predicted(env.x_m, env.y_m, env.speed_mps)

    def assess(self, env: _Env, ego: VehicleState) -> _Env:
        """The RAU on the traffic of ``env`` (also the automaton's agent update)."""
        t0 = time.perf_counter()
        record = assess_rau(self.scenario, self.settings, env.time_s, ego, self._traffic(env))
        self.clock["rau"] += time.perf_counter() - t0
        self.assessments.append(record)
        return replace(env, risk=record.risk)

    def environment_update(self, env: _Env, time_s: float) -> _Env:
        """The true traffic at ``time_s``: a speed random walk per env period, positions integrated."""
        steps = round((time_s - env.time_s) / self.settings.tau_env_s)
        if steps > 0:
            dt = time_s - env.time_s
            sd = self.settings.speed_walk_mps
            walk = self.rng.normal(0.0, sd, size=env.speed_mps.shape) if sd else 0.0
            speed = np.where(env.speed_mps != 0.0, env.speed_mps + walk, 0.0)
            env = _Env(time_s, env.x_m + 0.5 * (env.speed_mps + speed) * dt, env.y_m, speed)
        return env

    def planner(self, env: _Env, ego: VehicleState) -> tuple[np.ndarray, hybrid.LateralReference]:
        """:func:`plan_waypoints` on the traffic of ``env``; the plan is the reference the car tracks."""
        t0 = time.perf_counter()
        points, reference, result, path, controller, mdp = plan_waypoints(
            self.scenario, self.settings, ego, self._traffic(env), self.rng, self.tracker,
            active=self.tracked, risk=env.risk, checker=self.checker, time_s=env.time_s)
        solve_s = time.perf_counter() - t0
        self.clock["plan"] += solve_s
        self.plans.append(PlanRecord(env.time_s, result, path.cells, path.end, solve_s, points, controller,
                                     mdp.safety_map(), path.shielded))
        return points, reference

    def feasibility(self, env: _Env, ego: VehicleState, plan: hybrid.Plan) -> FeasibilityVerdict:
        """The FCU: :func:`check_plan` of ``plan`` against the high-risk set of ``env``."""
        self.tracked = plan.reference
        settings = self.settings
        t0 = time.perf_counter()
        nominal, tube_result, tube_fp = check_plan(self.checker, self.tracker, settings, env.time_s, ego,
                                                   plan.reference, env.risk, self.ego_length_m, self.ego_width_m)
        record = FcuRecord(env.time_s, plan.created_s, nominal, tube_result, len(env.risk), time.perf_counter() - t0,
                           tube_fp)
        self.clock["fcu"] += record.check_s
        self.checks.append(record)
        if record.feasible:
            return FeasibilityVerdict(True, f"no overlap above p = {settings.p_threshold:g} "
                                            f"({nominal.n_overlaps} low-probability overlaps)")
        bad = record.decisive
        assert bad.witness is not None, "an infeasible check has a witness"
        w = bad.witness
        which = "tracked footprint" if bad is nominal else "reach tube"
        return FeasibilityVerdict(False, f"{which} meets R_h at t = {w.time_s:.2f} s in cell {w.cell} "
                                         f"with p = {w.p_collision:.3f} > {settings.p_threshold:g}")

    def safety_mode(self, env: _Env, ego: VehicleState) -> hybrid.SafetyManoeuvre:
        """The least risky lane manoeuvre (:func:`safest_lane_manoeuvre`), then tracked."""
        manoeuvre = safest_lane_manoeuvre(self.checker, self.tracker, self.settings, env.time_s, ego, env.risk,
                                          self.lane_centres, self.ego_length_m, self.ego_width_m,
                                          current=self.tracked)
        self.tracked = manoeuvre.reference
        return manoeuvre

    def flow_disturbance(self, _time_s: float, steps: int) -> np.ndarray:
        """White noise on the yaw acceleration over ``steps`` flow steps, shape (steps, 4)."""
        w = np.zeros((steps, 4))
        w[:, 3] = self.rng.normal(0.0, self.settings.lateral_noise, steps)
        return w


def _run_record(loop: _Loop, seed: int, env0: _Env, fragment: hybrid.ExecutionFragment,
                total_s: float) -> HighwayRun:
    """The :class:`HighwayRun` of an executed fragment: samples, the true traffic at every sample
    (the recorded env states integrated piecewise), contacts, departures and the loop's records."""
    scenario, length_m, width_m = loop.scenario, loop.ego_length_m, loop.ego_width_m
    samples = fragment.samples()
    env_times = np.array([0.0] + [e.time_s for e in fragment.events if e.label.value == "env"])
    env_states = [env0] + [e.post.env for e in fragment.events if e.label.value == "env"]
    idx = np.clip(np.searchsorted(env_times, samples.time_s, side="right") - 1, 0, len(env_states) - 1)
    tx = np.array([env_states[i].x_m + env_states[i].speed_mps * (t - env_states[i].time_s)
                   for i, t in zip(idx, samples.time_s, strict=True)])
    ty = np.array([env_states[i].y_m for i in idx])
    collided, first, clearance = footprint_contacts(samples.time_s, samples.x_m, samples.lateral[:, 0],
                                                    samples.lateral[:, 1], tx, ty, scenario.vehicles,
                                                    length_m, width_m)
    yaw = samples.lateral[:, 1]
    reach = width_m / 2 * np.abs(np.cos(yaw)) + length_m / 2 * np.abs(np.sin(yaw))
    grid = scenario.grid
    off = (samples.lateral[:, 0] - reach < grid.y_min_m) \
        | (samples.lateral[:, 0] + reach > grid.y_min_m + grid.rows * grid.cell_width_m)
    return HighwayRun(seed=seed, settings=loop.settings, time_s=samples.time_s, x_m=samples.x_m,
                      y_m=samples.lateral[:, 0], yaw_rad=samples.lateral[:, 1], speed_mps=samples.speed_mps,
                      traffic_x_m=tx, traffic_y_m=ty, events=tuple((e.time_s, e.label.value, e.cause)
                                                                   for e in fragment.events),
                      plans=tuple(loop.plans), fcu=tuple(loop.checks),
                      collided=collided, first_collision_s=first, min_clearance_m=clearance,
                      timings_s=dict(loop.clock, total=total_s),
                      plan_deviation_m=np.abs(samples.lateral[:, 0] - samples.reference_y_m),   # against what it follows
                      first_off_road_s=float(samples.time_s[np.argmax(off)]) if off.any() else None,
                      rau=tuple(loop.assessments),
                      vehicle_size_m=np.array([[v.length_m, v.width_m] for v in scenario.vehicles],
                                              dtype=float).reshape(-1, 2),
                      scenario=scenario)


def footprint_contacts(time_s: np.ndarray, x_m: np.ndarray, y_m: np.ndarray, yaw_rad: np.ndarray, tx: np.ndarray,
                       ty: np.ndarray, vehicles: tuple[Vehicle, ...], length_m: float,
                       width_m: float) -> tuple[bool, float | None, float]:
    """Exact contacts of the ego's footprint with the vehicles' and the smallest separating-axis gap.

    Parameters
    ----------
    time_s, x_m, y_m, yaw_rad : ndarray, shape (T,)
        The ego's samples: time [s], position [m], heading [rad].
    tx, ty : ndarray, shape (T, V)
        The vehicles' centres [m] at the same times (axis-aligned bodies).
    vehicles : tuple of Vehicle
        Their bodies (``length_m`` x ``width_m``).
    length_m, width_m : float
        The ego's body [m].

    Returns
    -------
    tuple
        Whether any footprint met, the first time [s] one did (None), and the smallest gap [m]
        (negative: overlapping; ``inf`` without vehicles).
    """
    lengths = np.array([v.length_m for v in vehicles])
    widths = np.array([v.width_m for v in vehicles])
    yaw = np.asarray(yaw_rad, dtype=float)
    dx = tx - x_m[:, None]
    dy = ty - y_m[:, None]
    c, s = np.abs(np.cos(yaw))[:, None], np.abs(np.sin(yaw))[:, None]
    cs, sn = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    hl, hw = length_m / 2, width_m / 2
    bx, by = lengths[None, :] / 2, widths[None, :] / 2
    gaps = np.stack([
        np.abs(dx) - (bx + hl * c + hw * s),
        np.abs(dy) - (by + hl * s + hw * c),
        np.abs(dx * cs + dy * sn) - (hl + bx * c + by * s),
        np.abs(-dx * sn + dy * cs) - (hw + bx * s + by * c),
    ])
    gap = gaps.max(axis=0)                          # (T, V): > 0 separated, <= 0 overlapping
    hit = gap <= 0
    first = float(time_s[np.argmax(hit.any(axis=1))]) if hit.any() else None
    return bool(hit.any()), first, float(gap.min(initial=np.inf))


@dataclass(frozen=True, slots=True)
class HighwayRuns:
    """N independent runs and their statistics.

    Attributes
    ----------
    runs : tuple of HighwayRun
    time_s : ndarray, shape (T,)
    y_mean_m, y_q10_m, y_q90_m : ndarray, shape (T,)
        Mean and [10 %, 90 %] quantile band of the ego's lateral position across runs.
    lateral_spread_m : float
        Width of the band averaged over time.
    """

    runs: tuple[HighwayRun, ...]
    time_s: np.ndarray
    y_mean_m: np.ndarray
    y_q10_m: np.ndarray
    y_q90_m: np.ndarray
    lateral_spread_m: float

    @property
    def collisions(self) -> int:
        return sum(r.collided for r in self.runs)


def run_many(n_runs: int = 10, seed: int = 0, settings: HighwaySettings = HighwaySettings(),
             scenario: HighwayScenario | None = None, progress: Callable[[], None] | None = None) -> HighwayRuns:
    """``n_runs`` independent runs with seeds ``seed, seed + 1, ...`` and their band statistics.

    ``progress()``, when given, is called after each run (e.g. to advance a progress bar).
    """
    n = positive_int("n_runs", n_runs)
    done: list[HighwayRun] = []
    for i in range(n):
        done.append(run_highway(scenario, settings, seed + i))
        if progress is not None:
            progress()
    runs = tuple(done)
    y = np.vstack([r.y_m for r in runs])
    q10, q90 = np.quantile(y, [0.1, 0.9], axis=0)
    return HighwayRuns(runs=runs, time_s=runs[0].time_s, y_mean_m=y.mean(axis=0), y_q10_m=q10, y_q90_m=q90,
                       lateral_spread_m=float(np.mean(q90 - q10)))
