"""The paper's Example 2: overtaking a bicycle before a T-intersection (docs/scenarios.md).

The ego drives north along its lane; a bicycle rides ahead of it at the right edge of the
lane; a car comes from a side road at ``y = 150 m`` and either turns right into the
overtaking (oncoming) lane or left across it into the ego's lane (two weighted path
hypotheses). The road users come from :func:`reach.t_intersection` and are predicted by
:mod:`reach`'s Markov chains (Althoff et al. 2009). Three ego policies are run on the
same prediction and compared Althoff style (collision probability per interval):

``planner``
    The risk-averse preview planner in the hybrid automaton: at every environment update
    (every ``tau_env_s``) the RAU categorises the predicted conflict probability of the
    next ``preview_s`` seconds on a two-lane grid, a local MDP is built and solved
    (:func:`rapq_verify.planner.solve`), the first move of the greedy plan chooses the
    lane, and the FCU checks the LQR-tracked trajectory of that plan against the
    high-risk set with FCL (replanning, or the safety mode, when it meets it).
``always_overtake``
    Althoff's fixed manoeuvre: a lane change left over ``s = 20..60 m`` and back over
    ``s = 85..125 m`` (:func:`reach.ego_overtaking_path`), full throttle.
``never_overtake``
    Stays in its lane and follows the bicycle at a safe gap.

Coordinates
-----------
``s`` [m] is the progress along the ego lane's centre line (``x = 1.75 m``, heading north,
so ``s = y``); ``d`` [m] is the lateral offset, left positive: the ego lane's centre is
``d = 0``, the overtaking lane's ``d = 3.5``. The :class:`reach.PathGrid` along the lane's
centre line (``ds = grid_ds_m``, ``dd = grid_dd_m``, rows centred on both lane centres)
serves both the RAU and the evaluation: for every cell it holds the probability that a
participant meets the ego's body with its centre in the cell (the participant's
occupancy of :meth:`reach.PathGrid.body_regions`), per prediction interval.

Ego model
---------
Longitudinal: the paper's model (:class:`reach.Example2EgoModel`)
:math:`\\dot s = v`, :math:`\\dot v = 5 (1 - (v/20)^2) u` (``u > 0``), ``5 u`` (``u <= 0``),
with the friction circle :math:`\\sqrt{a_N^2 + a_T^2} \\le 5` where :math:`a_N` is the
lateral acceleration of the lane change; input ``u`` piecewise constant over
``control_dt_s``, integrated by Heun's method. The input is full throttle unless the ego
keeps to the ego lane behind the bicycle, where a safe-speed following law (Gipps 1981,
two-second headway by default) behind a conservative bicycle position (the
``p_lead_quantile`` lower quantile of its predicted position) caps it; the input is the
largest of ``n_inputs`` levels in ``[-1, 1]`` whose acceleration does not exceed the
wanted one. An ego that is heading for the overtaking lane does not follow.

Lateral (planner): the speed profile is planned with a lane change that blends one lane
width over ``lane_change_s`` seconds (a cosine in time, whose peak lateral acceleration
:math:`\\pi^2 w / (2 T^2)` enters the friction circle); the vehicle is then asked to follow
the same move as a smoothstep in ``s`` over the distance the profile covers meanwhile, and
the LQR tracks it on the single-track model (the tracked ego lags and overshoots the lane's
centre line by centimetres). An ego is back in its lane when its body is inside it
(:func:`back_in_lane`). The baselines are geometric, not tracked: always-overtake follows
Althoff's path (its curvature gives :math:`a_N = v^2 / \\rho(s)`), never-overtake its lane's
centre line.

Ego speed: the paper's ``v(0) = 5 m/s`` is the default (it belongs to the ego model the
paper gives for this example, with its 10 s horizon); Althoff's scenario drives the ego
at about 16 m/s with a different, constant-speed ego — ``ego_speed_mps = 16`` runs that
variant.

Local MDP (planner)
-------------------
Two rows (row 0 the ego lane, row 1 the overtaking lane; the road edges act as walls,
:class:`rapq_verify.mdp.ControllerModel`) and ``plan_columns`` columns; column ``c`` is
the time interval ``[t + c dt_c, t + (c + 1) dt_c]``, ``dt_c = preview_s / plan_columns``,
and in each lane the place the ego would reach during it there: in the overtaking lane
driving freely (full throttle), in the ego lane under its closed loop (the following law
behind the bicycle), so a lane blocked by the bicycle shows as ground lost. The
probability of cell ``(row, c)`` is the largest combined conflict probability
(:func:`rapq_verify.rau.combine` over the participants) of the fine cells at the lane's
centre over that stretch and the prediction intervals meeting that time interval;
:func:`rapq_verify.rau.categorise` gives its safety state. The goal (``tg``) is the last
column of the lane that gets furthest along the road (the ego lane on a tie within one
cell), unless it is high risk or unsafe (then the other lane's); column 0 holds the ego
(``cp``). A lane change is the manoeuvre of the manoeuvre MDP
(:func:`rapq_verify.mdp.grid_transitions`): it spans
``lane_change_columns = ceil(lane_change_s / dt_c)`` columns (5 by default), pays every
hazard cell it sweeps and the centre cell of each column, and its successor is
discounted by :math:`\\gamma^k`; so no plan defers a change for free. The greedy plan's
first move gives the wanted lane.

**One loop with Example 1: the hybrid automaton.** The planner runs inside
:class:`hybrid.HybridAutomaton` with Example 1's transitions: every ``tau_env_s`` the env
transition updates the RAU and the FCU checks the current plan; an infeasible plan fires
rpl, and the safety mode (:class:`hybrid.HoldLaneAndBrake`: the nearest lane's centre,
braking at ``follow_decel_mps2`` to the lateral model's lowest speed) flies for
``tau_env_s``; otherwise pl (every ``tau_env_s``) makes the next plan. A lane change, once
begun, is committed: the updates during it keep its plan.

A plan is the trajectory the ego is asked to follow: its speed profile
(:class:`hybrid.LongitudinalProfile`, the planned closed loop of the ego model above at its
input period) and its lane change(s) as a lateral reference in ``s`` (a quintic smoothstep
over the distance the profile covers in ``lane_change_s``). The vehicle flies the profile
while the LQR (:class:`hybrid.LateralTracker`, the single-track model of Table II) tracks
the reference on the saturated plant. Keeping a lane or returning to the ego lane is
planned over the preview. A change out of the ego lane commits the ego to an overtaking,
so its plan is the whole of it: out, then the overtaking lane at full throttle until the
ego's rear is past the bicycle's conservative front (its ``1 - p_lead_quantile``
quantile), then back, to the end of the prediction at most.

The FCU is Example 1's (:class:`rapq_verify.fcu.FeasibilityChecker`, FCL collision queries
in space-time): the LQR-tracked ego and its reach tube, simulated every ``check_dt_s``
along the plan, against the high-risk set R_h. A plan decided at this update is checked to
its end (so a change out, the whole overtaking); at the other checks (every env
transition, and the pl of an update that keeps a lane change in progress) the FCU monitors
the plan being flown over the next ``preview_s`` (the paper's :math:`n\\tau_{env}`). The RAU's grid holds, per cell, the probability that a
road user meets the ego's body *with the ego's centre in the cell*; so R_h is the
space-time boxes of the cells whose conflict probability in a prediction interval is at
least ``tau_p`` (merged along ``s``), and the FCU checks the path of the tracked centre
(a box of half a sample step either side of each sample). When the planned lane's
trajectory meets R_h and the other lane's is clear of it (or meets it later), the update
replans to the other lane (event ``"rpl"``, with the witness: time, place and probability
of the first entry into R_h).

**Thresholds.** The default ``tau_p = 0.01``: the Markov-chain prediction is diffuse
(from 2 s on, more than half of the lane-centre cells the bicycle can reach have a
conflict probability below 0.1, and the ego's preview meets the bicycle through those
cells first), so with the RAU's general default of 0.1 the planner would see the bicycle
as low risk until it is a column or two ahead; a 1% chance of meeting a road user is
treated as high risk here.

**Grid rows.** The rows are ``grid_dd_m = 0.25 m`` high and centred on the lane centres.
With 0.5 m rows the cell of an ego at its lane centre reaches to ``d = 0.25 m``, and
:func:`reach.swept_regions`' margins (isotropic, ``h/2`` plus the path's largest
curvature term) make its body region touch (by 7 mm) the region of the car coming down
the overtaking lane, although the bodies are 0.25 m apart even at the cell's edge.

Two ways to run the planner
---------------------------
**Against the prediction alone** (:func:`run_overtaking`'s three policies, Althoff's
comparison). No realised traffic is revealed during the run, so the RAU's Markov-chain
prediction from the initial sets over ``horizon_s + preview_s`` is propagated once at the
start (one sparse mat-vec per step), and every environment update reads its preview window
from it. The categorisation, the MDP and the plan are redone at every update. This is the
setting of the oracle of ``docs/overtaking-oracle.md``: a manoeuvre judged against the
traffic's distribution.

**Experiments** (:func:`run_experiment`, ``seeds`` of :func:`run_overtaking`; the paper's
figure has ten). Each seed draws the traffic from the participants' own continuous models
(:func:`realise_traffic`: path by weight, initial state in its box, inputs as the driver
model chooses them). The planner runs the same loop, but at every environment update the
RAU observes each road user:

- its position and speed along its path, which the chain represents by that state cell;
- its path, once the hypotheses have parted (:func:`_divergence_m`).

The RAU then predicts from there with the same chains (:func:`_observed_prediction`), as
Example 1's RAU reads the actual traffic. The outcome is judged on the realised traffic by
exact geometry: the ego's body against each road user's (separating axes at every control
instant, :func:`reach.rectangles_overlap`). Any collision makes the verdict *violated*.

The paper's ``N_k = 1000`` imagined samples (Algorithm 1) are not drawn: the local MDP's
transition probabilities and cost distributions are known, so it is solved exactly
(log-space value iteration with its certificate by default).

Evaluation
----------
Per prediction interval ``k`` (``[k T, (k + 1) T]``, ``T = prediction_dt_s``) the ego's
share of time in every grid cell (:meth:`reach.PathGrid.plan_occupancy` at the control
instants) goes into :func:`reach.collision_probability` with each participant; the sum
over participants is Althoff's figure. Progress is ``s`` at ``horizon_s``.

Usage
-----
::

    model = build_overtaking(OvertakingConfig())   # offline: chains (cached matrices), maps, MDP
    result = run_overtaking(model, range(10))      # online: RAU, plans, baselines, evaluation, 10 experiments
    result.p_collision_sum("planner"), result.progress_m("never_overtake"), result.events
    [(e.seed, e.collision_s, e.overtakes, e.progress_m) for e in result.experiments]

The result keeps its config; its timings are wall-clock seconds per module (RAU, plan,
the planner's closed loop, baselines, evaluation, total). Nothing is printed or written.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from types import MappingProxyType
from typing import Literal, Mapping

import numpy as np

import hybrid
import reach

from .fcu import FeasibilityChecker, Footprints, RiskSet
from .pipeline import FcuRecord, HighwaySettings
from ._validate import positive, positive_int, probability, real
from .errors import ConfigError
from .mdp import ControllerModel, GridSpec, LocalMDP
from .planner import Certificate, QResult, plan_path, solve
from .rau import RiskThresholds, categorise, combine
from .rewards import RewardModel, paper_reward_model
from .safety import SafetyState

__all__ = [
    "Policy",
    "POLICIES",
    "OvertakingConfig",
    "transition_matrices",
    "OvertakingModel",
    "build_overtaking",
    "CheckWitness",
    "Event",
    "PolicyRun",
    "OvertakingResult",
    "run_overtaking",
    "RealisedTraffic",
    "realise_traffic",
    "ExperimentRun",
    "run_experiment",
    "run_experiments",
    "back_in_lane",
]

Policy = Literal["planner", "always_overtake", "never_overtake"]
POLICIES: tuple[Policy, ...] = ("planner", "always_overtake", "never_overtake")

LANE_WIDTH_M = 3.5
"""Lane width [m] (:mod:`reach.scenarios`)."""
EGO_LANE_X_M = 1.75
"""``x`` of the ego lane's centre line [m] (:mod:`reach.scenarios`)."""
ROAD_LENGTH_M = 200.0
"""Length of the ego's grid along the lane [m] (the participants' partition)."""

