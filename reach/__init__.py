"""reach: Markov-chain stochastic reachability of traffic participants.

Occupancy prediction of road users in the style of Althoff, Stursberg and Buss (2009),
"Model-based probabilistic collision detection in autonomous driving". Depends on numpy
and scipy only; never imports :mod:`hybrid` or :mod:`rapq_verify`.

Pipeline
--------
Offline (per road-user type; cached as npz)::

    spec = TransitionSpec(AlthoffLongitudinalModel.car(), StatePartition(), InputPartition(), dt_s=0.5)
    matrices = cached_transition_matrices(spec, cache_dir=...)     # Phi^a(T), Phi^a([0, T])
    chains = build_participant_chains(participant, settings, matrices)  # + driver Gamma per path

Online (per preview update; one sparse mat-vec per step and hypothesis)::

    prediction = predict(participant, settings, chains)
    occ = occupancy(prediction, RoadGrid.highway(), occupancy_map=omap)   # or a PathGrid along the ego path
    col = collision_probability(grid.body_regions(ego_body), p_ego, [prediction, ...], maps=[cmap, ...])

with the geometry-only maps built once per participant and grid:
``omap = occupancy_map(participant, settings, grid.regions())`` and
``cmap = occupancy_map(participant, settings, grid.body_regions(ego_body))`` (both
optional: built on the fly when omitted).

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
montecarlo   simulate_monte_carlo (the independent reference), l1_disagreement
scenarios    t_intersection (bicycle ahead, side-road car with two weighted path hypotheses)
"""

from reach.driver import DriverModel
from reach.errors import ReachConfigError, ReachError
from reach.geometry import PathGrid, Regions, RoadGrid, intersection_indicator, swept_regions
from reach.markov import MarkovChain, Propagation, as_column_stochastic
from reach.montecarlo import l1_disagreement, simulate_monte_carlo
from reach.models import AlthoffLongitudinalModel, Body, Example2EgoModel, LongitudinalModel
from reach.partition import InputPartition, LateralStrips, StatePartition
from reach.path import Arc, Line, Path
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
    TransitionMatrices,
    TransitionSpec,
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
    "CollisionProbability",
    "DriverModel",
    "Example2EgoModel",
    "HypothesisPrediction",
    "InputPartition",
    "LateralStrips",
    "Line",
    "LongitudinalModel",
    "MarkovChain",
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
    "Regions",
    "RoadGrid",
    "StatePartition",
    "TIntersection",
    "TransitionMatrices",
    "TransitionSpec",
    "as_column_stochastic",
    "build_participant_chains",
    "build_transition_matrices",
    "cache_key",
    "cached_transition_matrices",
    "collision_probability",
    "combined_chain",
    "default_cache_dir",
    "ego_overtaking_path",
    "intersection_indicator",
    "l1_disagreement",
    "load_transition_matrices",
    "occupancy",
    "occupancy_map",
    "position_regions",
    "predict",
    "save_transition_matrices",
    "simulate_monte_carlo",
    "swept_regions",
    "t_intersection",
]
