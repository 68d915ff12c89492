"""Collision probability with the ego represented by its own footprint along a trajectory.

The ego is an oriented rectangle (:class:`reach.Body`) whose centre and heading follow a
given trajectory ``(t, x, y, heading)`` (:class:`EgoTrajectory`), not path-grid cells. At
the instants ``t_i = i T / n_substeps`` of the prediction (those of ``Phi([0, T])`` and of the
Monte Carlo reference), a participant at arc length ``s`` and lateral offset ``d`` of its
path collides when its body (oriented along the path) and the ego's footprint overlap with
positive area (separating-axis test). Two quantities per time point and per interval:

``estimate``
    From the Markov chain: the state distribution at each instant
    (:func:`reach.transitions.build_instant_matrices` applied to the chain's state at
    ``t_k``), times the share of colliding (position, lateral) sample points of each
    position cell and strip. It converges to Monte Carlo as the abstraction refines.
``upper_bound``
    From a :class:`reach.bound.ReachTube` (sound weighted boxes) and a conservative contact
    table: a position bin and strip count when a body anywhere in them can meet the
    footprint (the body at the bin and strip centre, enlarged by the largest distance any
    of its points moves over the bin and strip, see :func:`contact_table`). It is never
    below the true probability.

The interval value is the probability at a uniformly chosen instant of the interval's
``n_substeps + 1`` instants, as for ``Phi([0, T])``; the interval sum is the sum over the
horizon's intervals.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy import special

from reach._validate import check_count
from reach.bound import ROUNDING_SLACK, ReachTube
from reach.errors import ReachConfigError
from reach.models import Body
from reach.montecarlo import simulated_trajectories
from reach.path import Path
from reach.prediction import Participant, ParticipantChain, PredictionSettings
from reach.transitions import build_instant_matrices

__all__ = [
    "EgoTrajectory",
    "rectangles_overlap",
    "prediction_instants_s",
    "contact_table",
    "collision_estimate",
    "collision_upper_bound",
    "FootprintCollision",
    "footprint_collision",
    "MonteCarloCollision",
    "monte_carlo_collision",
]


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class EgoTrajectory:
    """The ego's footprint along a trajectory: centre and heading over time, linearly interpolated.

    Parameters
    ----------
    times_s : array_like, shape (n,)
        Increasing times [s], n >= 2.
    x_m, y_m : array_like, shape (n,)
        Centre of the footprint [m].
    heading_rad : array_like, shape (n,)
        Heading [rad] (interpolated as given: pass an unwrapped sequence).
    body : Body
        The ego's rectangle.
    """

    times_s: NDArray[np.float64]
    x_m: NDArray[np.float64]
    y_m: NDArray[np.float64]
    heading_rad: NDArray[np.float64]
    body: Body

    def __post_init__(self) -> None:
        t = np.array(self.times_s, dtype=float)
        if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0.0):
            raise ReachConfigError("times_s", self.times_s, "at least two finite increasing times [s]")
        for name in ("x_m", "y_m", "heading_rad"):
            a = np.array(getattr(self, name), dtype=float)
            if a.shape != t.shape or not np.all(np.isfinite(a)):
                raise ReachConfigError(name, a.shape, f"{t.size} finite values (one per time)")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        t.setflags(write=False)
        object.__setattr__(self, "times_s", t)
        if not isinstance(self.body, Body):
            raise ReachConfigError("body", self.body, "a Body")

    @classmethod
    def along_path(cls, path: Path, times_s: ArrayLike, s_m: ArrayLike, body: Body, d_m: ArrayLike = 0.0) -> "EgoTrajectory":
        """The footprint on ``path`` at arc lengths ``s_m`` (offset ``d_m``), heading along the path."""
        s = np.asarray(s_m, dtype=float)
        xy = path.point(s, np.broadcast_to(np.asarray(d_m, dtype=float), s.shape))
        return cls(np.asarray(times_s, dtype=float), xy[:, 0], xy[:, 1], path.pose(s)[1], body)

    def pose_at(self, t_s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Centre ``x``, ``y`` [m] and heading [rad] at times ``t_s`` (must lie in the trajectory's span)."""
        t = np.asarray(t_s, dtype=float)
        if np.any(t < self.times_s[0] - 1e-9) or np.any(t > self.times_s[-1] + 1e-9):
            raise ReachConfigError("t_s", (float(t.min()), float(t.max())),
                                   f"times within the trajectory [{self.times_s[0]:g}, {self.times_s[-1]:g}] s")
        return (np.interp(t, self.times_s, self.x_m), np.interp(t, self.times_s, self.y_m),
                np.interp(t, self.times_s, self.heading_rad))


