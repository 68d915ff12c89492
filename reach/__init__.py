"""reach: Markov-chain stochastic reachability of traffic participants.

Occupancy prediction of road users in the style of Althoff, Stursberg and Buss (2009),
"Model-based probabilistic collision detection in autonomous driving". Depends on numpy
and scipy only; never imports :mod:`hybrid` or :mod:`rapq_verify`.

Pipeline
--------
Offline, per road-user type (matrices cached as npz) and per participant and grid
(geometry-only occupancy maps); online, per preview update, one sparse mat-vec per step
and path hypothesis. This example is executed by the test suite:

>>> import numpy as np
>>> from reach import *
>>> scene = t_intersection(p_turn_right=0.5, p_turn_left=0.5)
>>> settings = PredictionSettings()                       # 40 x 10 cells, 6 inputs, 18 x 0.5 s
>>> spec = settings.transition_spec(scene.side_car.model)
>>> matrices = build_transition_matrices(spec)            # or cached_transition_matrices(spec, cache_dir=...)
>>> chains = build_participant_chains(scene.side_car, settings, matrices)   # + driver Gamma per path
>>> grid = RoadGrid.highway()                             # or scene.ego_grid, a PathGrid along the ego path
>>> omap = occupancy_map(scene.side_car, settings, grid.regions())
>>> ego_regions = scene.ego_grid.body_regions(scene.ego_body)
>>> cmap = occupancy_map(scene.side_car, settings, ego_regions)
>>> prediction = predict(scene.side_car, settings, chains)                   # online
>>> occupancy(prediction, grid, occupancy_map=omap).as_grids().shape
(18, 11, 39)
>>> s_plan = 16.0 * 0.1 * np.arange(18 * 5).reshape(18, 5)  # ego at 16 m/s along its path
>>> p_ego = scene.ego_grid.plan_occupancy(s_plan)
>>> risk = collision_probability(ego_regions, p_ego, [prediction], maps=[cmap])
>>> risk.p_collision.shape, bool(0.0 <= risk.p_collision.min() <= risk.p_collision.max() <= 1.0)
((1, 18), True)

Interface for the risk assessment unit
--------------------------------------
- :func:`occupancy` returns an :class:`Occupancy` whose ``p_cell[k, g]`` is the
  probability that the participant occupies cell ``g`` of the given grid in the time
  interval ``[t_k, t_{k+1}]``, ``t_k = k * settings.dt_s``, ``k = 0 .. n_steps - 1``:
  the probability, at a uniformly chosen instant of the interval (the chain's
  ``Phi([0, T])``), of being in a (position cell, lateral strip) whose swept body meets
  ``g``; path hypotheses are weighted and summed. Cells are flat-indexed
  ``row * n_cols + col`` with rows lateral; ``Occupancy.as_grids()`` gives
  ``(n_steps,) + grid.shape``, e.g. ``(18, 11, 39)`` for :meth:`RoadGrid.highway`
  (2 m x 3.5 m cells) or ``(18, 3, 50)`` for the T-intersection's ego :class:`PathGrid`.
- :func:`collision_probability` takes the regions the ego body sweeps in each ego cell
  (``RoadGrid.body_regions`` / ``PathGrid.body_regions``) and the ego's planned
  probability per cell and interval (``p_ego``, shape ``(n_steps, n_ego_cells)``, one-hot
  rows for a deterministic plan) and returns per participant and interval the
  collision probability ``sum_{e,o} p_ego(e) I(e, o) p_other(o)`` with the precomputed
  intersection indicator ``I`` of the two bodies, and the sum over participants.

Every probability returned lies in [0, 1]; mass is conserved: per hypothesis,
``p_state_time[k].sum()`` (incl. the absorbing outside cell) plus the pruned mass of the
previous steps equals 1.

Modules
-------
markov       MarkovChain (column-stochastic, propagation, pruning, stationary and absorption oracles)
path         Path (polyline with curvature), Line, Arc
partition    StatePartition (s, v cells + outside), InputPartition, LateralStrips
models       AlthoffLongitudinalModel (car, bicycle), Example2EgoModel (friction circle), Body
driver       DriverModel (input chain Gamma, priorities, curve speed limits)
transitions  TransitionSpec, build/cache of Phi(T) and Phi([0, T]) (simulation, over-approximation)
geometry     Regions, intersection_indicator, swept_regions, RoadGrid, PathGrid
prediction   Participant, PathHypothesis, PredictionSettings, build_participant_chains, predict
occupancy    position_regions, OccupancyMap / occupancy_map, occupancy, collision_probability
montecarlo   simulate_monte_carlo (the independent reference), simulated_trajectories, l1_disagreement
bound        ReachTube / reach_tube: sound weighted boxes (upper bounds of occupancy and collision)
footprint    EgoTrajectory (the ego's own rectangle over time), collision estimate and upper bound, Monte Carlo reference
quantities   CollisionQuantities / collision_quantities: the named estimate and sound upper bound per interval, with their kind
scenarios    t_intersection (bicycle ahead, side-road car with two weighted path hypotheses)
"""