_EPS = 1e-9

_PLANT = hybrid.SingleTrackParams()
"""The ego's lateral single-track model (Table II), tracked by the LQR in the hybrid automaton."""
_TRACKER = hybrid.LateralTracker(_PLANT)
_TUBE = HighwaySettings()
"""Example 1's reach-tube margins (``tube_initial_m``, ``tube_disturbance``), which Example 2's FCU uses too."""
_CENTRE_WIDTH_M = 0.01
"""Width [m] of the FCU's box around the ego centre's path (R_h holds ego-centre cells)."""


def _interval(field_name: str, value: object, *, low: float = 0.0) -> tuple[float, float]:
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise ConfigError(field_name, value, "an interval (lo, hi)")
    lo, hi = real(field_name, value[0]), real(field_name, value[1])
    if not low <= lo < hi:
        raise ConfigError(field_name, value, f"an interval {low:g} <= lo < hi")
    return lo, hi


def _multiple(field_name: str, value: float, step_name: str, step: float) -> int:
    n = round(value / step)
    if n < 1 or abs(n * step - value) > 1e-9 * max(1.0, value):
        raise ConfigError(field_name, value, f"a positive multiple of {step_name} = {step:g}")
    return n


@dataclass(frozen=True, slots=True)
class OvertakingConfig:
    """Settings of Example 2 (the paper's parameters by default, docs/scenarios.md).

    Parameters
    ----------
    preview_s : float
        Preview horizon of the planner [s] (paper: 3).
    tau_env_s : float
        Environment update period: one RAU + plan per update [s] (paper: 0.45).
    gamma : float
        Discount factor in (0, 1) (paper: 0.22).
    alpha : float
        Risk factor ``>= 0`` (paper: 0.25).
    horizon_s : float
        Length of the run [s] (paper: 10).
    ego_speed_mps : float
        Initial ego speed [m/s], in ``[0, 20]`` (paper: 5; module docstring).
    ego_length_m, ego_width_m : float
        Ego body [m] (3.5 x 2).
    bicycle_length_m, bicycle_width_m : float
        Bicycle body [m] (2 x 1).
    car_length_m, car_width_m : float
        Side-road car body [m] (2 x 2).
    p_turn_right, p_turn_left : float
        Weights of the side-road car's hypotheses (into the overtaking lane / ahead of the
        ego); they sum to 1.
    side_car_initial_s_m : (float, float)
        The side-road car's initial position interval along its paths [m] (Althoff:
        30-40, i.e. on the side road 30 m before its turn). A car further along
        (above about 65 m) is already in the overtaking lane or the ego's lane.
    prediction_dt_s : float
        Step of the Markov chains and the evaluation intervals [s] (Althoff: 0.5).
    plan_columns : int
        Columns of the local MDP over the preview.
    control_dt_s : float
        Ego input period and integration step [s]; divides ``tau_env_s`` and
        ``prediction_dt_s``.
    check_dt_s : float
        Step of the feasibility check's closed-loop simulation [s]; divides ``preview_s``.
    lane_change_s : float
        Duration of the planner's lane change [s].
    overtake_out_m, overtake_back_m : (float, float)
        Always-overtake's lane change left and back, in ``s`` [m] (Althoff: 20-60, 85-125).
    follow_gap_m : float
        Standstill gap to the bicycle [m].
    follow_headway_s : float
        Time headway to the bicycle [s] (the two-second rule).
    follow_decel_mps2 : float
        Braking deceleration assumed by the safe-speed following law [m/s^2].
    follow_relax_s : float
        Relaxation time of the following law towards its safe speed [s].
    p_lead_quantile : float
        The bicycle position followed is this lower quantile of its prediction, in (0, 0.5).
    n_inputs : int
        Input levels in ``[-1, 1]`` (>= 2).
    grid_ds_m, grid_dd_m : float
        Cell size of the grid along the ego lane [m].
    thresholds : RiskThresholds
        Safety-state thresholds of the RAU (default ``tau_p = 0.01``, module docstring).
    controller : ControllerModel
        Success probabilities of the MDP's moves. Its ``turn_columns`` is derived
        (:attr:`lane_change_columns`): 1 (the class default) stands for that value, any
        other must equal it.
    rewards : RewardModel
        Cost distributions per safety state (the paper gives none for Example 2: its
        Example 1 costs, :func:`rapq_verify.rewards.paper_reward_model`).
    method : {"vi", "convex"}
        Planner solver.
    """

    preview_s: float = 3.0
    tau_env_s: float = 0.45
    gamma: float = 0.22
    alpha: float = 0.25
    horizon_s: float = 10.0
    ego_speed_mps: float = 5.0
    ego_length_m: float = 3.5
    ego_width_m: float = 2.0
    bicycle_length_m: float = 2.0
    bicycle_width_m: float = 1.0
    car_length_m: float = 2.0
    car_width_m: float = 2.0
    p_turn_right: float = 0.5
    p_turn_left: float = 0.5
    side_car_initial_s_m: tuple[float, float] = (30.0, 40.0)
    prediction_dt_s: float = 0.5
    plan_columns: int = 6
    control_dt_s: float = 0.05
    check_dt_s: float = 0.1
    lane_change_s: float = 2.5
    overtake_out_m: tuple[float, float] = (20.0, 60.0)
    overtake_back_m: tuple[float, float] = (85.0, 125.0)
    follow_gap_m: float = 4.0
    follow_headway_s: float = 2.0
    follow_decel_mps2: float = 3.0
    follow_relax_s: float = 0.5
    p_lead_quantile: float = 0.01
    n_inputs: int = 41
    grid_ds_m: float = 1.0
    grid_dd_m: float = 0.25
    thresholds: RiskThresholds = RiskThresholds(tau_p=0.01, p_negligible=1e-3)
    controller: ControllerModel = ControllerModel()
    rewards: RewardModel = field(default_factory=paper_reward_model)
    method: Literal["vi", "convex"] = "vi"

    def __post_init__(self) -> None:
        for name in ("preview_s", "tau_env_s", "horizon_s", "ego_length_m", "ego_width_m", "bicycle_length_m",
                     "bicycle_width_m", "car_length_m", "car_width_m", "prediction_dt_s", "control_dt_s", "check_dt_s",
                     "lane_change_s", "follow_gap_m", "follow_headway_s", "follow_decel_mps2",
                     "follow_relax_s", "grid_ds_m", "grid_dd_m"):
            object.__setattr__(self, name, positive(name, getattr(self, name)))
        gamma = real("gamma", self.gamma)
        if not 0.0 < gamma < 1.0:
            raise ConfigError("gamma", self.gamma, "a discount factor in (0, 1)")
        object.__setattr__(self, "gamma", gamma)
        alpha = real("alpha", self.alpha)
        if alpha < 0.0:
            raise ConfigError("alpha", self.alpha, "a risk factor >= 0")
        object.__setattr__(self, "alpha", alpha)
        speed = real("ego_speed_mps", self.ego_speed_mps)
        if not _PLANT.min_speed_mps <= speed <= 20.0:
            raise ConfigError("ego_speed_mps", self.ego_speed_mps,
                              f"an initial speed in [{_PLANT.min_speed_mps:g}, 20] m/s (the lateral model's lowest "
                              "speed and the longitudinal model's v_ref)")
        object.__setattr__(self, "ego_speed_mps", speed)
        p_r = probability("p_turn_right", self.p_turn_right)
        p_l = probability("p_turn_left", self.p_turn_left)
        if abs(p_r + p_l - 1.0) > 1e-9:
            raise ConfigError("p_turn_left", self.p_turn_left, f"1 - p_turn_right = {1.0 - p_r:g} (weights sum to 1)")
        object.__setattr__(self, "p_turn_right", p_r)
        object.__setattr__(self, "p_turn_left", p_l)
        q = probability("p_lead_quantile", self.p_lead_quantile)
        if not 0.0 < q < 0.5:
            raise ConfigError("p_lead_quantile", self.p_lead_quantile, "a lower quantile in (0, 0.5)")
        object.__setattr__(self, "p_lead_quantile", q)
        object.__setattr__(self, "plan_columns", positive_int("plan_columns", self.plan_columns))
        n_u = positive_int("n_inputs", self.n_inputs)
        if n_u < 2:
            raise ConfigError("n_inputs", self.n_inputs, "at least 2 input levels")
        object.__setattr__(self, "n_inputs", n_u)
        if self.tau_env_s > self.preview_s:
            raise ConfigError("tau_env_s", self.tau_env_s, f"an update period <= preview_s = {self.preview_s:g}")
        if self.preview_s > self.horizon_s:
            raise ConfigError("preview_s", self.preview_s, f"a preview <= horizon_s = {self.horizon_s:g}")
        _multiple("tau_env_s", self.tau_env_s, "control_dt_s", self.control_dt_s)
        _multiple("prediction_dt_s", self.prediction_dt_s, "control_dt_s", self.control_dt_s)
        _multiple("horizon_s", self.horizon_s, "prediction_dt_s", self.prediction_dt_s)
        _multiple("preview_s", self.preview_s, "check_dt_s", self.check_dt_s)
        peak = math.pi**2 * LANE_WIDTH_M / (2.0 * self.lane_change_s**2)
        if peak >= 5.0:
            raise ConfigError("lane_change_s", self.lane_change_s,
                              f"a lane change whose peak lateral acceleration {peak:.3g} m/s^2 stays inside "
                              "the friction circle (5 m/s^2): lane_change_s > 1.86 s")
        out = _interval("overtake_out_m", self.overtake_out_m)
        back = _interval("overtake_back_m", self.overtake_back_m)
        if not (out[1] <= back[0] and back[1] < ROAD_LENGTH_M):
            raise ConfigError("overtake_back_m", self.overtake_back_m,
                              f"an interval after overtake_out_m = {out} and before {ROAD_LENGTH_M:g} m")
        object.__setattr__(self, "overtake_out_m", out)
        object.__setattr__(self, "overtake_back_m", back)
        side = _interval("side_car_initial_s_m", self.side_car_initial_s_m)
        if side[1] > ROAD_LENGTH_M:
            raise ConfigError("side_car_initial_s_m", self.side_car_initial_s_m,
                              f"an interval along the side car's paths within their first {ROAD_LENGTH_M:g} m")
        object.__setattr__(self, "side_car_initial_s_m", side)
        for name, cls in (("thresholds", RiskThresholds), ("controller", ControllerModel), ("rewards", RewardModel)):
            if not isinstance(getattr(self, name), cls):
                raise ConfigError(name, getattr(self, name), f"a {cls.__name__}")
        if self.controller.turn_columns not in (1, self.lane_change_columns):
            raise ConfigError("controller.turn_columns", self.controller.turn_columns,
                              f"{self.lane_change_columns} (Example 2 derives it: ceil(lane_change_s / (preview_s / "
                              "plan_columns)) columns)")
        if self.controller.turn_columns != self.lane_change_columns:     # 1: the class default, unset
            object.__setattr__(self, "controller", dataclasses.replace(
                self.controller, turn_columns=self.lane_change_columns, turn_sweep=None))
        if self.method not in ("vi", "convex"):
            raise ConfigError("method", self.method, "'vi' or 'convex'")
        if abs(round(LANE_WIDTH_M / 2.0 / self.grid_dd_m) * self.grid_dd_m - LANE_WIDTH_M / 2.0) > 1e-9:
            raise ConfigError("grid_dd_m", self.grid_dd_m, "a row height dividing half a lane width (1.75 m)")
        if abs(round(ROAD_LENGTH_M / self.grid_ds_m) * self.grid_ds_m - ROAD_LENGTH_M) > 1e-9:
            raise ConfigError("grid_ds_m", self.grid_ds_m, f"a cell length dividing the road length ({ROAD_LENGTH_M:g} m)")

    @classmethod
    def from_mapping(cls, data: Mapping[str, object]) -> "OvertakingConfig":
        """Build from a mapping (e.g. a parsed TOML table); unknown keys are errors.

        ``thresholds`` and ``controller`` may be mappings of their fields, ``rewards`` a
        mapping for :meth:`RewardModel.from_mapping`; intervals may be lists.
        """
        if not isinstance(data, Mapping):
            raise ConfigError("config", data, "a mapping of OvertakingConfig fields")
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise ConfigError(unknown[0], data[unknown[0]], f"one of the OvertakingConfig fields {names}")
        kwargs: dict[str, object] = dict(data)
        nested = {"thresholds": RiskThresholds, "controller": ControllerModel}
        for name, kind in nested.items():
            value = kwargs.get(name)
            if isinstance(value, Mapping):
                sub = dict(value)
                allowed = [f.name for f in dataclasses.fields(kind)]
                extra = sorted(set(sub) - set(allowed))
                if extra:
                    raise ConfigError(f"{name}.{extra[0]}", sub[extra[0]], f"one of {allowed}")
                kwargs[name] = kind(**sub)
        if isinstance(kwargs.get("rewards"), Mapping):
            kwargs["rewards"] = RewardModel.from_mapping(kwargs["rewards"])  # type: ignore[arg-type]
        for name in ("overtake_out_m", "overtake_back_m", "side_car_initial_s_m"):
            if isinstance(kwargs.get(name), list):
                kwargs[name] = tuple(kwargs[name])  # type: ignore[arg-type]
        return cls(**kwargs)  # type: ignore[arg-type]

    @property
    def n_updates(self) -> int:
        """Number of environment updates (one at ``t = 0`` and every ``tau_env_s`` before ``horizon_s``)."""
        return math.ceil(self.horizon_s / self.tau_env_s - _EPS)

    @property
    def n_intervals(self) -> int:
        """Evaluation intervals over the run."""
        return round(self.horizon_s / self.prediction_dt_s)

    @property
    def n_prediction_steps(self) -> int:
        """Steps of the prediction: the run plus one preview."""
        return math.ceil((self.horizon_s + self.preview_s) / self.prediction_dt_s - _EPS)

    @property
    def lane_change_columns(self) -> int:
        """Columns of the local MDP that a lane change spans: ``ceil(lane_change_s / dt_c)``,
        ``dt_c = preview_s / plan_columns`` (5 with the defaults: 2.5 s over 0.5 s columns)."""
        return max(1, math.ceil(self.lane_change_s / (self.preview_s / self.plan_columns) - 1e-9))

    @property
    def n_control_steps(self) -> int:
        """Control steps over the run."""
        return round(self.horizon_s / self.control_dt_s)