def rectangles_overlap(
    ax: ArrayLike, ay: ArrayLike, ah: ArrayLike, a_half: tuple[ArrayLike, ArrayLike],
    bx: ArrayLike, by: ArrayLike, bh: ArrayLike, b_half: tuple[ArrayLike, ArrayLike],
) -> NDArray[np.bool_]:
    """Positive-area overlap of oriented rectangles (separating-axis theorem), broadcast.

    Rectangle ``a`` has centre ``(ax, ay)``, heading ``ah`` and half extents
    ``a_half = (half_length, half_width)``; likewise ``b``. Rectangles that only touch do
    not overlap.

    Parameters
    ----------
    ax, ay, ah : array_like
        Centre [m] and heading [rad] of rectangle ``a``.
    a_half : (array_like, array_like)
        Half length and half width of ``a`` [m].
    bx, by, bh, b_half : array_like
        The same for rectangle ``b``.
    """
    dx = np.asarray(bx, dtype=float) - np.asarray(ax, dtype=float)
    dy = np.asarray(by, dtype=float) - np.asarray(ay, dtype=float)
    ca, sa = np.cos(ah), np.sin(ah)
    cb, sb = np.cos(bh), np.sin(bh)
    al, aw = (np.asarray(x, dtype=float) for x in a_half)
    bl, bw = (np.asarray(x, dtype=float) for x in b_half)
    cos_d = np.abs(ca * cb + sa * sb)  # |u_a . u_b| = |v_a . v_b|
    sin_d = np.abs(ca * sb - sa * cb)  # |u_a . v_b| = |v_a . u_b|
    sep = np.abs(dx * ca + dy * sa) >= al + bl * cos_d + bw * sin_d
    sep |= np.abs(-dx * sa + dy * ca) >= aw + bl * sin_d + bw * cos_d
    sep |= np.abs(dx * cb + dy * sb) >= bl + al * cos_d + aw * sin_d
    sep |= np.abs(-dx * sb + dy * cb) >= bw + al * sin_d + aw * cos_d
    return ~sep


def prediction_instants_s(settings: PredictionSettings) -> NDArray[np.float64]:
    """The instants ``i T / n_substeps``, ``i = 0 .. n_steps * n_substeps`` [s]."""
    return settings.dt_s * np.arange(settings.n_steps * settings.n_substeps + 1) / settings.n_substeps


def _interval_means(per_instant: NDArray[np.float64], settings: PredictionSettings) -> NDArray[np.float64]:
    """Mean over each interval's ``n_substeps + 1`` instants: (..., n_instants) -> (..., n_steps)."""
    n = settings.n_substeps
    idx = np.arange(settings.n_steps)[:, None] * n + np.arange(n + 1)[None, :]
    return per_instant[..., idx].mean(axis=-1)


def _time_points(per_instant: NDArray[np.float64], settings: PredictionSettings) -> NDArray[np.float64]:
    return per_instant[..., :: settings.n_substeps]


def _hits(
    participant: Participant, path: Path, ego: EgoTrajectory, times: NDArray[np.float64],
    s_m: NDArray[np.float64], d_m: NDArray[np.float64], margin_m: NDArray[np.float64] | float,
) -> NDArray[np.bool_]:
    """Overlap of the participant's body (enlarged by ``margin_m``) at ``(s, d)`` with the ego at ``times``.

    ``s_m``, ``d_m`` and ``margin_m`` broadcast to a common shape ``P``; returns (n_times,) + ``P``.
    """
    s, d, margin = np.broadcast_arrays(s_m, d_m, np.asarray(margin_m, dtype=float))
    xy = path.point(s, d)
    heading = path.pose(s)[1]
    ex, ey, eh = ego.pose_at(times)
    out = np.zeros((times.size,) + s.shape, dtype=bool)
    body = participant.body
    half_l, half_w = 0.5 * body.length_m + margin, 0.5 * body.width_m + margin
    reach_m = ego.body.half_diagonal_m + np.hypot(half_l, half_w)
    for i in range(times.size):
        near = np.hypot(xy[..., 0] - ex[i], xy[..., 1] - ey[i]) < reach_m
        if np.any(near):
            out[i][near] = rectangles_overlap(
                ex[i], ey[i], eh[i], (0.5 * ego.body.length_m, 0.5 * ego.body.width_m),
                xy[near][:, 0], xy[near][:, 1], heading[near], (half_l[near], half_w[near]),
            )
    return out