from reach.bound import HypothesisTube, ReachTube, TubeSettings, reach_tube
from reach.driver import DriverModel
from reach.footprint import (
    EgoTrajectory,
    FootprintCollision,
    MonteCarloCollision,
    collision_estimate,
    collision_upper_bound,
    contact_table,
    footprint_collision,
    monte_carlo_collision,
    prediction_instants_s,
    rectangles_overlap,
)
from reach.errors import ReachConfigError, ReachError
from reach.geometry import PathGrid, Regions, RoadGrid, intersection_indicator, swept_regions
from reach.markov import MarkovChain, Propagation, as_column_stochastic
from reach.montecarlo import l1_disagreement, simulate_monte_carlo, simulated_trajectories
from reach.models import AlthoffLongitudinalModel, Body, Example2EgoModel, LongitudinalModel
from reach.partition import InputPartition, LateralStrips, StatePartition
from reach.path import Arc, Line, Path
from reach.quantities import (
    ESTIMATE_KIND,
    ESTIMATE_TOLERANCE,
    UPPER_BOUND_KIND,
    CollisionQuantities,
    IntervalQuantity,
    collision_quantities,
)
from reach.occupancy import (
    CollisionProbability,
    Occupancy,
    OccupancyMap,
    collision_probability,
    occupancy,
    occupancy_map,
    position_regions,
)
from reach.prediction import (
    HypothesisPrediction,
    Participant,
    ParticipantChain,
    PathHypothesis,
    Prediction,
    PredictionSettings,
    build_participant_chains,
    combined_chain,
    predict,
)
from reach.scenarios import TIntersection, ego_overtaking_path, t_intersection
from reach.transitions import (
    CacheRecord,
    cached_transition_matrices_with_record,
    content_digest,
    input_digest,
    TransitionMatrices,
    TransitionSpec,
    build_instant_matrices,
    build_transition_matrices,
    cache_key,
    cached_transition_matrices,
    default_cache_dir,
    load_transition_matrices,
    save_transition_matrices,
)

__all__ = [
    "AlthoffLongitudinalModel",
    "Arc",
    "Body",
    "CacheRecord",
    "CollisionProbability",
    "CollisionQuantities",
    "DriverModel",
    "ESTIMATE_KIND",
    "ESTIMATE_TOLERANCE",
    "EgoTrajectory",
    "Example2EgoModel",
    "FootprintCollision",
    "HypothesisPrediction",
    "HypothesisTube",
    "InputPartition",
    "IntervalQuantity",
    "LateralStrips",
    "Line",
    "LongitudinalModel",
    "MarkovChain",
    "MonteCarloCollision",
    "Occupancy",
    "OccupancyMap",
    "Participant",
    "ParticipantChain",
    "Path",
    "PathGrid",
    "PathHypothesis",
    "Prediction",
    "PredictionSettings",
    "Propagation",
    "ReachConfigError",
    "ReachError",
    "ReachTube",
    "Regions",
    "RoadGrid",
    "StatePartition",
    "TIntersection",
    "TransitionMatrices",
    "TransitionSpec",
    "TubeSettings",
    "UPPER_BOUND_KIND",
    "as_column_stochastic",
    "build_instant_matrices",
    "build_participant_chains",
    "build_transition_matrices",
    "cache_key",
    "cached_transition_matrices",
    "cached_transition_matrices_with_record",
    "collision_estimate",
    "collision_probability",
    "collision_quantities",
    "collision_upper_bound",
    "combined_chain",
    "contact_table",
    "content_digest",
    "default_cache_dir",
    "ego_overtaking_path",
    "footprint_collision",
    "input_digest",
    "intersection_indicator",
    "l1_disagreement",
    "load_transition_matrices",
    "monte_carlo_collision",
    "occupancy",
    "occupancy_map",
    "position_regions",
    "predict",
    "prediction_instants_s",
    "reach_tube",
    "rectangles_overlap",
    "save_transition_matrices",
    "simulate_monte_carlo",
    "simulated_trajectories",
    "swept_regions",
    "t_intersection",
]