@dataclass(frozen=True, slots=True, eq=False)
class OvertakingModel:
    """Offline products of Example 2: participants, chains, grid and its conflict maps, MDP template.

    Build with :func:`build_overtaking`; everything here is independent of the run.

    Attributes
    ----------
    config : OvertakingConfig
    scenario : reach.TIntersection
        With the config's bodies and hypothesis weights.
    settings : reach.PredictionSettings
    chains : tuple of tuple of reach.ParticipantChain
        Per participant (bicycle, side car), per hypothesis.
    grid : reach.PathGrid
        Along the ego lane's centre line.
    ego_regions : reach.Regions
        ``grid.body_regions(ego body)``.
    conflict_maps : tuple of reach.OccupancyMap
        Per participant, onto ``ego_regions``.
    lane_rows : (int, int)
        Grid rows holding the centres of the ego lane and the overtaking lane.
    overtaking_path : reach.Path
        Althoff's overtaking path (always-overtake).
    mdp : LocalMDP
        Template of the local MDP (its safety map is replaced at every update).
    ego_model : reach.Example2EgoModel
        The paper's ego longitudinal model with its friction circle.
    free_time_s, free_s_m, free_speed_mps : ndarray
        Free-driving (full throttle, straight) profile of the ego model from standstill,
        the planner's nominal longitudinal motion.
    divergence_m : tuple of float
        Per participant, the arc length from which its path hypotheses part
        (:func:`_divergence_m`): an experiment's RAU knows the path once it is observed there.
    memo : dict
        Predictions already propagated, by what they depend on (:func:`_participant_prediction`);
        an optimisation only: every entry is a pure function of its key.
    """

    config: OvertakingConfig
    scenario: reach.TIntersection
    settings: reach.PredictionSettings
    chains: tuple[tuple[reach.ParticipantChain, ...], ...]
    grid: reach.PathGrid
    ego_regions: reach.Regions
    conflict_maps: tuple[reach.OccupancyMap, ...]
    lane_rows: tuple[int, int]
    overtaking_path: reach.Path
    mdp: LocalMDP
    ego_model: reach.Example2EgoModel
    free_time_s: np.ndarray = field(repr=False)
    free_s_m: np.ndarray = field(repr=False)
    free_speed_mps: np.ndarray = field(repr=False)
    divergence_m: tuple[float, ...] = ()
    memo: dict = field(default_factory=dict, repr=False, compare=False)