def contact_table(tube: ReachTube, path: Path, ego: EgoTrajectory) -> NDArray[np.bool_]:
    """Conservative contact table of one path: ``hits[i, b, k]`` at instant ``i``, position bin ``b``, sub-strip ``k``.

    The sub-strips are those of :meth:`reach.ReachTube.lateral_cells`. The body at the
    centre ``(s_c, d_c)`` of the bin and sub-strip, heading along the path,
    enlarged on every side by

    .. math:: e = \\tfrac{h_s}{2}\\,(1 + (|d|_{max} + r_{body})\\, \\kappa_{max}) + \\tfrac{h_d}{2},

    (plus :data:`reach.bound.ROUNDING_SLACK` metres for the rounding of the tube's positions)
    contains the body at every ``(s, d)`` of the bin and strip: the centre moves at most
    ``|s - s_c| (1 + |d| kappa) + |d - d_c|`` and the heading turns at most
    ``kappa |s - s_c|`` (``kappa`` the path's largest heading rate, ``r_body`` its half
    diagonal), so every body point stays within ``e`` of its position at the centre.

    Parameters
    ----------
    tube : ReachTube
        Gives the position bins, the participant (body, strips) and the instants.
    path : Path
        One of the participant's paths.
    ego : EgoTrajectory
        The ego's footprint over time.
    """
    edges = tube.bin_edges_m
    h_s = float(edges[1] - edges[0])
    d_lo, d_hi, _ = tube.lateral_cells()
    h_d = d_hi - d_lo
    d_max = np.maximum(np.abs(d_lo), np.abs(d_hi))
    kappa = path.max_heading_rate_1pm
    margin = 0.5 * h_s * (1.0 + (d_max + tube.participant.body.half_diagonal_m) * kappa) + 0.5 * h_d + ROUNDING_SLACK
    s_c = 0.5 * (edges[:-1] + edges[1:])
    times = prediction_instants_s(tube.settings)
    return _hits(tube.participant, path, ego, times, s_c[:, None], (0.5 * (d_lo + d_hi))[None, :], margin[None, :])


