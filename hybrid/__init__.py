"""hybrid: vehicle dynamics, LQR tracking, reach tubes and the env/pl/rpl hybrid automaton.

May import :mod:`reach`; never imports :mod:`rapq_verify`. Pure maths: nothing here prints,
plots or writes files; every model, setting and result is an immutable dataclass.

Modules
-------
:mod:`hybrid.vehicle`
    Single-track lateral model of eq. (46) (:class:`SingleTrackParams`, Table II defaults,
    :func:`single_track_matrices`), Example 1's :math:`X = X_0 + v t`, Example 2's
    longitudinal model with its friction circle (:class:`Example2Longitudinal`).
:mod:`hybrid.lqr`
    :func:`lqr_gain` (``control.lqr`` behind checks of the problem) and the
    :class:`LateralTracker` with Q = diag(3, 1, 1, 1), R = 1 on
    e = [Y - Y_p, Psi, alpha_T, Psi_dot].
:mod:`hybrid.reference`
    :func:`reference_from_waypoints`: planner waypoints -> smooth :class:`LateralReference`
    within a lateral-acceleration limit.
:mod:`hybrid.simulate`
    :func:`simulate_tracking` (and :func:`simulate_tracking_batch`): the LQR-tracked
    closed loop on the saturated plant (steering lock, friction circles), exact
    discretisation of the linear loop wherever no limit is active; at constant speed, braking,
    or along a plan's :class:`LongitudinalProfile`.
:mod:`hybrid.manoeuvre`
    :func:`lane_change_reference` (the lane-change profile), :func:`lane_change_columns`
    (its length in grid columns) and :func:`measure_outcomes` (measured end-row
    probabilities of the straight action and the lane change).
:mod:`hybrid.zonotope`, :mod:`hybrid.tube`
    :class:`Zonotope` and :func:`reach_tube`, the exact sampled-data reach tube of the
    tracked vehicle under bounded initial states and disturbances.
:mod:`hybrid.safety`
    Safety-mode controllers; default :class:`HoldLaneAndBrake`.
:mod:`hybrid.automaton`
    :class:`HybridAutomaton` (Section IV) and its closed execution fragments.

Interface for the end-to-end pipeline
-------------------------------------
Build ``HybridAutomaton(planner, feasibility, timing, environment_update, agent_update,
safety_mode)`` from plain callables and call ``.simulate(env0, vehicle0, horizon_s)``:

- ``planner(env_state, vehicle) -> array (N, 2)``: waypoints ``(x_m, y_m)`` over the plan
  horizon, ``x`` strictly increasing; turned into a reference within ``accel_fraction * mu g``.
- ``feasibility(env_state, vehicle, plan) -> bool | FeasibilityVerdict``: the FCU; sets
  Delta (``False`` -> Delta = +). Called at every env transition while tracking and on every
  new plan. ``plan.reference`` plus :func:`reach_tube` gives the set to check against R_h.
- ``environment_update(env_state, time_s) -> env_state`` (En) and
  ``agent_update(env_state, vehicle) -> env_state`` (AE), called at every env transition.
- ``safety_mode(env_state, vehicle) -> SafetyManoeuvre`` (SM), flown for tau_safe after rpl.

``env_state`` is opaque here: whatever the pipeline uses for S_k (e.g. its local MDP).
The result, an :class:`ExecutionFragment`, lists every transition with time, label, cause
and pre/post hybrid state, and every trajectory piece with time-stamped vehicle states.
"""

from hybrid.automaton import (
    AutomatonTiming,
    Delta,
    Event,
    ExecutionFragment,
    FeasibilityVerdict,
    HybridAutomaton,
    HybridState,
    Label,
    Mode,
    Plan,
    TrajectoryPiece,
    transition_table,
)
from hybrid.lqr import LateralTracker, LQRWeights, lqr_gain
from hybrid.manoeuvre import (
    ActionOutcome,
    body_offset_m,
    ManoeuvreOutcomes,
    ManoeuvreSpec,
    lane_change_columns,
    lane_change_sweep,
    lane_change_reference,
    measure_outcomes,
)
from hybrid.reference import LateralReference, reference_from_waypoints
from hybrid.safety import HoldLaneAndBrake, SafetyManoeuvre
from hybrid.simulate import (
    LongitudinalProfile, TrackingBatch, TrackingTrajectory, simulate_tracking, simulate_tracking_batch,
)
from hybrid.tube import ReachTube, TubeHull, reach_tube, reach_tube_hull
from hybrid.vehicle import (
    EGO_LENGTH_M,
    EGO_WIDTH_M,
    TABLE_II_INITIAL_STATE,
    ConstantSpeedLongitudinal,
    Example2Longitudinal,
    SingleTrackParams,
    VehicleState,
    single_track_forces,
    single_track_matrices,
)
from hybrid.zonotope import Zonotope

__all__ = [
    "AutomatonTiming", "Delta", "Event", "ExecutionFragment", "FeasibilityVerdict", "HybridAutomaton",
    "HybridState", "Label", "Mode", "Plan", "TrajectoryPiece", "transition_table",
    "LateralTracker", "LQRWeights", "lqr_gain",
    "LateralReference", "reference_from_waypoints",
    "HoldLaneAndBrake", "SafetyManoeuvre",
    "LongitudinalProfile", "TrackingTrajectory", "TrackingBatch", "simulate_tracking", "simulate_tracking_batch",
    "body_offset_m", "lane_change_reference", "lane_change_columns", "lane_change_sweep", "ManoeuvreSpec", "ActionOutcome", "ManoeuvreOutcomes",
    "measure_outcomes",
    "ReachTube", "reach_tube", "TubeHull", "reach_tube_hull",
    "EGO_LENGTH_M", "EGO_WIDTH_M", "TABLE_II_INITIAL_STATE", "ConstantSpeedLongitudinal", "Example2Longitudinal", "SingleTrackParams",
    "VehicleState", "single_track_matrices", "single_track_forces",
    "Zonotope",
]