def build_overtaking(config: OvertakingConfig = OvertakingConfig(), *,
                     cache_dir: FsPath | str | None = None, use_cache: bool = True,
                     matrices: Mapping[str, reach.TransitionMatrices] | None = None) -> OvertakingModel:
    """Offline: participants, Markov chains (cached transition matrices), grid, conflict maps, MDP.

    Parameters
    ----------
    config : OvertakingConfig
    cache_dir : path-like, optional
        Cache of the transition matrices (default :func:`reach.default_cache_dir`).
    use_cache : bool
        Load/save the matrices through the cache (default) or build them in memory.
    matrices : mapping of :func:`reach.cache_key` to TransitionMatrices, optional
        Matrices built elsewhere (e.g. by a campaign's coordinator,
        :func:`transition_matrices`); a participant whose key is absent gets its matrices
        from the cache or builds them.
    """
    if not isinstance(config, OvertakingConfig):
        raise ConfigError("config", config, "an OvertakingConfig")
    ego_model = reach.Example2EgoModel()
    t_free, s_free, v_free = _free_profile(ego_model, config)
    furthest = float(_free_ahead(t_free, s_free, v_free, 0.0, config.ego_speed_mps, np.array([config.horizon_s]))[0])
    if furthest > ROAD_LENGTH_M - config.ego_length_m / 2.0:
        raise ConfigError("horizon_s", config.horizon_s,
                          f"a run on which the ego at full throttle from {config.ego_speed_mps:g} m/s stays on "
                          f"the {ROAD_LENGTH_M:g} m road (it would reach {furthest:.1f} m)")
    base = reach.t_intersection(p_turn_right=config.p_turn_right, p_turn_left=config.p_turn_left)
    bicycle = dataclasses.replace(base.bicycle, body=reach.Body(config.bicycle_length_m, config.bicycle_width_m))
    side_car = dataclasses.replace(base.side_car, body=reach.Body(config.car_length_m, config.car_width_m),
                                   initial_s_m=config.side_car_initial_s_m)
    ego_body = reach.Body(config.ego_length_m, config.ego_width_m)
    scenario = dataclasses.replace(base, ego_body=ego_body, bicycle=bicycle, side_car=side_car)
    settings = reach.PredictionSettings(dt_s=config.prediction_dt_s, n_steps=config.n_prediction_steps)
    given = {} if matrices is None else matrices
    chains = tuple(reach.build_participant_chains(p, settings, given.get(reach.cache_key(settings.transition_spec(p.model))),
                                                  cache_dir=cache_dir, use_cache=use_cache)
                   for p in scenario.participants)
    lane = reach.Path.from_pieces((EGO_LANE_X_M, 0.0), math.pi / 2, [reach.Line(ROAD_LENGTH_M + 1.0)])
    dd = config.grid_dd_m
    d_lo = -LANE_WIDTH_M / 2.0 - dd / 2.0
    n_rows = round((LANE_WIDTH_M * 1.5 - d_lo) / dd + 0.5)
    grid = reach.PathGrid(lane, (0.0, ROAD_LENGTH_M), (d_lo, d_lo + n_rows * dd), config.grid_ds_m, dd)
    ego_regions = grid.body_regions(ego_body)
    maps = tuple(reach.occupancy_map(p, settings, ego_regions) for p in scenario.participants)
    rows = (int(grid.cell_of(0.0, 0.0)) // grid.n_s, int(grid.cell_of(0.0, LANE_WIDTH_M)) // grid.n_s)
    path = reach.ego_overtaking_path(out_m=config.overtake_out_m, back_m=config.overtake_back_m)
    spec = GridSpec(rows=2, cols=config.plan_columns, cell_width_m=LANE_WIDTH_M,
                    cell_length_m=config.preview_s / config.plan_columns, y_min_m=-LANE_WIDTH_M / 2.0, x_min_m=0.0)
    blank = np.full((2, config.plan_columns), SafetyState.SA.code, dtype=np.int8)
    mdp = LocalMDP.on_grid(spec, blank, config.rewards, config.gamma, controller=config.controller)
    for arr in (t_free, s_free, v_free):
        arr.setflags(write=False)
    return OvertakingModel(config=config, scenario=scenario, settings=settings, chains=chains, grid=grid,
                           ego_regions=ego_regions, conflict_maps=maps, lane_rows=rows, overtaking_path=path,
                           mdp=mdp, ego_model=ego_model, free_time_s=t_free, free_s_m=s_free,
                           free_speed_mps=v_free,
                           divergence_m=tuple(_divergence_m(p) for p in scenario.participants))


def transition_matrices(model: OvertakingModel) -> dict[str, reach.TransitionMatrices]:
    """The model's transition matrices by :func:`reach.cache_key` (for :func:`build_overtaking`'s ``matrices``)."""
    return {reach.cache_key(chains[0].matrices.spec): chains[0].matrices for chains in model.chains}


def _free_profile(model: reach.Example2EgoModel, config: OvertakingConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Full-throttle straight run from standstill, long enough to reach 99.9% of v_ref (offline)."""
    dt = config.control_dt_s
    t, s, v = [0.0], [0.0], [0.0]
    limit = 0.999 * model.v_ref_mps
    while v[-1] < limit and len(t) < 1_000_000:
        s_new, v_new = _heun(model, s[-1], v[-1], 1.0, math.inf, dt)
        t.append(t[-1] + dt)
        s.append(s_new)
        v.append(v_new)
    return np.array(t), np.array(s), np.array(v)


def _accel(model: reach.Example2EgoModel, v: float, u: float, radius: float) -> float:
    """:meth:`reach.Example2EgoModel.accel_mps2` for one scalar state (the same formula, without
    numpy's per-call cost: the closed loops call it for every control step)."""
    a = model.accel_max_mps2
    if v <= 0.0 and u <= 0.0:
        raw = 0.0
    elif u > 0.0:
        raw = a * (1.0 - (v / model.v_ref_mps) ** 2) * u
    else:
        raw = a * u
    a_n = v * v / radius
    limit = math.sqrt(max(a * a - a_n * a_n, 0.0))
    return min(max(raw, -limit), limit)


def _heun(model: reach.Example2EgoModel, s: float, v: float, u: float, radius: float, dt: float,
          a1: float | None = None) -> tuple[float, float]:
    """One step of Heun's method for the ego model with constant input ``u`` and radius (``a1``: known slope)."""
    if a1 is None:
        a1 = _accel(model, v, u, radius)
    v_pred = max(v + a1 * dt, 0.0)
    a2 = _accel(model, v_pred, u, radius)
    v_new = max(v + 0.5 * (a1 + a2) * dt, 0.0)
    return s + 0.5 * (v + v_new) * dt, v_new


@dataclass(frozen=True, slots=True)
class CheckWitness:
    """The worst instant of a manoeuvre's feasibility check over the preview.

    Attributes
    ----------
    lane : int
        Lane the checked manoeuvre heads for.
    p_conflict : float
        Largest conflict probability on the ego's closed-loop path (the RAU's combined
        conflict of the cell and prediction interval of that instant), in [0, 1].
    time_s, s_m, d_m : float
        Time, progress and lateral offset of that instant.
    """

    lane: int
    p_conflict: float
    time_s: float
    s_m: float
    d_m: float


@dataclass(frozen=True, slots=True)
class Event:
    """One re-plan of the planner.

    Attributes
    ----------
    time_s : float
        Time of the environment update [s].
    kind : {"env", "pl", "rpl"}
        ``"env"``: the update kept the lane (or a lane change is in progress);
        ``"pl"``: the plan starts a lane change; ``"rpl"``: the feasibility check rejected
        the plan's manoeuvre and the update replanned to the other lane.
    cause : str
        Why (the decision and the risk that drove it).
    lane : int
        Lane targeted after the update (0 ego lane, 1 overtaking lane).
    plan_end : str or None
        How the greedy plan ends (:class:`rapq_verify.planner.Plan`); None when no plan
        was made (lane change in progress).
    expected_cost : float or None
        Risk-averse cost-to-go of the ego's cell; None when no plan was made.
    check : CheckWitness or None
        Feasibility check of the manoeuvre taken; None when no plan was made.
    rejected : CheckWitness or None
        For ``"rpl"``: the check of the plan's manoeuvre that met the high-risk set.
    solver, status : str or None
        The planner's solver and status for this update's plan; None when no plan was made.
    certificate : Certificate or None
        The plan's a-posteriori certificate (:class:`rapq_verify.planner.Certificate`).
    """

    time_s: float
    kind: Literal["env", "pl", "rpl"]
    cause: str
    lane: int
    plan_end: str | None = None
    expected_cost: float | None = None
    check: CheckWitness | None = None
    rejected: CheckWitness | None = None
    solver: str | None = None
    status: str | None = None
    certificate: Certificate | None = None


@dataclass(frozen=True, slots=True, eq=False)
class PolicyRun:
    """The ego's run under one policy and its Althoff-style risk (arrays read-only; compare with numpy).

    Attributes
    ----------
    policy : {"planner", "always_overtake", "never_overtake"}
    times_s : ndarray, shape (n_control_steps + 1,)
    s_m, d_m, speed_mps : ndarray, same shape
        Progress along the ego lane, lateral offset (left positive), speed.
    p_collision : ndarray, shape (n_participants, n_intervals)
        Collision probability per participant and evaluation interval, in [0, 1].
    p_collision_sum : ndarray, shape (n_intervals,)
        Summed over the participants (Althoff et al. 2009).
    progress_m : float
        ``s`` at the end of the run [m].
    timings_s : Mapping[str, float]
        Wall-clock seconds: ``"simulate"`` (incl. RAU and plans for the planner),
        ``"evaluate"``.
    fcu : tuple of rapq_verify.pipeline.FcuRecord
        The planner's feasibility checks in the hybrid automaton (every env and pl
        transition: the tracked centre and its reach tube against R_h); empty for the
        baselines, which the automaton does not fly.
    """

    policy: Policy
    times_s: np.ndarray
    s_m: np.ndarray
    d_m: np.ndarray
    speed_mps: np.ndarray
    p_collision: np.ndarray
    p_collision_sum: np.ndarray
    progress_m: float
    timings_s: Mapping[str, float]
    fcu: tuple[FcuRecord, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "fcu", tuple(self.fcu))
        for name in ("times_s", "s_m", "d_m", "speed_mps", "p_collision", "p_collision_sum"):
            arr = np.array(getattr(self, name), dtype=float, copy=True)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "timings_s", MappingProxyType(dict(self.timings_s)))

    @property
    def max_p_collision(self) -> float:
        """Largest summed collision probability over the intervals."""
        return float(self.p_collision_sum.max())


@dataclass(frozen=True, slots=True, eq=False)
class OvertakingResult:
    """Example 2 run: the three policies on one prediction (compare runs array by array).

    Attributes
    ----------
    config : OvertakingConfig
    interval_start_s, interval_end_s : ndarray, shape (n_intervals,)
        Evaluation intervals [s].
    participants : tuple of str
        Rows of every ``PolicyRun.p_collision``.
    runs : Mapping[str, PolicyRun]
        By policy name (:data:`POLICIES`).
    events : tuple of Event
        The planner's re-plans, one per environment update.
    grid : reach.PathGrid
        The RAU's grid along the ego lane (the cells of ``conflict``).
    conflict : ndarray, shape (n_steps, n_d, n_s)
        The RAU's combined conflict probability per ego-centre cell and prediction
        interval, from the run's one Markov-chain prediction (what the planner saw).
    timings_s : Mapping[str, float]
        ``"rau"`` (prediction, conflict maps, categorisation), ``"plan"`` (MDPs, solves,
        plans, feasibility checks), ``"planner_total"`` (the planner's whole closed loop incl. the ego's
        motion), ``"baselines"``, ``"evaluate"`` and ``"total"`` (of those; each experiment
        keeps its own, :attr:`ExperimentRun.timings_s`).
    experiments : tuple of ExperimentRun
        The planner against seeded realised traffic, observed at every update
        (:func:`run_experiment`; the paper's figure has ten); empty when none were run.
    matrices : tuple of (str, reach.CacheRecord or None)
        Per participant, where its transition matrices came from: built, loaded from the
        cache (verified) or rebuilt, with their input and content digests.
    """

    config: OvertakingConfig
    interval_start_s: np.ndarray
    interval_end_s: np.ndarray
    participants: tuple[str, ...]
    runs: Mapping[str, PolicyRun]
    events: tuple[Event, ...]
    grid: reach.PathGrid
    conflict: np.ndarray
    timings_s: Mapping[str, float]
    experiments: tuple[ExperimentRun, ...] = ()
    matrices: tuple[tuple[str, "reach.CacheRecord | None"], ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "experiments", tuple(self.experiments))
        object.__setattr__(self, "matrices", tuple(self.matrices))
        for name in ("interval_start_s", "interval_end_s", "conflict"):
            arr = np.array(getattr(self, name), dtype=float, copy=True)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "runs", MappingProxyType(dict(self.runs)))
        object.__setattr__(self, "timings_s", MappingProxyType(dict(self.timings_s)))

    def p_collision_sum(self, policy: Policy) -> np.ndarray:
        """Summed collision probability per interval of ``policy``."""
        return self._run(policy).p_collision_sum

    def progress_m(self, policy: Policy) -> float:
        """Progress of ``policy`` at the end of the run [m]."""
        return self._run(policy).progress_m

    def _run(self, policy: str) -> PolicyRun:
        if policy not in self.runs:
            raise ConfigError("policy", policy, f"one of {sorted(self.runs)}")
        return self.runs[policy]


@dataclass(frozen=True, slots=True)
class _Prediction:
    """The RAU's view of the traffic for one run (from one Markov-chain propagation)."""

    predictions: tuple[reach.Prediction | None, ...]   # None: the participant has gone
    conflict: np.ndarray      # (n_steps, n_d, n_s): combined conflict probability per ego-centre cell
    lead_time_s: np.ndarray   # (n_steps + 1,): absolute times [s], from the prediction's start t0_s
    lead_rear_m: np.ndarray   # conservative rear of the bicycle at the time points (lower quantile)
    lead_front_m: np.ndarray  # conservative front of the bicycle at the time points (upper quantile)
    t0_s: float = 0.0         # start of the prediction: conflict[k] is the interval [t0 + k T, t0 + (k + 1) T]


def _rau_predict(model: OvertakingModel) -> _Prediction:
    """Markov-chain prediction from the scenario's initial sets, for the whole run."""
    return _predict(model, model.scenario.participants, model.settings, 0.0)


def _predict(model: OvertakingModel, participants: tuple[reach.Participant | None, ...],
             settings: reach.PredictionSettings, t0_s: float) -> _Prediction:
    """Markov-chain prediction of ``participants`` from ``t0_s``: conflict per cell and interval,
    and the bicycle's conservative rear and front. ``None`` stands for a participant that is
    gone (it contributes nothing)."""
    grid = model.grid
    both = [None if p is None else _participant_prediction(model, j, p, settings) for j, p in enumerate(participants)]
    preds = tuple(None if b is None else b[0] for b in both)
    parts = [b[1] for b in both if b is not None]
    conflict = (combine(*parts) if parts else np.zeros((settings.n_steps, grid.n_d * grid.n_s))
                ).reshape((-1,) + grid.shape)
    conflict.setflags(write=False)
    times = t0_s + settings.dt_s * np.arange(settings.n_steps + 1)
    half = 0.5 * model.scenario.bicycle.body.length_m
    if preds[0] is None:                  # the bicycle has gone: nothing to follow or to pass
        far = np.full(times.size, ROAD_LENGTH_M + 1e3)
        return _Prediction(preds, conflict, times, far, far, t0_s)
    part = settings.partition
    pos = np.sum([h.p_weight * part.position_marginal(h.p_state_time) for h in preds[0].hypotheses], axis=0)
    cdf = np.concatenate([np.zeros((pos.shape[0], 1)), np.cumsum(pos, axis=1)], axis=1)
    q, edges = model.config.p_lead_quantile, part.s_edges_m
    lower = np.array([np.interp(q, c, edges) if c[-1] > q else edges[-1] for c in cdf])
    upper = np.array([np.interp(1.0 - q, c, edges) if c[-1] > 1.0 - q else edges[-1] for c in cdf])
    return _Prediction(preds, conflict, times, lower - half, upper + half, t0_s)


def _participant_prediction(model: OvertakingModel, j: int, participant: reach.Participant,
                            settings: reach.PredictionSettings) -> tuple[reach.Prediction, np.ndarray]:
    """:func:`reach.predict` of participant ``j`` over ``settings.n_steps`` and its conflict per
    ego-centre cell and interval (``model.conflict_maps[j]``), memoised in ``model.memo``.

    A prediction depends on the participant only through its initial distribution (the state
    cell an observation falls in), its hypotheses' weights and the number of steps, and the
    first ``n`` steps of a propagation are the propagation over ``n`` steps (the same chain
    from the same start, pruned the same way). So one propagation over the model's whole window
    serves every later observation in the same cell, sliced: bit for bit what a fresh
    propagation gives (tested).
    """
    if settings.n_steps > model.settings.n_steps or dataclasses.replace(settings, n_steps=model.settings.n_steps) != model.settings:
        prediction = reach.predict(participant, settings, model.chains[j])
        return prediction, model.conflict_maps[j].apply(prediction)
    p0 = participant.initial_distribution(settings)
    key = (j, tuple(h.p_weight for h in participant.hypotheses), p0.tobytes())
    full = model.memo.get(key)
    if full is None:
        prediction = reach.predict(participant, model.settings, model.chains[j])
        full = (prediction, model.conflict_maps[j].apply(prediction))
        model.memo[key] = full
    n = settings.n_steps
    hyps = tuple(dataclasses.replace(h, p_state_time=h.p_state_time[:n + 1], p_state_interval=h.p_state_interval[:n],
                                     pruned_mass=h.pruned_mass[:n]) for h in full[0].hypotheses)
    return reach.Prediction(participant, settings, hyps), full[1][:n]


def _lead(rau: _Prediction, t: float) -> tuple[float, float]:
    """Conservative rear position [m] and speed [m/s] of the bicycle at time ``t``."""
    times, rear = rau.lead_time_s, rau.lead_rear_m
    k = min(max(int((t - times[0]) / (times[1] - times[0])), 0), times.size - 2)
    return float(np.interp(t, times, rear)), max((rear[k + 1] - rear[k]) / (times[k + 1] - times[k]), 0.0)


def _wanted_accel(cfg: OvertakingConfig, s: float, v: float, t: float, rau: _Prediction) -> float:
    """Acceleration allowed by the safe-speed following law behind the bicycle (``inf``: free).

    Gipps-type safe speed: the largest speed from which braking at ``follow_decel_mps2``
    after the headway ``follow_headway_s`` stops ``follow_gap_m`` behind the bicycle's
    conservative rear (itself braking from its speed ``v_l``),

    .. math::

        v_{safe} = -b T + \\sqrt{b^2 T^2 + v_l^2 + 2 b (g - g_0)},

    relaxed over ``follow_relax_s``: :math:`a = (v_{safe} - v) / T_r`. Free when the ego's
    front is not behind that rear (alongside or past it, the way out is forward).
    """
    rear, v_lead = _lead(rau, t)
    if s + 0.5 * cfg.ego_length_m > rear:
        return math.inf
    gap = rear - (s + 0.5 * cfg.ego_length_m) - cfg.follow_gap_m
    b, h = cfg.follow_decel_mps2, cfg.follow_headway_s
    v_safe = -b * h + math.sqrt(max(b * b * h * h + v_lead * v_lead + 2.0 * b * gap, 0.0))
    return (v_safe - v) / cfg.follow_relax_s


class _Ego:
    """Sampled ego states from instant ``t0_s`` and their step under the ego model (all policies)."""

    def __init__(self, model: OvertakingModel, n_steps: int, t0_s: float = 0.0, s0_m: float = 0.0,
                 v0_mps: float | None = None, d0_m: float = 0.0, dt_s: float | None = None) -> None:
        cfg = model.config
        self.model = model.ego_model
        self.dt = cfg.control_dt_s if dt_s is None else dt_s
        self.levels = np.linspace(-1.0, 1.0, cfg.n_inputs)
        self.t = t0_s + np.arange(n_steps + 1) * self.dt
        self.s = np.full(n_steps + 1, s0_m)
        self.d = np.full(n_steps + 1, d0_m)
        self.v = np.full(n_steps + 1, cfg.ego_speed_mps if v0_mps is None else v0_mps)

    def step(self, i: int, a_wanted: float, a_normal: float, d_next: float) -> None:
        """Advance from instant ``i`` with the largest input level whose acceleration is <= ``a_wanted``."""
        s, v = float(self.s[i]), float(self.v[i])
        radius = v * v / a_normal if a_normal > 1e-12 else math.inf
        u, a1 = 1.0, None
        if a_wanted != math.inf:
            if v <= self.model.v_ref_mps:       # acceleration non-decreasing in u: bisect the levels
                levels = self.levels
                lo, hi = 0, levels.size        # the answer is the last index whose acceleration is <= a_wanted
                while lo < hi:
                    mid = (lo + hi) // 2
                    if _accel(self.model, v, float(levels[mid]), radius) <= a_wanted:
                        lo = mid + 1
                    else:
                        hi = mid
                j = max(lo - 1, 0)
                u = float(levels[j])
                a1 = _accel(self.model, v, u, radius)
            else:
                acc = self.model.accel_mps2(v, self.levels, radius)
                ok = np.nonzero(acc <= a_wanted)[0]
                j = int(ok[-1]) if ok.size else 0
                u, a1 = float(self.levels[j]), float(acc[j])
        self.s[i + 1], self.v[i + 1] = _heun(self.model, s, v, u, radius, self.dt, a1)
        self.d[i + 1] = d_next


def _lane_change(d_from: float, d_to: float, tau: float, duration: float) -> tuple[float, float]:
    """Cosine lane change: offset [m] and |lateral acceleration| [m/s^2] ``tau`` seconds after its start."""
    x = min(max(tau / duration, 0.0), 1.0)
    d = d_from + (d_to - d_from) * 0.5 * (1.0 - math.cos(math.pi * x))
    if not 0.0 < x < 1.0:
        return d, 0.0
    return d, abs(d_to - d_from) * 0.5 * (math.pi / duration) ** 2 * abs(math.cos(math.pi * x))


@dataclass(frozen=True, slots=True)
class _Manoeuvre:
    """The planner's lateral manoeuvre: towards ``lane`` from offset ``d_from_m``, begun at ``start_s``."""

    lane: int
    start_s: float
    d_from_m: float

    def lateral(self, t: float, duration: float) -> tuple[float, float]:
        return _lane_change(self.d_from_m, LANE_WIDTH_M * self.lane, t - self.start_s, duration)


def _drive(model: OvertakingModel, rau: _Prediction, ego: _Ego, i0: int, n: int, man: _Manoeuvre) -> None:
    """The planner's closed loop for ``n`` control steps from instant ``i0`` under one manoeuvre.

    Lateral: the manoeuvre; longitudinal: the following law while the ego's centre is in
    the ego lane, full throttle otherwise.
    """
    cfg = model.config
    for i in range(i0, i0 + n):
        t = float(ego.t[i])
        d_now, a_n = man.lateral(t, cfg.lane_change_s)
        d_next, _ = man.lateral(t + ego.dt, cfg.lane_change_s)
        follow = man.lane == 0 and d_now < LANE_WIDTH_M / 2.0
        a_w = _wanted_accel(cfg, ego.s[i], ego.v[i], t, rau) if follow else math.inf
        ego.step(i, a_w, a_n, d_next)


def _drive_overtaking(model: OvertakingModel, rau: _Prediction, ego: _Ego, out: _Manoeuvre) -> tuple[int, float | None]:
    """The committed overtaking from instant 0 of ``ego``: the lane change ``out``, then the
    overtaking lane until the ego's rear is past the bicycle's conservative front, then the
    lane change back. Stops once back in lane or at ``ego``'s last instant; returns the
    instants simulated and when the change back began (None: not within them)."""
    cfg = model.config
    n = ego.t.size - 1
    man, back_end, back_s = out, math.inf, None
    for i in range(n):
        t = float(ego.t[i])
        if (man.lane == 1 and t - out.start_s >= cfg.lane_change_s - _EPS
                and ego.s[i] - 0.5 * cfg.ego_length_m >= float(np.interp(t, rau.lead_time_s, rau.lead_front_m))):
            man, back_end, back_s = _Manoeuvre(0, t, float(ego.d[i])), t + cfg.lane_change_s, t
        _drive(model, rau, ego, i, 1, man)
        if ego.t[i + 1] >= back_end - _EPS:
            return i + 1, back_s
    return n, back_s


@dataclass(frozen=True, slots=True)
class _Plan:
    """A plan of the planner: its manoeuvre, the lateral reference and speed profile the ego
    is asked to follow (what the hybrid automaton flies and the FCU checks), and its planned
    samples ``(s, d)`` (the automaton's waypoints)."""

    manoeuvre: _Manoeuvre
    reference: hybrid.LateralReference
    profile: hybrid.LongitudinalProfile
    waypoints_m: np.ndarray


def _lane_reference(man: _Manoeuvre, moves: list[float], profile: hybrid.LongitudinalProfile,
                    duration_s: float) -> hybrid.LateralReference:
    """The lateral reference in ``s`` of a plan: the lane change(s) starting at the times
    ``moves`` (the first towards ``man.lane``, a second back to the ego lane), each a
    smoothstep over the distance the speed profile covers in ``duration_s``; no move:
    the lane's centre line."""
    target = LANE_WIDTH_M * man.lane
    if not moves:
        return hybrid.LateralReference.constant(target)
    x_of = lambda t: float(profile.sample(t, 1.0, 0)[0][0])        # noqa: E731 (position on the profile)
    starts = np.array([x_of(t) for t in moves])
    ends = np.array([x_of(t + duration_s) for t in moves])
    deltas = np.array([target - man.d_from_m] + [-target] * (len(moves) - 1))
    return hybrid.LateralReference(man.d_from_m, starts, np.maximum(ends - starts, 1e-3), deltas, np.zeros(len(moves)))


def _fcu_check(checker: FeasibilityChecker, reference: hybrid.LateralReference, profile: hybrid.LongitudinalProfile,
               vehicle: hybrid.VehicleState, t_s: float, dt_s: float, risk: RiskSet,
               end_s: float | None = None) -> FcuRecord:
    """The FCU on a plan (``reference``, ``profile``) from ``vehicle`` at time ``t_s`` to ``end_s``
    (default: the plan's end), every ``dt_s``: the tracked ego centre and its reach tube against ``risk``.

    The nominal run is the saturated plant's; the tube is the exact interval hull of the
    linear loop from Example 1's initial-state box and disturbance bound
    (:func:`hybrid.reach_tube_hull`). Each sample's box covers the centre's path half a
    step either side, the tube's also its lateral bounds.
    """
    t0 = time.perf_counter()
    end = profile.end_s if end_s is None else min(end_s, profile.end_s)
    n = max(1, math.floor((end - t_s) / dt_s + _EPS))
    x, v = profile.sample(t_s, dt_s, n)
    motion = (x - x[0] + vehicle.x_m, np.clip(v, _PLANT.min_speed_mps, _PLANT.max_speed_mps))
    run = hybrid.simulate_tracking(_TRACKER, reference, vehicle, n * dt_s, dt_s, profile=motion)
    step_m = np.maximum(run.speed_mps * dt_s, _CENTRE_WIDTH_M)
    nominal = checker.check(Footprints(t_s=t_s + run.time_s, x_m=run.x_m, y_m=run.lateral[:, 0],
                                       yaw_rad=run.lateral[:, 1], length_m=step_m,
                                       width_m=np.full(n + 1, _CENTRE_WIDTH_M)), risk)
    start = hybrid.Zonotope.box(vehicle.lateral, np.array([_TUBE.tube_initial_m, 0.0, 0.0, 0.0]))
    hull = hybrid.reach_tube_hull(_TRACKER, reference, start, motion, dt_s, np.array(_TUBE.tube_disturbance), run)
    tube_fp = Footprints(t_s=t_s + hull.time_s, x_m=hull.x_m, y_m=0.5 * (hull.low[:, 0] + hull.high[:, 0]),
                         yaw_rad=np.zeros(n + 1), length_m=step_m,
                         width_m=hull.high[:, 0] - hull.low[:, 0] + _CENTRE_WIDTH_M)
    tube = checker.check(tube_fp, risk)
    return FcuRecord(t_s, t_s, nominal, tube, len(risk), time.perf_counter() - t0, tube_fp)


def _risk_set(model: OvertakingModel, rau: _Prediction) -> RiskSet:
    """The high-risk set R_h of one prediction in ego-centre space-time ``(s, d, t)``: the grid
    cells whose combined conflict probability in a prediction interval is at least ``tau_p``
    (a centre there meets a road user's body with that probability), merged along ``s`` into
    runs of such cells; a run's probability is its largest cell's."""
    grid, cfg = model.grid, model.config
    mask = rau.conflict >= cfg.thresholds.tau_p
    _, n_d, n_s = mask.shape
    edges = np.diff(np.pad(mask, ((0, 0), (0, 0), (1, 1))).astype(np.int8), axis=2)
    k, r, j0 = np.nonzero(edges == 1)
    j1 = np.nonzero(edges == -1)[2]                 # same (k, r) order: every run starts before it ends
    flat = np.append(rau.conflict.ravel(), 0.0)
    base = (k * n_d + r) * n_s
    bounds = np.stack([base + j0, base + j1], axis=1).ravel()
    p = np.maximum.reduceat(flat, bounds)[::2] if bounds.size else np.zeros(0)
    s0, d0 = grid.s_range_m[0], grid.d_range_m[0]
    t_start = rau.t0_s + cfg.prediction_dt_s * k
    return RiskSet(t_start_s=t_start, t_end_s=t_start + cfg.prediction_dt_s, x_min_m=s0 + grid.ds_m * j0,
                   x_max_m=s0 + grid.ds_m * j1, y_min_m=d0 + grid.dd_m * r, y_max_m=d0 + grid.dd_m * (r + 1),
                   p_collision=p, cells=np.stack([r, j0], axis=1))


def _free_positions(model: OvertakingModel, s: float, v: float, dt_ahead: np.ndarray) -> np.ndarray:
    """Nominal (free-driving, full-throttle, straight) positions ``dt_ahead`` seconds ahead of state (s, v)."""
    return _free_ahead(model.free_time_s, model.free_s_m, model.free_speed_mps, s, v, dt_ahead)


def _free_ahead(t_tab: np.ndarray, s_tab: np.ndarray, v_tab: np.ndarray, s: float, v: float,
                dt_ahead: np.ndarray) -> np.ndarray:
    """Positions on the tabulated free-driving profile, shifted to start at speed ``v``; constant speed past it."""
    tau0 = float(np.interp(v, v_tab, t_tab))
    ahead = tau0 + dt_ahead
    base = np.interp(np.minimum(ahead, t_tab[-1]), t_tab, s_tab) + np.maximum(ahead - t_tab[-1], 0.0) * v_tab[-1]
    return s + base - float(np.interp(tau0, t_tab, s_tab))


@dataclass(frozen=True, slots=True)
class _Decision:
    lane: int
    kind: Literal["env", "pl", "rpl"]
    cause: str
    plan_end: str
    expected_cost: float
    check: CheckWitness
    rejected: CheckWitness | None
    result: QResult
    plan: _Plan


class _Planner:
    """One environment update of the planner: RAU -> local MDP -> plan -> feasibility check."""

    def __init__(self, model: OvertakingModel, rau: _Prediction) -> None:
        self.model, self.rau, self.cfg = model, rau, model.config
        cfg = self.cfg
        self.dt_c = cfg.preview_s / cfg.plan_columns
        self.n_check = round(cfg.preview_s / cfg.check_dt_s)
        self.rows = np.array(model.lane_rows)
        self.checker = FeasibilityChecker(p_threshold=0.0)      # R_h holds the cells at or above tau_p only
        self.risk = _risk_set(model, rau)
        self.t_rau = 0.0
        self.t_plan = 0.0

    def observe(self, rau: _Prediction, seconds: float) -> None:
        """Plan from now on with the prediction ``rau`` (an update's observation), made in ``seconds``."""
        t0 = time.perf_counter()
        self.rau = rau
        self.risk = _risk_set(self.model, rau)
        self.t_rau += seconds + time.perf_counter() - t0

    def lane_positions(self, ego: _Ego, i: int, man: _Manoeuvre, edges_t: np.ndarray) -> np.ndarray:
        """Where the ego would be at the column edges ``edges_t`` in each lane, shape (2, n + 1).

        The overtaking lane: free driving (full throttle). The ego lane: the closed loop of
        keeping (or returning to) it, the following law behind the bicycle included, so a lane
        blocked by the bicycle shows as ground lost.
        """
        cfg = self.cfg
        pos = np.empty((2, edges_t.size))
        t, s_now, v_now = float(ego.t[i]), float(ego.s[i]), float(ego.v[i])
        pos[1] = _free_positions(self.model, s_now, v_now, edges_t - t)
        keep = man if man.lane == 0 else _Manoeuvre(0, t, float(ego.d[i]))
        trial = _Ego(self.model, self.n_check, t, s_now, v_now, float(ego.d[i]), dt_s=cfg.check_dt_s)
        _drive(self.model, self.rau, trial, 0, self.n_check, keep)
        pos[0] = np.interp(edges_t, trial.t, trial.s)
        return pos

    def lane_map(self, ego: _Ego, i: int, man: _Manoeuvre) -> tuple[np.ndarray, np.ndarray]:
        """Conflict probability and safety codes of the (2, plan_columns) lane grid at one update.

        Column ``c`` of lane ``r`` is where the ego would be in that lane during the column's
        time interval (:meth:`lane_positions`). The goal (``tg``) is the last column of the lane
        that gets furthest along the road (the ego lane on a tie, within one cell), unless it
        is high risk or unsafe (then the other lane's, under the same rule).
        """
        cfg, grid, conflict = self.cfg, self.model.grid, self.rau.conflict
        n = cfg.plan_columns
        t = float(ego.t[i])
        edges_t = t + self.dt_c * np.arange(n + 1)
        pos = self.lane_positions(ego, i, man, edges_t)
        n_steps, _, n_s = conflict.shape
        rel = (edges_t - self.rau.t0_s) / cfg.prediction_dt_s       # in steps of the prediction
        k0 = np.clip(np.floor(rel[:-1] + _EPS).astype(int), 0, n_steps - 1)
        k1 = np.minimum(np.maximum(np.ceil(rel[1:] - _EPS).astype(int), k0 + 1), n_steps)
        j0 = np.clip(np.floor((pos[:, :-1] - grid.s_range_m[0]) / grid.ds_m).astype(int), 0, n_s - 1)
        j1 = np.clip(np.floor((pos[:, 1:] - grid.s_range_m[0]) / grid.ds_m).astype(int) + 1, j0 + 1, n_s)
        p = np.empty((2, n))
        for r in range(2):
            for c in range(n):
                p[r, c] = conflict[k0[c]:k1[c], self.rows[r], j0[r, c]:j1[r, c]].max()
        z = categorise(p, cfg.thresholds)
        order = (1, 0) if pos[1, -1] > pos[0, -1] + grid.ds_m else (0, 1)
        for r in order:
            if z[r, -1] in (SafetyState.SA.code, SafetyState.LR.code):
                z[r, -1] = SafetyState.TG.code
                break
        z[man.lane, 0] = SafetyState.CP.code
        return p, z

    def plan(self, ego: _Ego, i: int, man: _Manoeuvre) -> _Plan:
        """The trajectory the ego is asked to follow under a manoeuvre, from instant ``i``.

        The ego's planned closed loop (lateral manoeuvre, following law, ego model) is
        simulated every ``control_dt_s`` (the input period). A manoeuvre that stays in (or returns to) a lane covers
        the preview. A lane change out of the ego lane commits the ego to an overtaking, so
        its plan is the whole of it: out, then the overtaking lane at full throttle until
        its rear is past the bicycle's conservative front, then back, until back in lane (or
        the prediction ends). The plan is its speed profile and the lane change(s) as a
        lateral reference in ``s`` over the distance the profile covers during each.
        """
        cfg = self.cfg
        t = float(ego.t[i])
        overtaking = man.lane == 1 and abs(float(ego.d[i])) < LANE_WIDTH_M / 2.0
        end = self.rau.lead_time_s[-1] if overtaking else t + cfg.preview_s
        n = max(1, math.floor((end - t) / cfg.control_dt_s + _EPS))
        trial = _Ego(self.model, n, t, float(ego.s[i]), float(ego.v[i]), float(ego.d[i]))   # the input period
        moves = [] if t - man.start_s >= cfg.lane_change_s - _EPS else [man.start_s]
        if overtaking:
            n, back = _drive_overtaking(self.model, self.rau, trial, man)
            moves += [] if back is None else [back]
        else:
            _drive(self.model, self.rau, trial, 0, n, man)
        times, s_m, v = trial.t[:n + 1], trial.s[:n + 1], trial.v[:n + 1]
        v_floor = np.maximum(v, _PLANT.min_speed_mps)        # the lateral model's lowest speed (docs/paper-departures.md)
        if np.any(v_floor != v):
            s_m = s_m[0] + np.concatenate([[0.0], np.cumsum(0.5 * (v_floor[1:] + v_floor[:-1]) * np.diff(times))])
        profile = hybrid.LongitudinalProfile(times, s_m, v_floor)
        return _Plan(man, _lane_reference(man, moves, profile, cfg.lane_change_s), profile,
                     np.stack([s_m, trial.d[:n + 1]], axis=1))

    def check(self, ego: _Ego, i: int, plan: _Plan, vehicle: hybrid.VehicleState | None = None,
              risk: RiskSet | None = None) -> tuple[CheckWitness, FcuRecord]:
        """The FCU: the LQR-tracked ego along ``plan`` and its reach tube against the high-risk set, with FCL.

        From ``vehicle`` (default: the planned state at instant ``i``, on its lane centre
        line) the single-track vehicle tracks the plan's lateral reference along its speed
        profile (:func:`hybrid.simulate_tracking`), sampled every ``check_dt_s`` to the plan's
        end; the path of its centre is checked against :func:`_risk_set`
        (:class:`rapq_verify.fcu.FeasibilityChecker`, the FCU of Example 1), and so is its
        reach tube (:func:`_fcu_check`). Returns the witness (the first entry into R_h of the
        nominal run, else of the tube; the plan's start without one) and the FCU's record.
        """
        cfg = self.cfg
        t = float(ego.t[i])
        if vehicle is None:
            vehicle = hybrid.VehicleState(float(ego.s[i]), float(ego.d[i]), 0.0, 0.0, 0.0,
                                          max(float(ego.v[i]), _PLANT.min_speed_mps))
        record = _fcu_check(self.checker, plan.reference, plan.profile, vehicle, t, cfg.check_dt_s,
                            self.risk if risk is None else risk)
        w = record.decisive.witness
        if w is None:
            return CheckWitness(plan.manoeuvre.lane, 0.0, t, float(vehicle.x_m), float(vehicle.y_m)), record
        return CheckWitness(plan.manoeuvre.lane, w.p_collision, w.time_s, w.ego_xy_m[0], w.ego_xy_m[1]), record

    def decide(self, ego: _Ego, i: int, man: _Manoeuvre, vehicle: hybrid.VehicleState | None = None) -> _Decision:
        """RAU, MDP and plan; a plan whose tracked trajectory meets R_h is replanned to the other
        lane if that one is clear of it, or meets it later."""
        cfg = self.cfg
        t, lane = float(ego.t[i]), man.lane
        t0 = time.perf_counter()
        p, z = self.lane_map(ego, i, man)
        t1 = time.perf_counter()
        mdp = self.model.mdp.with_safety(z)
        result = solve(mdp, cfg.alpha, method=cfg.method)
        plan = plan_path(mdp, result, (lane, 0))
        wanted = plan.cells[1][0] if len(plan.cells) > 1 else lane
        kind: Literal["env", "pl", "rpl"] = "env"
        cause = f"keep lane {lane}: next-column conflict {p[lane, 1]:.3g}"
        if wanted != lane:
            kind = "pl"
            cause = f"change to lane {wanted}: next-column conflict {p[wanted, 1]:.3g} against {p[lane, 1]:.3g}"

        def candidate(to: int) -> _Plan:
            return self.plan(ego, i, man if to == lane else _Manoeuvre(to, t, float(ego.d[i])))

        chosen_plan = candidate(wanted)
        (chosen, fcu), rejected = self.check(ego, i, chosen_plan, vehicle), None
        if not fcu.feasible:
            other = candidate(1 - wanted)
            alternative, fcu_other = self.check(ego, i, other, vehicle)
            if fcu_other.feasible or alternative.time_s > chosen.time_s:      # clear, or meets R_h later
                kind, rejected = "rpl", chosen
                cause = (f"lane {wanted} meets R_h (p = {chosen.p_conflict:.3g} at t = {chosen.time_s:.2f} s, "
                         f"s = {chosen.s_m:.1f} m, d = {chosen.d_m:.2f} m); replanned to lane "
                         f"{alternative.lane} ({'clear' if fcu_other.feasible else f'meets R_h at t = {alternative.time_s:.2f} s'})")
                wanted, chosen, chosen_plan = alternative.lane, alternative, other
        self.t_rau += t1 - t0
        self.t_plan += time.perf_counter() - t1
        return _Decision(wanted, kind, cause, plan.end, plan.expected_cost, chosen, rejected, result, chosen_plan)


@dataclass(frozen=True, slots=True)
class _Env:
    """:math:`S_k` of Example 2's hybrid automaton: the time of the last environment update and the RAU's prediction."""

    time_s: float
    rau: _Prediction


def _run_planner(model: OvertakingModel, rau: _Prediction, traffic: RealisedTraffic | None = None,
                 ) -> tuple[_Ego, tuple[Event, ...], tuple[FcuRecord, ...], float, float]:
    """The planner's closed loop in the hybrid automaton (:class:`hybrid.HybridAutomaton`).

    Every ``tau_env_s`` the env transition updates the RAU; with ``traffic`` (an
    experiment) it observes the traffic and predicts from there
    (:func:`_observed_prediction`), otherwise the one prediction ``rau`` from the initial
    sets serves the whole run. The FCU then checks the current plan (LQR-tracked, FCL
    against R_h); an infeasible plan fires rpl: the safety mode holds the nearest lane and
    brakes at ``follow_decel_mps2`` for ``tau_env_s``. Otherwise pl (every ``tau_env_s``)
    makes a new plan (:meth:`_Planner.decide`); a lane change, once begun, is committed:
    the updates during it keep its plan. The vehicle flies each plan's speed profile
    while the LQR tracks its lateral reference.
    """
    cfg = model.config
    planner = _Planner(model, rau)
    events: list[Event] = []
    checks: list[FcuRecord] = []
    held: dict[str, object] = {"man": _Manoeuvre(0, -math.inf, 0.0), "plan": None, "decided_s": None}
    hold = hybrid.HoldLaneAndBrake(lane_centres_m=(0.0, LANE_WIDTH_M), decel_mps2=cfg.follow_decel_mps2,
                                   params=_PLANT)

    def environment_update(env: _Env, time_s: float) -> _Env:
        if traffic is None:
            return _Env(time_s, env.rau)
        t_obs = time.perf_counter()
        new = _observed_prediction(model, traffic, round(time_s / cfg.control_dt_s))
        planner.observe(new, time.perf_counter() - t_obs)
        return _Env(time_s, new)

    def plan(env: _Env, vehicle: hybrid.VehicleState) -> tuple[np.ndarray, hybrid.LateralReference,
                                                               hybrid.LongitudinalProfile]:
        t, man, current = env.time_s, held["man"], held["plan"]
        assert isinstance(man, _Manoeuvre)
        if isinstance(current, _Plan) and t >= cfg.horizon_s - _EPS:
            chosen = current                        # the transitions due at the run's end: no decision
        elif isinstance(current, _Plan) and t - man.start_s < cfg.lane_change_s - _EPS:
            events.append(Event(t, "env", f"lane change to lane {man.lane} in progress", man.lane))
            chosen = current
        else:
            ego = _Ego(model, 0, t, vehicle.x_m, vehicle.speed_mps, vehicle.y_m)
            dec = planner.decide(ego, 0, man, vehicle)
            chosen = dec.plan
            held["man"], held["decided_s"] = chosen.manoeuvre, t
            events.append(Event(t, dec.kind, dec.cause, chosen.manoeuvre.lane, dec.plan_end, dec.expected_cost,
                                dec.check, dec.rejected, dec.result.solver, dec.result.status,
                                dec.result.certificate))
        held["plan"] = chosen
        return chosen.waypoints_m, chosen.reference, chosen.profile

    def feasibility(env: _Env, vehicle: hybrid.VehicleState, plan_h: hybrid.Plan) -> hybrid.FeasibilityVerdict:
        assert plan_h.longitudinal is not None
        # a plan decided now is checked to its end (a change out: the whole overtaking); at the other
        # checks the FCU monitors the plan being flown over the preview (the paper's n tau_env)
        decided_now = held["decided_s"] == env.time_s and plan_h.created_s == env.time_s
        end = None if decided_now else env.time_s + cfg.preview_s
        record = dataclasses.replace(_fcu_check(planner.checker, plan_h.reference, plan_h.longitudinal, vehicle,
                                                env.time_s, cfg.check_dt_s, planner.risk, end),
                                     plan_created_s=plan_h.created_s)
        planner.t_plan += record.check_s
        checks.append(record)
        if record.feasible:
            return hybrid.FeasibilityVerdict(True)
        bad = record.decisive
        w = bad.witness
        assert w is not None                     # an infeasible result has its witness
        which = "tracked centre" if bad is record.nominal else "reach tube"
        return hybrid.FeasibilityVerdict(False, f"{which} meets R_h at t = {w.time_s:.2f} s, s = {w.ego_xy_m[0]:.1f} m, "
                                                f"d = {w.ego_xy_m[1]:.2f} m (p = {w.p_collision:.3g})")

    def safety_mode(env: _Env, vehicle: hybrid.VehicleState) -> hybrid.SafetyManoeuvre:
        manoeuvre = hold(env, vehicle)
        lane = int(vehicle.y_m >= LANE_WIDTH_M / 2.0)
        held["man"], held["plan"] = _Manoeuvre(lane, -math.inf, LANE_WIDTH_M * lane), None
        events.append(Event(env.time_s, "rpl", f"FCU: the plan meets R_h; safety mode: {manoeuvre.description}", lane))
        return manoeuvre

    automaton = hybrid.HybridAutomaton(
        planner=plan, feasibility=feasibility,
        timing=hybrid.AutomatonTiming(cfg.tau_env_s, cfg.tau_env_s, cfg.tau_env_s, cfg.control_dt_s),
        environment_update=environment_update, safety_mode=safety_mode, tracker=_TRACKER)
    if traffic is not None:
        t_obs = time.perf_counter()
        rau = _observed_prediction(model, traffic, 0)
        planner.observe(rau, time.perf_counter() - t_obs)
    fragment = automaton.simulate(_Env(0.0, rau), hybrid.VehicleState(0.0, 0.0, 0.0, 0.0, 0.0, cfg.ego_speed_mps),
                                  cfg.horizon_s)
    run = fragment.samples()
    ego = _Ego(model, cfg.n_control_steps)
    ego.s[:] = np.interp(ego.t, run.time_s, run.x_m)
    ego.d[:] = np.interp(ego.t, run.time_s, run.lateral[:, 0])
    ego.v[:] = np.interp(ego.t, run.time_s, run.speed_mps)
    return ego, tuple(events), tuple(checks), planner.t_rau, planner.t_plan


def _run_never(model: OvertakingModel, rau: _Prediction) -> _Ego:
    """Never overtake: the ego lane, following the bicycle at a safe gap."""
    ego = _Ego(model, model.config.n_control_steps)
    for i in range(model.config.n_control_steps):
        ego.step(i, _wanted_accel(model.config, ego.s[i], ego.v[i], float(ego.t[i]), rau), 0.0, 0.0)
    return ego


def _run_always(model: OvertakingModel) -> _Ego:
    """Althoff's fixed manoeuvre at full throttle; ``sigma`` is the arc length along his path."""
    cfg, path = model.config, model.overtaking_path
    ego = _Ego(model, cfg.n_control_steps)
    sigma, v = 0.0, cfg.ego_speed_mps
    for i in range(cfg.n_control_steps):
        sigma, v = _heun(model.ego_model, sigma, v, 1.0, float(path.radius_m(sigma)), cfg.control_dt_s)
        xy = path.point(sigma)
        ego.s[i + 1], ego.d[i + 1], ego.v[i + 1] = xy[1], EGO_LANE_X_M - xy[0], v
    return ego


def _evaluate(model: OvertakingModel, rau: _Prediction, ego: _Ego) -> reach.CollisionProbability:
    """Althoff-style collision probability of the ego's run per evaluation interval."""
    cfg, grid = model.config, model.grid
    per = round(cfg.prediction_dt_s / cfg.control_dt_s)
    n_int = cfg.n_intervals
    p_ego = np.zeros((cfg.n_prediction_steps, grid.n_d * grid.n_s))
    p_ego[:n_int] = grid.plan_occupancy(ego.s[:-1].reshape(n_int, per), ego.d[:-1].reshape(n_int, per))
    predictions = tuple(p for p in rau.predictions if p is not None)
    assert len(predictions) == len(rau.predictions)     # the prediction from the initial sets has everyone
    return reach.collision_probability(model.ego_regions, p_ego, predictions, maps=model.conflict_maps)


@dataclass(frozen=True, slots=True, eq=False)
class RealisedTraffic:
    """One seeded draw of the road users from their own continuous models: the traffic an
    experiment meets (arrays read-only).

    Each participant follows one of its path hypotheses, drawn by weight, from an initial
    state drawn uniformly in its initial box; its input is drawn uniformly in an input cell
    and held for ``prediction_dt_s``, and the next input cell is drawn from the driver's
    ``Gamma`` column at the continuous state (curve speed restriction included), as the
    Markov chains abstract it; its lateral offset is drawn once, by strip weight.

    Attributes
    ----------
    seed : int
    names, hypotheses : tuple of str
        Participant names and the path hypothesis each follows.
    times_s : ndarray, shape (n_t,)
        The control instants of the run.
    s_m, v_mps : ndarray, shape (n_participants, n_t)
        Position along its path [m] and speed [m/s].
    x_m, y_m, heading_rad : ndarray, shape (n_participants, n_t)
        Body centre [m] and heading [rad] in the world frame.
    present : ndarray of bool, shape (n_participants, n_t)
        False once the participant has left the partition's position range (gone).
    half_length_m, half_width_m : ndarray, shape (n_participants,)
    """

    seed: int
    names: tuple[str, ...]
    hypotheses: tuple[str, ...]
    times_s: np.ndarray
    s_m: np.ndarray
    v_mps: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    present: np.ndarray
    half_length_m: np.ndarray
    half_width_m: np.ndarray

    def __post_init__(self) -> None:
        for name in ("times_s", "s_m", "v_mps", "x_m", "y_m", "heading_rad", "present", "half_length_m",
                     "half_width_m"):
            arr = np.array(getattr(self, name), copy=True)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)