def collision_upper_bound(tube: ReachTube, ego: EgoTrajectory) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Sound upper bound of the collision probability: (per time point, per interval).

    Parameters
    ----------
    tube : ReachTube
        Sound weighted boxes of the participant (:func:`reach.reach_tube`).
    ego : EgoTrajectory
        The ego's footprint over time (covering the prediction horizon).

    Returns
    -------
    time : ndarray, shape (n_steps + 1,)
    interval : ndarray, shape (n_steps,)
    """
    hits = tuple(contact_table(tube, h.path, ego) for h in tube.participant.hypotheses)
    per_instant = tube.bound(hits)
    return _time_points(per_instant, tube.settings), _interval_means(per_instant, tube.settings)


def _estimate_fractions(
    participant: Participant, path: Path, settings: PredictionSettings, ego: EgoTrajectory, n_lateral: int = 3
) -> NDArray[np.float64]:
    """Share of colliding sample points per instant and position cell, strips weighted: (n_instants, n_s)."""
    part = settings.partition
    n_along = max(3, int(np.ceil(part.ds_m / 0.25)))
    s = part.s_edges_m[:-1, None] + part.ds_m * (np.arange(n_along) + 0.5)[None, :] / n_along  # (n_s, n_along)
    d_lo, d_hi = participant.strips.bounds_m()
    d = d_lo[:, None] + (d_hi - d_lo)[:, None] * (np.arange(n_lateral) + 0.5)[None, :] / n_lateral  # (n_k, n_lat)
    hits = _hits(participant, path, ego, prediction_instants_s(settings), s[:, :, None, None], d[None, None], 0.0)
    share = hits.mean(axis=(2, 4))  # (n_instants, n_s, n_k)
    return share @ np.asarray(participant.strips.p_strip)


def collision_estimate(
    participant: Participant, settings: PredictionSettings, chains: Sequence[ParticipantChain], ego: EgoTrajectory,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Markov-chain estimate of the collision probability: (per time point, per interval).

    The chain's state at every ``t_k`` is mapped to each instant ``t_k + j T / n_substeps``
    by the simulated instant matrices (same spec as the chain's matrices).

    Parameters
    ----------
    participant : Participant
    settings : PredictionSettings
    chains : sequence of ParticipantChain
        From :func:`reach.build_participant_chains`, one per hypothesis.
    ego : EgoTrajectory
        The ego's footprint over time.
    """
    if len(chains) != len(participant.hypotheses):
        raise ReachConfigError("chains", len(chains), f"{len(participant.hypotheses)} chains (one per hypothesis)")
    spec = chains[0].matrices.spec
    instants = build_instant_matrices(replace(spec, method="simulation"))
    n_sub, n_steps = settings.n_substeps, settings.n_steps
    part = settings.partition
    n, n_u = part.n_cells + 1, settings.inputs.n_u
    stacked = sp.csr_array(sp.vstack([sp.hstack(instants[j], format="csc") for j in range(1, n_sub + 1)], format="csr"))
    total = np.zeros(n_steps * n_sub + 1)
    p0 = participant.initial_distribution(settings)
    for h, c in zip(participant.hypotheses, chains, strict=True):
        prop = c.chain.propagate(p0, n_steps, settings.prune_below)
        frac = _estimate_fractions(participant, h.path, settings, ego)  # (n_instants, n_s)
        inst = (stacked @ prop.p_time[:-1].T).T.reshape(n_steps, n_sub, n)  # instants j = 1..n_sub of each step
        pos = part.position_marginal(inst).reshape(n_steps * n_sub, part.n_s)
        per = np.empty(n_steps * n_sub + 1)
        per[0] = part.position_marginal(prop.p_time[0].reshape(n_u, n).sum(axis=0)) @ frac[0]
        per[1:] = np.einsum("is,is->i", pos, frac[1:])
        total += h.p_weight * per
    total = np.clip(total, 0.0, 1.0)
    return _time_points(total, settings), _interval_means(total, settings)


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class FootprintCollision:
    """Collision probabilities of the ego footprint with each participant: estimate and sound upper bound.

    Attributes
    ----------
    participants : tuple of str
    estimate_time, upper_bound_time : ndarray, shape (n_participants, n_steps + 1)
        At the time points ``t_k``.
    estimate, upper_bound : ndarray, shape (n_participants, n_steps)
        Per interval ``[t_k, t_{k+1}]`` (uniformly chosen instant).
    """

    participants: tuple[str, ...]
    estimate_time: NDArray[np.float64]
    upper_bound_time: NDArray[np.float64]
    estimate: NDArray[np.float64]
    upper_bound: NDArray[np.float64]

    @property
    def estimate_sum(self) -> NDArray[np.float64]:
        """Interval sum per participant of the estimate."""
        return self.estimate.sum(axis=1)

    @property
    def upper_bound_sum(self) -> NDArray[np.float64]:
        """Interval sum per participant of the upper bound."""
        return self.upper_bound.sum(axis=1)


