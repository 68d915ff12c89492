"""Occupancy of road cells and collision probability with the ego, from predictions.

Both are linear maps of a participant's position distribution. For a set of target
regions (grid cells, or the regions the ego body sweeps in its cells) and a path
hypothesis ``h`` the :class:`OccupancyMap` holds the sparse matrix

.. math::

    M_h[g, i_s] = \\sum_k p_{strip}(k)\\, \\mathbb{1}[R_h(i_s, k) \\cap G_g \\ne \\emptyset],

with ``R_h(i_s, k)`` the region swept by the participant's body with its centre in
position cell ``i_s`` and lateral strip ``k`` (:func:`position_regions`) and ``G_g`` the
target region. The occupancy probability of target ``g`` is then
``sum_h w_h (M_h p_h)[g]`` with ``p_h`` the position marginal of the prediction; the maps
depend only on geometry, so they can be built once (offline) and reused at every
preview update.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from reach.errors import ReachConfigError
from reach.geometry import PathGrid, Regions, RoadGrid, intersection_indicator, swept_regions
from reach.path import Path
from reach.prediction import Participant, Prediction, PredictionSettings

__all__ = [
    "position_regions",
    "OccupancyMap",
    "occupancy_map",
    "Occupancy",
    "occupancy",
    "CollisionProbability",
    "collision_probability",
]

Kind = Literal["time", "interval"]


def position_regions(participant: Participant, path: Path, settings: PredictionSettings) -> Regions:
    """Regions swept by the participant's body in every (position cell, strip) pair.

    Region ``i_s * n_strips + k`` encloses the body with its centre at arc length in
    position cell ``i_s`` and lateral deviation in strip ``k``.

    Parameters
    ----------
    participant : Participant
        Body and lateral strips.
    path : Path
        One of the participant's paths.
    settings : PredictionSettings
        Partition and ``region_boxes``.
    """
    part = settings.partition
    d_lo, d_hi = participant.strips.bounds_m()
    s_edges = part.s_edges_m
    n_k = participant.strips.n_strips
    return swept_regions(
        path,
        np.repeat(s_edges[:-1], n_k),
        np.repeat(s_edges[1:], n_k),
        np.tile(d_lo, part.n_s),
        np.tile(d_hi, part.n_s),
        body=participant.body,
        n_boxes=settings.region_boxes,
    )


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class OccupancyMap:
    """Precomputed linear maps from position distributions to target-region occupancy.

    Attributes
    ----------
    participant : str
        Participant name.
    settings : PredictionSettings
        Settings whose partition the maps use.
    n_regions : int
        Number of target regions.
    matrices : tuple of scipy.sparse.csr_array
        ``M_h`` of shape (n_regions, n_s), one per path hypothesis (module docstring).
    """

    participant: str
    settings: PredictionSettings
    n_regions: int
    matrices: tuple[sp.csr_array, ...]

    def apply(self, prediction: Prediction, kind: Kind = "interval") -> NDArray[np.float64]:
        """Occupancy probability of every target region: shape (n_times, n_regions), in [0, 1]."""
        if prediction.participant.name != self.participant or prediction.settings.partition != self.settings.partition:
            raise ReachConfigError("prediction", prediction.participant.name, f"a prediction of {self.participant!r} on the map's partition")
        if kind not in ("time", "interval"):
            raise ReachConfigError("kind", kind, "'time' or 'interval'")
        if len(prediction.hypotheses) != len(self.matrices):
            raise ReachConfigError("prediction.hypotheses", len(prediction.hypotheses), f"{len(self.matrices)} hypotheses")
        part = prediction.settings.partition
        total: NDArray[np.float64] | float = 0.0
        for h, m in zip(prediction.hypotheses, self.matrices, strict=True):
            p = h.p_state_time if kind == "time" else h.p_state_interval
            total = total + h.p_weight * (m @ part.position_marginal(p).T).T
        out = np.clip(np.asarray(total), 0.0, 1.0)
        out.setflags(write=False)
        return out


def occupancy_map(participant: Participant, settings: PredictionSettings, regions: Regions) -> OccupancyMap:
    """Build the :class:`OccupancyMap` of ``participant`` onto ``regions`` (offline).

    Parameters
    ----------
    participant : Participant
        Body, strips and path hypotheses.
    settings : PredictionSettings
        Partition (position cells) and boxes per region.
    regions : Regions
        Target regions: ``grid.regions()`` for occupancy, ``grid.body_regions(ego_body)``
        for collision probability.
    """
    if not isinstance(regions, Regions):
        raise ReachConfigError("regions", regions, "a Regions instance")
    n_s = settings.partition.n_s
    strips = np.asarray(participant.strips.p_strip)
    # (n_s * n_strips) -> n_s, weighting strip k by p_strip[k]
    collapse = sp.csr_array(np.kron(np.eye(n_s), strips[:, None]))
    mats = tuple(
        sp.csr_array(intersection_indicator(regions, position_regions(participant, h.path, settings)) @ collapse)
        for h in participant.hypotheses
    )
    return OccupancyMap(participant.name, settings, regions.n_regions, mats)


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class Occupancy:
    """Occupancy probability of grid cells by one participant, per time interval.

    Attributes
    ----------
    participant : str
        Participant name.
    grid_shape : (int, int)
        Shape of the grid (``RoadGrid.shape`` or ``PathGrid.shape``).
    p_cell : ndarray, shape (n_steps, n_grid_cells)
        ``p_cell[k, g] = sum_h w_h sum_{i_s} M_h[g, i_s] p_h([t_k, t_{k+1}])(i_s)``: the
        probability, at a uniformly chosen instant of ``[t_k, t_{k+1}]``, that the
        participant is in a (position cell, strip) whose swept body region meets grid cell
        ``g``; each in [0, 1]. Reshape a row to ``grid_shape`` for the 2-D picture. Rows do
        not sum to 1 (a body covers several cells).
    """

    participant: str
    grid_shape: tuple[int, int]
    p_cell: NDArray[np.float64]

    def as_grids(self) -> NDArray[np.float64]:
        """``p_cell`` reshaped to ``(n_steps,) + grid_shape``."""
        return self.p_cell.reshape((-1,) + self.grid_shape)


def occupancy(
    prediction: Prediction,
    grid: RoadGrid | PathGrid,
    kind: Kind = "interval",
    occupancy_map: OccupancyMap | None = None,
) -> Occupancy:
    """Occupancy of ``grid`` cells by the participant, summed over its weighted path hypotheses.

    Parameters
    ----------
    prediction : Prediction
        From :func:`reach.predict` or :func:`reach.simulate_monte_carlo`.
    grid : RoadGrid or PathGrid
        Target grid.
    kind : {"interval", "time"}
        Per time interval ``[t_k, t_{k+1}]`` (default, ``n_steps`` rows) or per time point.
    occupancy_map : OccupancyMap, optional
        Precomputed ``occupancy_map(participant, settings, grid.regions())``.
    """
    if not isinstance(grid, (RoadGrid, PathGrid)):
        raise ReachConfigError("grid", grid, "a RoadGrid or PathGrid")
    if occupancy_map is None:
        occupancy_map = _default_map(prediction, grid.regions())
    elif occupancy_map.n_regions != grid.shape[0] * grid.shape[1]:
        raise ReachConfigError("occupancy_map.n_regions", occupancy_map.n_regions, f"{grid.shape[0] * grid.shape[1]} grid cells")
    return Occupancy(prediction.participant.name, grid.shape, occupancy_map.apply(prediction, kind))


def _default_map(prediction: Prediction, regions: Regions) -> OccupancyMap:
    return occupancy_map(prediction.participant, prediction.settings, regions)


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class CollisionProbability:
    """Collision probability between the ego's planned occupancy and the participants.

    Attributes
    ----------
    participants : tuple of str
        Names, in the order of the rows of ``p_collision``.
    p_collision : ndarray, shape (n_participants, n_times)
        Per participant and time interval, in [0, 1].
    p_collision_sum : ndarray, shape (n_times,)
        Sum over participants (as in Althoff et al.; an upper bound of the probability of
        any collision when the participants' events overlap, equal when they are disjoint).
    """

    participants: tuple[str, ...]
    p_collision: NDArray[np.float64]
    p_collision_sum: NDArray[np.float64]


def collision_probability(
    ego_regions: Regions,
    p_ego: ArrayLike,
    predictions: Sequence[Prediction],
    kind: Kind = "interval",
    maps: Sequence[OccupancyMap] | None = None,
) -> CollisionProbability:
    """Collision probability per interval with a precomputed intersection indicator.

    .. math::

        P_c(k) = \\sum_h w_h \\sum_{e, (i_s, j)} p_{ego}(k, e)\\, I_h(e, (i_s, j))\\,
                 p_h(k, i_s)\\, p_{strip}(j),

    with ``I_h(e, o) = 1`` when the ego body anywhere in ego cell ``e`` can meet the
    participant's body anywhere in (position cell, strip) ``o``; the ego's and the
    participant's cells are independent, as in Althoff et al. (2009). Equivalently
    ``P_c(k) = sum_e p_ego(k, e) occ(k, e)`` with ``occ`` the participant's occupancy of
    the ego regions.

    Parameters
    ----------
    ego_regions : Regions
        Region swept by the ego's body in each ego cell (``RoadGrid.body_regions`` or
        ``PathGrid.body_regions``).
    p_ego : array_like, shape (n_times, n_ego_cells)
        Probability of the ego in each cell per interval (e.g. ``PathGrid.plan_occupancy``;
        one-hot rows for a deterministic plan held in one cell); rows sum to at most 1.
    predictions : sequence of Prediction
        One per participant, all with ``n_times`` rows of the chosen ``kind``.
    kind : {"interval", "time"}
    maps : sequence of OccupancyMap, optional
        Precomputed ``occupancy_map(participant, settings, ego_regions)`` per prediction.
    """
    p_e = np.asarray(p_ego, dtype=float)
    if p_e.ndim != 2 or p_e.shape[1] != ego_regions.n_regions:
        raise ReachConfigError("p_ego", p_e.shape, f"shape (n_steps, {ego_regions.n_regions})")
    if np.any(p_e < 0.0) or np.any(p_e > 1.0) or np.any(p_e.sum(axis=1) > 1.0 + 1e-9):
        raise ReachConfigError("p_ego", "entries", "probabilities in [0, 1] with rows summing to <= 1")
    if maps is not None and len(maps) != len(predictions):
        raise ReachConfigError("maps", len(maps), f"{len(predictions)} maps (one per prediction)")
    rows = []
    for i, pred in enumerate(predictions):
        n_t = pred.settings.n_steps + (1 if kind == "time" else 0)
        if p_e.shape[0] != n_t:
            raise ReachConfigError("p_ego", p_e.shape, f"{n_t} rows (one per {kind} of {pred.participant.name!r})")
        omap = _default_map(pred, ego_regions) if maps is None else maps[i]
        if omap.n_regions != ego_regions.n_regions:
            raise ReachConfigError("maps", omap.n_regions, f"maps onto {ego_regions.n_regions} ego regions")
        rows.append(np.clip(np.einsum("ke,ke->k", p_e, omap.apply(pred, kind)), 0.0, 1.0))
    p = np.array(rows).reshape(len(rows), -1)
    return CollisionProbability(tuple(pr.participant.name for pr in predictions), p, p.sum(axis=0))