def realise_traffic(model: OvertakingModel, seed: int) -> RealisedTraffic:
    """Draw the traffic of one experiment (:class:`RealisedTraffic`) from ``seed``."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError("seed", seed, "an integer seed >= 0")
    cfg, st = model.config, model.settings
    per = round(cfg.prediction_dt_s / cfg.control_dt_s)
    n_steps = cfg.n_intervals
    sub = cfg.prediction_dt_s * np.arange(per + 1) / per
    inputs, edges = st.inputs, st.inputs.edges
    lo, hi = st.partition.s_range_m
    rows: dict[str, list[np.ndarray]] = {k: [] for k in ("s", "v", "x", "y", "heading", "present")}
    names, hyps, half_l, half_w = [], [], [], []
    for index, p in enumerate(model.scenario.participants):
        rng = np.random.default_rng([seed, index])
        h = int(rng.choice(len(p.hypotheses), p=[hyp.p_weight for hyp in p.hypotheses]))
        path = p.hypotheses[h].path
        free, restricted = p.driver.free_and_restricted(inputs)
        s_all, v_all = np.empty(n_steps * per + 1), np.empty(n_steps * per + 1)
        s, v = rng.uniform(*p.initial_s_m), rng.uniform(*p.initial_v_mps)
        cell = int(rng.choice(inputs.n_u, p=p.input_distribution()))
        d_lo, d_hi = p.strips.bounds_m()
        strip = int(rng.choice(p.strips.n_strips, p=np.asarray(p.strips.p_strip)))
        d = rng.uniform(d_lo[strip], d_hi[strip])
        s_all[0], v_all[0] = s, v
        for k in range(n_steps):
            u = rng.uniform(edges[cell], edges[cell + 1])
            s_t, v_t = p.model.trajectory(s, v, u, sub)
            s_all[k * per + 1:(k + 1) * per + 1], v_all[k * per + 1:(k + 1) * per + 1] = s_t[1:], v_t[1:]
            s, v = float(s_t[-1]), float(v_t[-1])
            p_r = float(p.driver.p_restricted(path, np.array([s]), np.array([v]))[0])
            column = (1.0 - p_r) * free[:, cell] + p_r * restricted[:, cell]
            cell = int(rng.choice(inputs.n_u, p=column / column.sum()))
        xy, heading = path.pose(s_all)
        rows["s"].append(s_all)
        rows["v"].append(v_all)
        rows["x"].append(xy[:, 0] - d * np.sin(heading))
        rows["y"].append(xy[:, 1] + d * np.cos(heading))
        rows["heading"].append(heading)
        rows["present"].append(np.logical_and.accumulate((s_all >= lo) & (s_all < hi)))
        names.append(p.name)
        hyps.append(p.hypotheses[h].name)
        half_l.append(0.5 * p.body.length_m)
        half_w.append(0.5 * p.body.width_m)
    times = cfg.control_dt_s * np.arange(n_steps * per + 1)
    return RealisedTraffic(seed, tuple(names), tuple(hyps), times, np.array(rows["s"]), np.array(rows["v"]),
                           np.array(rows["x"]), np.array(rows["y"]), np.array(rows["heading"]),
                           np.array(rows["present"]), np.array(half_l), np.array(half_w))


def _divergence_m(participant: reach.Participant) -> float:
    """Arc length from which the participant's path hypotheses part (``inf`` for one path):
    an observation beyond it reveals the path."""
    if len(participant.hypotheses) < 2:
        return math.inf
    s = np.arange(0.0, ROAD_LENGTH_M, 0.25)
    points = np.stack([h.path.pose(s)[0] for h in participant.hypotheses])
    apart = np.nonzero(np.ptp(points, axis=0).max(axis=1) > 0.05)[0]
    return float(s[apart[0]]) if apart.size else math.inf


def _observed_prediction(model: OvertakingModel, traffic: RealisedTraffic, i: int) -> _Prediction:
    """The RAU at control instant ``i`` of an experiment: every present participant observed
    (position and speed along its path: the chain's initial set is its state cell; its path
    once the hypotheses have parted), and predicted from there to the end of the run's
    prediction window by the same Markov chains; a participant gone contributes nothing."""
    cfg = model.config
    t = float(traffic.times_s[i])
    n_steps = max(1, math.ceil((cfg.horizon_s + cfg.preview_s - t) / cfg.prediction_dt_s - _EPS))
    settings = dataclasses.replace(model.settings, n_steps=n_steps)
    (s_lo, s_hi), (v_lo, v_hi) = settings.partition.s_range_m, settings.partition.v_range_mps
    observed: list[reach.Participant | None] = []
    for j, p in enumerate(model.scenario.participants):
        if not traffic.present[j, i]:
            observed.append(None)
            continue
        s = min(max(float(traffic.s_m[j, i]), s_lo + 1e-6), s_hi - 1e-6)
        v = min(max(float(traffic.v_mps[j, i]), v_lo + 1e-6), v_hi - 1e-6)
        hyps = p.hypotheses
        if s >= model.divergence_m[j]:
            hyps = tuple(dataclasses.replace(h, p_weight=float(h.name == traffic.hypotheses[j])) for h in hyps)
        observed.append(dataclasses.replace(p, hypotheses=hyps, initial_s_m=(s - 1e-6, s + 1e-6),
                                            initial_v_mps=(v - 1e-6, v + 1e-6)))
    return _predict(model, tuple(observed), settings, t)


@dataclass(frozen=True, slots=True, eq=False)
class ExperimentRun:
    """The planner in one experiment: the realised traffic, observed at every update (arrays read-only).

    Attributes
    ----------
    seed : int
    traffic : RealisedTraffic
    times_s, s_m, d_m, speed_mps : ndarray, shape (n_control_steps + 1,)
        The ego's run: time, progress along its lane, lateral offset (left positive), speed.
    events : tuple of Event
        The planner's updates.
    collision_s : float or None
        First control instant at which the ego's body overlaps a road user's (None: none).
    collided_with : str or None
        That road user.
    overtakes : bool
        Left its lane (centre past the lane boundary), back in it at ``horizon_s``
        (:func:`back_in_lane`: its body inside the ego lane), and its rear then ahead of the
        realised bicycle's front.
    progress_m : float
        ``s`` at ``horizon_s``.
    timings_s : Mapping[str, float]
        ``"rau"`` (observation and prediction), ``"plan"``, ``"total"``.
    fcu : tuple of rapq_verify.pipeline.FcuRecord
        The feasibility checks of the hybrid automaton's env and pl transitions.
    """

    seed: int
    traffic: RealisedTraffic
    times_s: np.ndarray
    s_m: np.ndarray
    d_m: np.ndarray
    speed_mps: np.ndarray
    events: tuple[Event, ...]
    collision_s: float | None
    collided_with: str | None
    overtakes: bool
    progress_m: float
    timings_s: Mapping[str, float]
    fcu: tuple[FcuRecord, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "fcu", tuple(self.fcu))
        for name in ("times_s", "s_m", "d_m", "speed_mps"):
            arr = np.array(getattr(self, name), dtype=float, copy=True)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "timings_s", MappingProxyType(dict(self.timings_s)))


def back_in_lane(d_m: float, config: OvertakingConfig) -> bool:
    """Whether an ego at lateral offset ``d_m`` [m] has its body inside the ego lane,
    ``|d| <= (lane width - ego width) / 2`` (0.75 m by default): the end of an overtaking.
    The LQR-tracked ego settles onto the centre line asymptotically, so "back" is a body
    inside its lane, not a centre on the line."""
    return abs(float(d_m)) <= 0.5 * (LANE_WIDTH_M - config.ego_width_m) + _EPS


def run_experiment(model: OvertakingModel, seed: int) -> ExperimentRun:
    """One experiment: the planner's closed loop against the traffic :func:`realise_traffic`
    draws from ``seed``, which the RAU observes at every environment update."""
    if not isinstance(model, OvertakingModel):
        raise ConfigError("model", model, "an OvertakingModel from build_overtaking")
    cfg = model.config
    t0 = time.perf_counter()
    traffic = realise_traffic(model, seed)
    ego, events, checks, t_rau, t_plan = _run_planner(model, _rau_predict(model), traffic)
    heading = np.pi / 2.0 + np.arctan2(np.gradient(ego.d, ego.t), np.maximum(ego.v, 1e-9))
    half = (0.5 * cfg.ego_length_m, 0.5 * cfg.ego_width_m)
    hit = np.array([reach.rectangles_overlap(EGO_LANE_X_M - ego.d, ego.s, heading, half, traffic.x_m[j],
                                             traffic.y_m[j], traffic.heading_rad[j],
                                             (traffic.half_length_m[j], traffic.half_width_m[j]))
                    & traffic.present[j] for j in range(len(traffic.names))])
    first = np.nonzero(hit.any(axis=0))[0]
    collision_s = float(ego.t[first[0]]) if first.size else None
    with_whom = traffic.names[int(np.argmax(hit[:, first[0]]))] if first.size else None
    bicycle = traffic.names.index(model.scenario.bicycle.name)
    front = float(traffic.s_m[bicycle, -1]) + float(traffic.half_length_m[bicycle])
    overtakes = bool(np.any(ego.d > LANE_WIDTH_M / 2.0) and back_in_lane(float(ego.d[-1]), cfg)
                     and float(ego.s[-1]) - 0.5 * cfg.ego_length_m >= front)
    return ExperimentRun(seed=seed, traffic=traffic, times_s=ego.t, s_m=ego.s, d_m=ego.d, speed_mps=ego.v,
                         events=events, collision_s=collision_s, collided_with=with_whom, overtakes=overtakes,
                         progress_m=float(ego.s[-1]), fcu=checks,
                         timings_s={"rau": t_rau, "plan": t_plan, "total": time.perf_counter() - t0})


def run_experiments(model: OvertakingModel, seeds: range | tuple[int, ...]) -> tuple[ExperimentRun, ...]:
    """:func:`run_experiment` for every seed (the paper's figure has ten)."""
    return tuple(run_experiment(model, int(seed)) for seed in seeds)


def run_overtaking(model: OvertakingModel, seeds: range | tuple[int, ...] = ()) -> OvertakingResult:
    """Run Example 2: the planner in the hybrid automaton and both baselines on one prediction
    from the initial sets (Althoff's comparison), then the planner's experiments against the
    realised traffic of each of ``seeds`` (:func:`run_experiment`).

    Deterministic in ``model`` and ``seeds``; returns data only (timings are wall-clock
    measurements).
    """
    if not isinstance(model, OvertakingModel):
        raise ConfigError("model", model, "an OvertakingModel from build_overtaking")
    seeds = tuple(seeds)
    for seed in seeds:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ConfigError("seeds", seeds, "integer seeds >= 0")
    cfg = model.config
    n_int = cfg.n_intervals
    t_start = time.perf_counter()
    rau = _rau_predict(model)
    t_predict = time.perf_counter() - t_start
    t0 = time.perf_counter()
    planner, events, checks, t_rau, t_plan = _run_planner(model, rau)
    t_planner = time.perf_counter() - t0
    egos: dict[str, tuple[_Ego, float]] = {"planner": (planner, t_planner)}
    t1 = time.perf_counter()
    egos["always_overtake"] = (_run_always(model), time.perf_counter() - t1)
    t2 = time.perf_counter()
    egos["never_overtake"] = (_run_never(model, rau), time.perf_counter() - t2)
    t_baselines = time.perf_counter() - t1
    runs: dict[str, PolicyRun] = {}
    t_eval_all = 0.0
    for name in POLICIES:
        ego, t_sim = egos[name]
        t_e = time.perf_counter()
        col = _evaluate(model, rau, ego)
        t_eval = time.perf_counter() - t_e
        t_eval_all += t_eval
        runs[name] = PolicyRun(policy=name, times_s=ego.t, s_m=ego.s, d_m=ego.d, speed_mps=ego.v,
                               p_collision=col.p_collision[:, :n_int], p_collision_sum=col.p_collision_sum[:n_int],
                               progress_m=float(ego.s[-1]), timings_s={"simulate": t_sim, "evaluate": t_eval},
                               fcu=checks if name == "planner" else ())
    total = time.perf_counter() - t_start
    experiments = run_experiments(model, seeds)
    starts = cfg.prediction_dt_s * np.arange(n_int)
    timings = {"rau": t_predict + t_rau, "plan": t_plan, "planner_total": t_predict + t_planner,
               "baselines": t_baselines, "evaluate": t_eval_all, "total": total}
    return OvertakingResult(config=cfg, interval_start_s=starts, interval_end_s=starts + cfg.prediction_dt_s,
                            participants=tuple(p.name for p in model.scenario.participants), runs=runs,
                            events=events, grid=model.grid, conflict=rau.conflict, timings_s=timings,
                            experiments=experiments,
                            matrices=tuple((p.name, chains[0].matrices.provenance)
                                           for p, chains in zip(model.scenario.participants, model.chains, strict=True)))