def footprint_collision(
    participants: Sequence[Participant], settings: PredictionSettings, chains: Sequence[Sequence[ParticipantChain]],
    tubes: Sequence[ReachTube], ego: EgoTrajectory,
) -> FootprintCollision:
    """Estimate (chains) and upper bound (tubes) of the ego footprint's collision probability per participant.

    Parameters
    ----------
    participants : sequence of Participant
    settings : PredictionSettings
    chains : sequence of sequence of ParticipantChain
        Per participant, from :func:`reach.build_participant_chains`.
    tubes : sequence of ReachTube
        Per participant, from :func:`reach.reach_tube`.
    ego : EgoTrajectory
    """
    if not (len(participants) == len(chains) == len(tubes)):
        raise ReachConfigError("chains, tubes", (len(chains), len(tubes)), f"{len(participants)} of each (one per participant)")
    rows = []
    for p, ch, tube in zip(participants, chains, tubes, strict=True):
        if tube.participant is not p and tube.participant.name != p.name:
            raise ReachConfigError("tubes", tube.participant.name, f"the tube of {p.name!r}")
        rows.append(collision_estimate(p, settings, ch, ego) + collision_upper_bound(tube, ego))
    est_t, est_i, ub_t, ub_i = (np.array([r[k] for r in rows]) for k in (0, 1, 2, 3))
    for a in (est_t, est_i, ub_t, ub_i):
        a.setflags(write=False)
    return FootprintCollision(tuple(p.name for p in participants), est_t, ub_t, est_i, ub_i)


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class MonteCarloCollision:
    """Monte Carlo reference of the footprint collision probability.

    Attributes
    ----------
    per_instant : ndarray, shape (n_instants,)
        Share of samples colliding at each instant.
    interval : ndarray, shape (n_steps,)
        Mean over samples of the share of an interval's instants at which the sample collides.
    interval_std : ndarray, shape (n_steps,)
        Sample standard deviation of that per-sample share.
    n_samples : int
    seed : int
    """

    per_instant: NDArray[np.float64]
    interval: NDArray[np.float64]
    interval_std: NDArray[np.float64]
    n_samples: int
    seed: int

    def interval_upper_confidence(self, level: float = 0.999) -> NDArray[np.float64]:
        """One-sided upper confidence limit of each interval probability (normal approximation).

        The per-interval value is a mean of per-sample values in [0, 1]; the limit is
        ``mean + z_level * std / sqrt(n)`` (0 for an interval without any hit).
        """
        z = float(np.sqrt(2.0) * special.erfinv(2.0 * level - 1.0))
        return np.clip(self.interval + z * self.interval_std / np.sqrt(self.n_samples), 0.0, 1.0)


def monte_carlo_collision(
    participant: Participant, settings: PredictionSettings, ego: EgoTrajectory, n_samples: int, seed: int
) -> MonteCarloCollision:
    """Simulate the participant (:func:`reach.montecarlo.simulated_trajectories`) and test its body against the footprint.

    Each sample keeps one lateral offset, drawn from the strips (strip by ``p_strip``, then
    uniform in the strip); a sample that has left the partition's position range does not
    collide.

    Parameters
    ----------
    participant : Participant
    settings : PredictionSettings
    ego : EgoTrajectory
    n_samples : int
        Number of trajectories.
    seed : int
        Seed of the simulation (the lateral offsets use a generator derived from it).
    """
    n_samples = check_count("n_samples", n_samples)
    rng_d = np.random.default_rng([int(seed), 1])
    d_lo, d_hi = participant.strips.bounds_m()
    n_sub = settings.n_substeps
    times = prediction_instants_s(settings)
    per_sample = np.zeros((n_samples, times.size), dtype=bool)
    row = 0
    for h, k, s_t, _, gone in simulated_trajectories(participant, settings, n_samples, seed):
        if k < 0:
            continue
        m = s_t.shape[1]
        if k == 0:
            strip = rng_d.choice(participant.strips.n_strips, size=m, p=np.asarray(participant.strips.p_strip))
            d = rng_d.uniform(d_lo[strip], d_hi[strip])
            rows = slice(row, row + m)
            row += m
        hit = np.zeros_like(gone)
        for j in range(n_sub + 1):
            t_i = k * n_sub + j
            live = ~gone[j]
            if np.any(live):
                hit_j = _hits(participant, h.path, ego, times[t_i : t_i + 1], s_t[j, live], d[live], 0.0)[0]
                hit[j, live] = hit_j
        per_sample[rows, k * n_sub : (k + 1) * n_sub + 1] |= hit.T
    idx = np.arange(settings.n_steps)[:, None] * n_sub + np.arange(n_sub + 1)[None, :]
    share = per_sample[:, idx].mean(axis=2)  # (n_samples, n_steps)
    return MonteCarloCollision(per_sample.mean(axis=0), share.mean(axis=0), share.std(axis=0, ddof=1),
                               n_samples, int(seed))
