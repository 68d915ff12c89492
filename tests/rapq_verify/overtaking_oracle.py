"""An oracle for "a safe overtaking exists" in Example 2, independent of the planner.

For one variant of the paper's Example 2 (a side-road car's initial position along its
path and the weight of its right turn into the overtaking lane), the oracle searches
exhaustively over lane-change start times (and a few return gaps), judges every
candidate manoeuvre by Monte Carlo simulation of the road users' own stochastic models
and decides whether a manoeuvre exists whose collision probability stays at or below
``tau_p`` in every prediction interval of the run. It uses none of the planner, the RAU,
the local MDP or the Markov-chain occupancy: only the participants' models from
:mod:`reach` (dynamics, driver, lateral strips, paths, bodies) and the ego's model
(:class:`reach.Example2EgoModel`), simulated here.

Candidate manoeuvre (deterministic: the ego sees no realised traffic, as the planner)
--------------------------------------------------------------------------------------
The ego starts at ``s = 0``, ``d = 0`` with ``ego_speed_mps`` and is integrated with
Heun's method every ``control_dt_s`` under the paper's model with its friction circle
(:math:`\\sqrt{a_N^2 + a_T^2} \\le 5`, ``a_N`` the lateral acceleration of the lane
change). It has three phases:

1. ``t < t0``: in its lane behind the bicycle, the input is the largest of ``n_inputs``
   levels whose acceleration does not exceed the safe-speed following law (Gipps,
   ``follow_*`` settings of :class:`~rapq_verify.overtaking.OvertakingConfig`) behind the
   bicycle's conservative rear: the ``p_lead_quantile`` lower quantile of the Monte Carlo
   bicycle positions (sample set A) minus half its length; the leader's speed is the
   slope of that curve over each prediction interval. Free (full throttle) when the
   ego's front is not behind that rear.
2. From ``t0`` (a multiple of ``start_step_s`` in ``[0, latest_start_s]``): a cosine lane
   change of one lane width (3.5 m) over ``lane_change_s`` to the overtaking lane, the
   profile of ``rapq_verify.overtaking._lane_change`` (re-implemented), then the
   overtaking lane; full throttle throughout.
3. At the first control instant after the lane change out is complete at which the ego's
   rear is at least ``gap`` ahead of the bicycle's conservative front (the
   ``1 - p_lead_quantile`` upper quantile of its Monte Carlo positions plus half its
   length), the same cosine lane change back to ``d = 0``; full throttle.

A candidate is ``(t0, gap)`` with ``gap`` in ``return_gaps_m``; a negative gap starts the
return before the ego's rear is past the bicycle's front (the ego's body reaches the
bicycle's side of the lane only about 1.5 s into the 2.5 s lane change; Monte Carlo
judges whether that cut-in is safe). It **is an overtaking** when the lane change back
is complete at or before ``horizon_s`` and at ``horizon_s`` the ego's rear is ahead of
the bicycle's conservative front (ahead of the bicycle in at least ``1 -
p_lead_quantile`` of its Monte Carlo positions). Only overtakings are judged.

Participants (Monte Carlo of their own models)
----------------------------------------------
The continuous model that :mod:`reach`'s chains abstract, as in
:func:`reach.simulate_monte_carlo`: initial ``(s, v)`` uniform on the participant's box,
initial input cell from ``p_input0``, an input uniform in its cell held over each
``prediction_dt_s`` step (exact :meth:`~reach.AlthoffLongitudinalModel.trajectory`), the
next input cell from the driver's ``Gamma`` column at the continuous state. The lateral
offset from the path is drawn once per trajectory: a strip by the strip weights, then
uniform in the strip. A participant leaving the partition's position range is gone (as in
:func:`reach.simulate_monte_carlo`). The bodies are rectangles on the path's heading.

Collision probability
---------------------
A sample collides in interval ``k`` (``[k T, (k + 1) T]``, ``T = prediction_dt_s``,
closed) when the ego's body (a rectangle on its heading ``pi/2 + atan2(d', v)``) and some
participant's body overlap with positive area at one of the instants ``j control_dt_s``
in it (11 instants per 0.5 s interval). The estimate is the union over the participants
(the probability of any collision), which is at most Althoff's sum over participants.
This is the probability of a collision *at some time* in the interval, which is at least
the time-averaged one that :class:`reach.CollisionProbability` reports (an occupancy at
a uniformly chosen instant); the oracle is therefore on the strict side.

The side car's hypotheses are stratified: ``n_samples`` trajectories of each, paired with
the same bicycle trajectories, and ``p_k(w) = w p_k(right) + (1 - w) p_k(left)`` exactly
(the turn weight enters as a weight, not as a drawn choice). Each stratum's binomial
count gets a Wilson score interval at ``z`` (one-sided level ``Phi(-z)``, 0.13% for
``z = 3``); the bounds combine with the same weights (a union bound over the strata).

Decision (two independent sample sets A and B, each of its own seeded streams)
------------------------------------------------------------------------------
- ``"exists"``: some overtaking candidate has ``max_k upper_k <= tau_p`` on set A *and*
  on set B. A truly unsafe candidate (``p_k > tau_p`` in some ``k``) passes both with
  probability at most ``(2 Phi(-z))^2`` (7e-6 for ``z = 3``), so the search over a few
  hundred candidates keeps a false "exists" below ``C (2 Phi(-z))^2`` (0.3% for 457).
- ``"none"``: every overtaking candidate has ``max_k lower_k > tau_p`` on both sets (each
  is unsafe in some interval beyond the Monte Carlo error); also when no candidate is an
  overtaking at all. A false "none" needs a truly safe candidate to fail on both sets.
- ``"undecided"`` otherwise: a borderline case, some candidate's estimate within the
  Monte Carlo error of ``tau_p`` (or safe on one set only).

The best candidate is the one with the smallest largest upper bound on A (then the
smallest largest estimate on A, the earliest start, the largest gap), among the safe
candidates when there are any. The figures reported for it (per-interval estimates and
bounds) come from set B: for "none" and "undecided" it was chosen on A alone, so they are
unbiased; for "exists" it passed B, so they are conditional on that. ``tau_p`` is the
config's ``thresholds.tau_p`` (0.01 for Example 2).

Variants
--------
A variant is the side car's initial position (the centre of an interval of
``side_car_spread_m``, 10 m as the scenario's 30-40 m, along either of its paths; its
initial speed stays 10-12 m/s) and the turn weight ``w = p_turn_right`` (into the
overtaking lane; ``p_turn_left = 1 - w``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Iterable, Literal, Sequence

import numpy as np
from numpy.typing import NDArray

import reach
from rapq_verify.overtaking import EGO_LANE_X_M, LANE_WIDTH_M, OvertakingConfig, back_in_lane

__all__ = [
    "Decision",
    "OracleSettings",
    "ParticipantSamples",
    "EgoCandidates",
    "OracleVerdict",
    "OvertakingOracle",
    "example2_participants",
    "sample_participant",
    "ego_candidates",
    "rectangles_overlap",
    "collision_events",
    "wilson_bounds",
    "Counts",
    "estimate",
    "Decided",
    "decide",
    "judge_grid",
    "GRID_POSITIONS_M",
    "GRID_TURN_WEIGHTS",
]

Decision = Literal["exists", "none", "undecided"]
FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_EPS = 1e-9
DEFAULT_SIDE_CAR_SPREAD_M = 10.0
"""Width of the side car's initial position interval [m] (the scenario's ``(30, 40)``)."""
GRID_POSITIONS_M: tuple[float, ...] = tuple(15.0 + 20.0 * i for i in range(9))
"""The bench's side-car initial positions [m]: centres of 10 m intervals, 35 the scenario's 30-40 m."""
GRID_TURN_WEIGHTS: tuple[float, ...] = (0.0, 0.05, 0.1, 0.25, 0.5)
"""The bench's right-turn weights (``p_turn_right``)."""


@dataclass(frozen=True, slots=True)
class OracleSettings:
    """Search grid and Monte Carlo settings of the oracle.

    Parameters
    ----------
    n_samples : int
        Trajectories per sample set (A and B) and per side-car hypothesis; the bicycle
        has ``n_samples`` per set, paired with both hypotheses' trajectories.
    seed : int
        Seed of both sets: stream ``[seed, set, participant stream]`` of
        ``numpy.random.default_rng`` (set 0 = A, 1 = B; stream 0 bicycle, 1 + h side car
        on hypothesis ``h``).
    start_step_s : float
        Spacing of the lane-change start times ``t0`` [s] (rounded to a multiple of
        ``control_dt_s``).
    latest_start_s : float or None
        Largest ``t0`` [s]; default ``horizon_s - 2 lane_change_s`` (the latest start
        that can still be back in lane by the end of the run).
    return_gaps_m : tuple of float
        Gaps [m] between the ego's rear and the bicycle's conservative front at which the
        lane change back may start (searched).
    z : float
        Normal quantile of each one-sided Wilson bound.
    side_car_spread_m : float
        Width [m] of the side car's initial position interval, centred on the variant's
        position (0: a fixed initial position).
    """

    n_samples: int = 4000
    seed: int = 2026
    start_step_s: float = 0.05
    latest_start_s: float | None = None
    return_gaps_m: tuple[float, ...] = tuple(float(g) for g in range(-20, 5, 2))
    z: float = 3.0
    side_car_spread_m: float = DEFAULT_SIDE_CAR_SPREAD_M

    def __post_init__(self) -> None:
        if int(self.n_samples) != self.n_samples or self.n_samples < 1:
            raise ValueError(f"n_samples = {self.n_samples!r}: expected an integer >= 1")
        if not self.start_step_s > 0.0:
            raise ValueError(f"start_step_s = {self.start_step_s!r}: expected > 0")
        if not self.return_gaps_m or not all(math.isfinite(g) for g in self.return_gaps_m):
            raise ValueError(f"return_gaps_m = {self.return_gaps_m!r}: expected finite gaps")
        if not self.z > 0.0 or not self.side_car_spread_m >= 0.0:
            raise ValueError("z > 0 and side_car_spread_m >= 0 expected")
        object.__setattr__(self, "return_gaps_m", tuple(float(g) for g in self.return_gaps_m))


# --------------------------------------------------------------------------- participants


def example2_participants(config: OvertakingConfig, side_car_initial_s_m: tuple[float, float] = (30.0, 40.0),
                          side_car_initial_v_mps: tuple[float, float] | None = None,
                          ) -> tuple[reach.Participant, reach.Participant]:
    """The bicycle and the side-road car of :func:`reach.t_intersection` with the config's bodies.

    Parameters
    ----------
    config : OvertakingConfig
        Bodies [m] (the turn weights are applied by the oracle, not here).
    side_car_initial_s_m : (float, float)
        Initial position interval of the side car along its paths [m] (scenario: 30-40).
    side_car_initial_v_mps : (float, float), optional
        Initial speed interval [m/s] (scenario: 10-12).

    Returns
    -------
    (bicycle, side_car) : tuple of reach.Participant
    """
    base = reach.t_intersection(p_turn_right=0.5, p_turn_left=0.5)
    bicycle = dataclasses.replace(base.bicycle, body=reach.Body(config.bicycle_length_m, config.bicycle_width_m))
    car_v = base.side_car.initial_v_mps if side_car_initial_v_mps is None else side_car_initial_v_mps
    side_car = dataclasses.replace(base.side_car, body=reach.Body(config.car_length_m, config.car_width_m),
                                   initial_s_m=(float(side_car_initial_s_m[0]), float(side_car_initial_s_m[1])),
                                   initial_v_mps=(float(car_v[0]), float(car_v[1])))
    return bicycle, side_car


@dataclass(frozen=True, slots=True, eq=False)
class ParticipantSamples:
    """Monte Carlo trajectories of one participant on one path, at the instants ``times_s``.

    Attributes
    ----------
    name : str
        Participant name.
    times_s : ndarray, shape (n_t,)
    s_m : ndarray, shape (n_t, n)
        Position along the path [m].
    v_mps : ndarray, shape (n_t, n)
        Speed [m/s].
    d_m : ndarray, shape (n,)
        Lateral offset from the path (left positive) [m], constant per trajectory.
    x_m, y_m, heading_rad : ndarray, shape (n_t, n)
        Body centre [m] and heading [rad] in the world frame.
    present : ndarray of bool, shape (n_t, n)
        False once the trajectory has left the partition's position range (gone).
    half_length_m, half_width_m : float
        Half the body's extents [m].
    """

    name: str
    times_s: FloatArray
    s_m: FloatArray
    v_mps: FloatArray
    d_m: FloatArray
    x_m: FloatArray
    y_m: FloatArray
    heading_rad: FloatArray
    present: BoolArray
    half_length_m: float
    half_width_m: float

    @property
    def n(self) -> int:
        """Number of trajectories."""
        return int(self.s_m.shape[1])


def sample_participant(participant: reach.Participant, hypothesis: int, n: int, rng: np.random.Generator,
                       step_s: float, n_steps: int, substeps: int,
                       settings: reach.PredictionSettings | None = None) -> ParticipantSamples:
    """Simulate ``n`` trajectories of ``participant`` on one of its path hypotheses (vectorised).

    Parameters
    ----------
    participant : reach.Participant
    hypothesis : int
        Index into ``participant.hypotheses`` (the path followed; its weight is ignored).
    n : int
        Number of trajectories.
    rng : numpy.random.Generator
        Source of all randomness.
    step_s : float
        Input holding time [s] (the chain's step ``T``).
    n_steps : int
        Steps simulated; the run lasts ``n_steps * step_s``.
    substeps : int
        Instants per step at which the state is recorded (``step_s / substeps`` apart).
    settings : reach.PredictionSettings, optional
        Partition (position range: gone beyond it) and input cells; default cells with
        ``dt_s = step_s``.
    """
    if settings is None:
        settings = reach.PredictionSettings(dt_s=step_s, n_steps=n_steps)
    part, inputs, model, driver = settings.partition, settings.inputs, participant.model, participant.driver
    path = participant.hypotheses[hypothesis].path
    free, restricted = driver.free_and_restricted(inputs)
    u_edges = inputs.edges
    sub = step_s * np.arange(substeps + 1) / substeps
    n_t = n_steps * substeps + 1
    s_all = np.empty((n_t, n))
    v_all = np.empty((n_t, n))
    s = rng.uniform(*participant.initial_s_m, size=n)
    v = rng.uniform(*participant.initial_v_mps, size=n)
    alpha = rng.choice(inputs.n_u, size=n, p=participant.input_distribution())
    strips = participant.strips
    d_lo, d_hi = strips.bounds_m()
    k_strip = rng.choice(strips.n_strips, size=n, p=np.asarray(strips.p_strip))
    d = rng.uniform(d_lo[k_strip], d_hi[k_strip])
    s_all[0], v_all[0] = s, v
    for k in range(n_steps):
        u = rng.uniform(u_edges[alpha], u_edges[alpha + 1])
        s_t, v_t = model.trajectory(s, v, u, sub)
        s_all[k * substeps + 1:(k + 1) * substeps + 1] = s_t[1:]
        v_all[k * substeps + 1:(k + 1) * substeps + 1] = v_t[1:]
        s, v = s_t[-1], v_t[-1]
        p_r = driver.p_restricted(path, s, v)
        column = (1.0 - p_r)[:, None] * free[:, alpha].T + p_r[:, None] * restricted[:, alpha].T
        cum = np.cumsum(column, axis=1)
        draw = rng.random(n)[:, None] * cum[:, -1:]
        alpha = np.minimum((draw >= cum).sum(axis=1), inputs.n_u - 1)
    lo, hi = part.s_range_m
    inside = (s_all >= lo) & (s_all < hi)
    present = np.logical_and.accumulate(inside, axis=0)
    xy, heading = path.pose(s_all)
    x = xy[..., 0] - d[None, :] * np.sin(heading)
    y = xy[..., 1] + d[None, :] * np.cos(heading)
    return ParticipantSamples(participant.name, step_s * np.arange(n_t) / substeps, s_all, v_all, d, x, y, heading,
                              present, 0.5 * participant.body.length_m, 0.5 * participant.body.width_m)


# --------------------------------------------------------------------------- the ego's candidates


@dataclass(frozen=True, slots=True, eq=False)
class EgoCandidates:
    """The ego's candidate manoeuvres and their (deterministic) trajectories.

    Attributes
    ----------
    start_s : ndarray, shape (C,)
        Lane-change start time ``t0`` [s].
    gap_m : ndarray, shape (C,)
        Return gap [m].
    return_s : ndarray, shape (C,)
        Start of the lane change back [s] (``inf`` if it never starts).
    overtakes : ndarray of bool, shape (C,)
        Back in lane (lane change complete) at or before ``horizon_s`` and, at
        ``horizon_s``, the ego's rear ahead of the bicycle's conservative front.
    times_s : ndarray, shape (n_t,)
    s_m, d_m, speed_mps, d_rate_mps, a_lat_mps2, a_tan_mps2 : ndarray, shape (C, n_t)
        Progress, lateral offset (left positive), speed, lateral speed, lateral and
        tangential acceleration (at the instants; accelerations of the step that starts there).
    x_m, y_m, heading_rad : ndarray, shape (C, n_t)
        Body centre [m] and heading [rad] in the world frame.
    half_length_m, half_width_m : float
    """

    start_s: FloatArray
    gap_m: FloatArray
    return_s: FloatArray
    overtakes: BoolArray
    times_s: FloatArray
    s_m: FloatArray
    d_m: FloatArray
    speed_mps: FloatArray
    d_rate_mps: FloatArray
    a_lat_mps2: FloatArray
    a_tan_mps2: FloatArray
    x_m: FloatArray = field(repr=False)
    y_m: FloatArray = field(repr=False)
    heading_rad: FloatArray = field(repr=False)
    half_length_m: float = 0.0
    half_width_m: float = 0.0

    @property
    def n(self) -> int:
        """Number of candidates."""
        return int(self.start_s.size)

    def select(self, which: NDArray[np.bool_] | NDArray[np.int64]) -> "EgoCandidates":
        """The candidates ``which`` (a mask or indices)."""
        kw = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        for name in ("start_s", "gap_m", "return_s", "overtakes", "s_m", "d_m", "speed_mps", "d_rate_mps",
                     "a_lat_mps2", "a_tan_mps2", "x_m", "y_m", "heading_rad"):
            kw[name] = kw[name][which]
        return EgoCandidates(**kw)


def _cosine(tau: FloatArray, duration: float, width: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Cosine blend over ``duration`` from 0 to ``width``: offset, its rate and |acceleration| at ``tau``."""
    x = np.clip(tau / duration, 0.0, 1.0)
    inside = (x > 0.0) & (x < 1.0)
    d = width * 0.5 * (1.0 - np.cos(np.pi * x))
    rate = np.where(inside, width * 0.5 * (np.pi / duration) * np.sin(np.pi * x), 0.0)
    acc = np.where(inside, abs(width) * 0.5 * (np.pi / duration) ** 2 * np.abs(np.cos(np.pi * x)), 0.0)
    return d, rate, acc


def _lateral(t: float, start: FloatArray, back: FloatArray, duration: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Offset, lateral speed and |lateral acceleration| at time ``t`` of lane change out at ``start``, back at ``back``."""
    d_out, r_out, a_out = _cosine(t - start, duration, LANE_WIDTH_M)
    d_back, r_back, a_back = _cosine(t - back, duration, LANE_WIDTH_M)
    return d_out - d_back, r_out - r_back, a_out + a_back


def ego_candidates(config: OvertakingConfig, bicycle: ParticipantSamples, settings: OracleSettings = OracleSettings(),
                   start_s: Sequence[float] | None = None) -> EgoCandidates:
    """Simulate every candidate manoeuvre ``(t0, gap)`` (vectorised over candidates).

    Parameters
    ----------
    config : OvertakingConfig
        Ego model settings, following law, lane-change duration, horizon.
    bicycle : ParticipantSamples
        Monte Carlo bicycle trajectories at the control instants (set A): the quantiles
        the ego follows and clears.
    settings : OracleSettings
        Start-time grid and return gaps.
    start_s : sequence of float, optional
        Explicit start times [s] instead of the grid (multiples of ``control_dt_s``).
    """
    dt = config.control_dt_s
    n_ctrl = config.n_control_steps
    times = dt * np.arange(n_ctrl + 1)
    if bicycle.times_s.shape != times.shape or np.max(np.abs(bicycle.times_s - times)) > 1e-9:
        raise ValueError("bicycle samples must be recorded at the control instants")
    if start_s is None:
        latest = (config.horizon_s - 2.0 * config.lane_change_s if settings.latest_start_s is None
                  else settings.latest_start_s)
        step = max(1, round(settings.start_step_s / dt))
        starts = dt * np.arange(0, math.floor(latest / dt + _EPS) + 1, step)
    else:
        starts = np.asarray(start_s, dtype=float)
    gaps = np.asarray(settings.return_gaps_m, dtype=float)
    t0 = np.repeat(starts, gaps.size)
    gap = np.tile(gaps, starts.size)
    n_c = t0.size
    model = reach.Example2EgoModel()
    levels = np.linspace(-1.0, 1.0, config.n_inputs)
    half_l = 0.5 * config.ego_length_m
    q = config.p_lead_quantile
    bike_rear = np.quantile(bicycle.s_m, q, axis=1) - bicycle.half_length_m
    bike_front = np.quantile(bicycle.s_m, 1.0 - q, axis=1) + bicycle.half_length_m
    per = round(config.prediction_dt_s / dt)
    k_of = np.minimum(np.arange(n_ctrl + 1) // per, n_ctrl // per - 1)
    lead_speed = np.maximum((bike_rear[(k_of + 1) * per] - bike_rear[k_of * per]) / config.prediction_dt_s, 0.0)
    s = np.zeros((n_c, n_ctrl + 1))
    v = np.zeros((n_c, n_ctrl + 1))
    d = np.zeros((n_c, n_ctrl + 1))
    rate = np.zeros((n_c, n_ctrl + 1))
    a_lat = np.zeros((n_c, n_ctrl + 1))
    a_tan = np.zeros((n_c, n_ctrl + 1))
    v[:, 0] = config.ego_speed_mps
    back = np.full(n_c, np.inf)
    b, h, gap0, relax = config.follow_decel_mps2, config.follow_headway_s, config.follow_gap_m, config.follow_relax_s
    for i in range(n_ctrl + 1):
        t = times[i]
        # the return starts at the first instant after the lane change out at which the ego is clear
        ready = (t >= t0 + config.lane_change_s - _EPS) & np.isinf(back)
        clear = s[:, i] - half_l >= bike_front[i] + gap
        back = np.where(ready & clear, t, back)
        d[:, i], rate[:, i], a_lat[:, i] = _lateral(t, t0, back, config.lane_change_s)
        if i == n_ctrl:
            break
        si, vi = s[:, i], v[:, i]
        following = t < t0 - _EPS
        behind = si + half_l <= bike_rear[i]
        gap_now = bike_rear[i] - (si + half_l) - gap0
        v_safe = -b * h + np.sqrt(np.maximum(b * b * h * h + lead_speed[i] ** 2 + 2.0 * b * gap_now, 0.0))
        wanted = np.where(following & behind, (v_safe - vi) / relax, np.inf)
        with np.errstate(divide="ignore"):
            radius = np.where(a_lat[:, i] > 1e-12, vi * vi / np.maximum(a_lat[:, i], 1e-300), np.inf)
        acc = model.accel_mps2(vi[:, None], levels[None, :], radius[:, None])
        ok = acc <= wanted[:, None]
        j = np.where(ok.any(axis=1), config.n_inputs - 1 - np.argmax(ok[:, ::-1], axis=1), 0)
        u = levels[j]
        a1 = model.accel_mps2(vi, u, radius)
        v_pred = np.maximum(vi + a1 * dt, 0.0)
        a2 = model.accel_mps2(v_pred, u, radius)
        v_new = np.maximum(vi + 0.5 * (a1 + a2) * dt, 0.0)
        s[:, i + 1] = si + 0.5 * (vi + v_new) * dt
        v[:, i + 1] = v_new
        a_tan[:, i] = a1
    ahead = s[:, -1] - half_l >= bike_front[-1]
    overtakes = (back + config.lane_change_s <= config.horizon_s + _EPS) & ahead
    heading = np.pi / 2.0 + np.arctan2(rate, np.maximum(v, 1e-9))
    for arr in (s, v, d, rate, a_lat, a_tan, heading):
        arr.setflags(write=False)
    return EgoCandidates(start_s=t0, gap_m=gap, return_s=back, overtakes=overtakes, times_s=times.astype(np.float64), s_m=s, d_m=d,
                         speed_mps=v, d_rate_mps=rate, a_lat_mps2=a_lat, a_tan_mps2=a_tan,
                         x_m=EGO_LANE_X_M - d, y_m=s, heading_rad=heading, half_length_m=half_l,
                         half_width_m=0.5 * config.ego_width_m)


# --------------------------------------------------------------------------- geometry and events


def rectangles_overlap(x1: FloatArray, y1: FloatArray, th1: FloatArray, hl1: float, hw1: float,
                       x2: FloatArray, y2: FloatArray, th2: FloatArray, hl2: float, hw2: float) -> BoolArray:
    """Whether two oriented rectangles overlap with positive area (separating-axis test, broadcast).

    Rectangle ``i`` has centre ``(x_i, y_i)`` [m], heading ``th_i`` [rad] (of its length
    axis) and half extents ``hl_i`` (along) and ``hw_i`` (across) [m]. Touching
    rectangles do not overlap.
    """
    dx, dy = x2 - x1, y2 - y1
    c1, s1, c2, s2 = np.cos(th1), np.sin(th1), np.cos(th2), np.sin(th2)
    cr, sr = np.abs(c1 * c2 + s1 * s2), np.abs(s2 * c1 - c2 * s1)
    on_u1 = np.abs(dx * c1 + dy * s1) < hl1 + hl2 * cr + hw2 * sr
    on_v1 = np.abs(-dx * s1 + dy * c1) < hw1 + hl2 * sr + hw2 * cr
    on_u2 = np.abs(dx * c2 + dy * s2) < hl2 + hl1 * cr + hw1 * sr
    on_v2 = np.abs(-dx * s2 + dy * c2) < hw2 + hl1 * sr + hw1 * cr
    return on_u1 & on_v1 & on_u2 & on_v2


def collision_events(ego: EgoCandidates, other: ParticipantSamples, per_interval: int, n_intervals: int) -> BoolArray:
    """Which (candidate, trajectory) pairs collide in which interval.

    Parameters
    ----------
    ego : EgoCandidates
    other : ParticipantSamples
        At the same instants as the ego.
    per_interval : int
        Instants per interval step (interval ``k`` holds instants ``k m .. (k + 1) m``).
    n_intervals : int

    Returns
    -------
    ndarray of bool, shape (C, n_intervals, n)
        ``events[c, k, i]``: candidate ``c`` and trajectory ``i`` overlap with positive
        area at some instant of the (closed) interval ``k``.
    """
    if other.times_s.shape != ego.times_s.shape or np.max(np.abs(other.times_s - ego.times_s)) > 1e-9:
        raise ValueError("participant and ego must share their instants")
    n_c, n = ego.n, other.n
    events = np.zeros((n_c, n_intervals, n), dtype=bool)
    reach_m = math.hypot(ego.half_length_m, ego.half_width_m) + math.hypot(other.half_length_m, other.half_width_m)
    m = per_interval
    for j in range(min(ego.times_s.size, n_intervals * m + 1)):
        alive = np.flatnonzero(other.present[j])
        if alive.size == 0:
            continue
        # candidates sharing a pose (same start time before their returns, ...) are tested once
        poses = np.stack([ego.x_m[:, j], ego.y_m[:, j], ego.heading_rad[:, j]], axis=1)
        _, first, inverse = np.unique(np.round(poses, 9), axis=0, return_index=True, return_inverse=True)
        inverse = inverse.ravel()
        ux, uy, uth = poses[first, 0], poses[first, 1], poses[first, 2]
        order = np.argsort(uy, kind="stable")
        ys = uy[order]
        py = other.y_m[j, alive]
        lo = np.searchsorted(ys, py - reach_m, side="left")
        hi = np.searchsorted(ys, py + reach_m, side="right")
        counts = hi - lo
        near = counts > 0
        if not near.any():
            continue
        alive, lo, counts = alive[near], lo[near], counts[near]
        rep = np.repeat(np.arange(alive.size), counts)
        offset = np.arange(rep.size) - np.repeat(np.cumsum(counts) - counts, counts)
        pose = order[lo[rep] + offset]
        smp = alive[rep]
        px, pth = other.x_m[j, smp], other.heading_rad[j, smp]
        close = np.abs(px - ux[pose]) < reach_m
        pose, smp, px, pth = pose[close], smp[close], px[close], pth[close]
        hit = rectangles_overlap(ux[pose], uy[pose], uth[pose], ego.half_length_m, ego.half_width_m,
                                 px, other.y_m[j, smp], pth, other.half_length_m, other.half_width_m)
        pose, smp = pose[hit], smp[hit]
        if pose.size == 0:
            continue
        # expand every hit pose to the candidates that share it
        members = np.argsort(inverse, kind="stable")
        size = np.bincount(inverse, minlength=first.size)
        start = np.cumsum(size) - size
        n_rep = size[pose]
        rep = np.repeat(np.arange(pose.size), n_rep)
        offset = np.arange(rep.size) - np.repeat(np.cumsum(n_rep) - n_rep, n_rep)
        cand, smp = members[start[pose[rep]] + offset], smp[rep]
        k = j // m
        if k < n_intervals:
            events[cand, k, smp] = True
        if j % m == 0 and k >= 1:
            events[cand, k - 1, smp] = True
    return events


def wilson_bounds(count: NDArray[np.int64] | int, n: int, z: float) -> tuple[FloatArray, FloatArray]:
    """Wilson score interval ``(lower, upper)`` of a binomial proportion ``count / n`` at ``z``."""
    k = np.asarray(count, dtype=float)
    p = k / n
    z2 = z * z
    centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n)
    half = z / (1.0 + z2 / n) * np.sqrt(np.maximum(p * (1.0 - p) / n + z2 / (4.0 * n * n), 0.0))
    lower = np.where(k <= 0.0, 0.0, np.clip(centre - half, 0.0, 1.0))
    upper = np.where(k >= n, 1.0, np.clip(centre + half, 0.0, 1.0))
    return lower, upper


# --------------------------------------------------------------------------- the oracle


@dataclass(frozen=True, slots=True)
class OracleVerdict:
    """The oracle's decision for one variant (side-car initial position, turn weight).

    Attributes
    ----------
    side_car_s_m : float
        Centre of the side car's initial position interval along its paths [m].
    side_car_initial_s_m : (float, float)
        The interval [m].
    turn_weight : float
        Weight of the right turn into the overtaking lane (``p_turn_right``).
    decision : {"exists", "none", "undecided"}
    start_s : float or None
        Lane-change start time ``t0`` [s] of the best overtaking candidate (None: no
        candidate overtakes within the run).
    return_gap_m : float or None
        Its return gap [m].
    return_s : float or None
        Start of its lane change back [s].
    p_max : float
        Its largest per-interval collision probability estimate (set B; NaN without a
        candidate).
    p_upper, p_lower : float
        Its largest per-interval Wilson upper and lower bounds (set B).
    worst_interval : int
        Interval of ``p_upper`` (-1 without a candidate).
    p_interval, p_upper_interval : tuple of float
        Its per-interval estimates and upper bounds (set B).
    tau_p : float
        Threshold applied.
    n_candidates : int
        Overtaking candidates searched.
    n_safe : int
        Overtaking candidates whose every upper bound is ``<= tau_p`` on both sets.
    safe_starts_s : tuple of float
        Their start times [s] (sorted, distinct): the safe window(s) of ``t0``.
    n_samples : int
        Trajectories per set and side-car hypothesis.
    """

    side_car_s_m: float
    side_car_initial_s_m: tuple[float, float]
    turn_weight: float
    decision: Decision
    start_s: float | None
    return_gap_m: float | None
    return_s: float | None
    p_max: float
    p_upper: float
    p_lower: float
    worst_interval: int
    p_interval: tuple[float, ...]
    p_upper_interval: tuple[float, ...]
    tau_p: float
    n_candidates: int
    n_safe: int
    safe_starts_s: tuple[float, ...]
    n_samples: int


@dataclass(frozen=True, slots=True, eq=False)
class Counts:
    """Collision counts of one sample set: samples (of ``n``) colliding per candidate and interval.

    Attributes
    ----------
    right, left : ndarray of int, shape (C, K)
        Side car turning right (into the overtaking lane) / left, each paired with the
        same bicycle trajectories; a sample counts once however many participants it hits.
    n : int
        Trajectories per hypothesis.
    """

    right: NDArray[np.int64]
    left: NDArray[np.int64]
    n: int


def estimate(counts: Counts, weight: float, z: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Stratified estimate, lower and upper bound per candidate and interval at right-turn ``weight``.

    ``p = w p_right + (1 - w) p_left``; each bound is the same mixture of the strata's
    Wilson bounds at ``z``.
    """
    lo_r, up_r = wilson_bounds(counts.right, counts.n, z)
    lo_l, up_l = wilson_bounds(counts.left, counts.n, z)
    p = weight * counts.right / counts.n + (1.0 - weight) * counts.left / counts.n
    return p, weight * lo_r + (1.0 - weight) * lo_l, weight * up_r + (1.0 - weight) * up_l


@dataclass(frozen=True, slots=True)
class Decided:
    """Result of :func:`decide` (indices into the candidates given)."""

    decision: Decision
    best: int          # -1 without candidates
    safe: NDArray[np.bool_]


def decide(a: Counts, b: Counts, weight: float, tau_p: float, z: float,
           start_s: FloatArray | None = None, gap_m: FloatArray | None = None) -> Decided:
    """The decision rule on the counts of sample sets A and B (module docstring).

    ``exists``: some candidate has every upper bound ``<= tau_p`` on both sets;
    ``none``: every candidate has some lower bound ``> tau_p`` on both sets (also with no
    candidate); ``undecided`` otherwise. The best candidate is, among the safe ones if
    any (else among all), the one with the smallest largest upper bound on A, then the
    smallest largest estimate on A, then the earliest ``start_s``, then the largest ``gap_m``.
    """
    n_c = a.right.shape[0]
    if n_c == 0:
        return Decided("none", -1, np.zeros(0, dtype=bool))
    p_a, lo_a, up_a = estimate(a, weight, z)
    _, lo_b, up_b = estimate(b, weight, z)
    safe = (up_a.max(axis=1) <= tau_p) & (up_b.max(axis=1) <= tau_p)
    unsafe = (lo_a.max(axis=1) > tau_p) & (lo_b.max(axis=1) > tau_p)
    starts = np.zeros(n_c) if start_s is None else np.asarray(start_s, dtype=float)
    gaps = np.zeros(n_c) if gap_m is None else np.asarray(gap_m, dtype=float)
    pool = np.flatnonzero(safe) if safe.any() else np.arange(n_c)
    rank = np.lexsort((-gaps[pool], starts[pool], p_a[pool].max(axis=1), up_a[pool].max(axis=1)))
    best = int(pool[rank[0]])
    if safe.any():
        return Decided("exists", best, safe)
    return Decided("none" if unsafe.all() else "undecided", best, safe)


class OvertakingOracle:
    """The oracle for one config and settings: bicycle samples, ego candidates and bicycle events built once.

    Parameters
    ----------
    config : OvertakingConfig
        Example 2's settings (bodies, ego, lane change, horizon, intervals, ``tau_p``).
    settings : OracleSettings
    side_car_initial_v_mps : (float, float), optional
        Override of the side car's initial speed interval [m/s] (default the scenario's).

    Notes
    -----
    The ego's candidates depend only on the bicycle (set A), so they and the bicycle's
    collision events are shared by every side-car variant; the side car is simulated per
    initial position and hypothesis from streams that depend on the seed, the set and the
    hypothesis only (common random numbers across positions).
    """

    def __init__(self, config: OvertakingConfig = OvertakingConfig(), settings: OracleSettings = OracleSettings(),
                 side_car_initial_v_mps: tuple[float, float] | None = None) -> None:
        self.config, self.settings = config, settings
        self.side_car_initial_v_mps = side_car_initial_v_mps
        self.per = round(config.prediction_dt_s / config.control_dt_s)
        self.n_intervals = config.n_intervals
        self.tau_p = float(config.thresholds.tau_p)
        bicycle, _ = example2_participants(config)
        self.bicycle = bicycle
        self.bicycle_samples = tuple(self._sample(bicycle, 0, set_index) for set_index in (0, 1))
        self.all_candidates = ego_candidates(config, self.bicycle_samples[0], settings)
        self.ego = self.all_candidates.select(self.all_candidates.overtakes)
        self.bicycle_events = tuple(collision_events(self.ego, b, self.per, self.n_intervals)
                                    for b in self.bicycle_samples)

    def _sample(self, participant: reach.Participant, hypothesis: int, set_index: int, stream: int = 0,
                ) -> ParticipantSamples:
        cfg = self.config
        rng = np.random.default_rng([self.settings.seed, set_index, stream])
        return sample_participant(participant, hypothesis, self.settings.n_samples, rng, cfg.prediction_dt_s,
                                  cfg.n_intervals, self.per)

    def side_car(self, side_car_s_m: float) -> reach.Participant:
        """The side car with its initial position interval centred on ``side_car_s_m`` [m]."""
        half = 0.5 * self.settings.side_car_spread_m
        _, car = example2_participants(self.config, (side_car_s_m - half, side_car_s_m + half),
                                       self.side_car_initial_v_mps)
        return car

    def variant_config(self, side_car_s_m: float, turn_weight: float) -> OvertakingConfig:
        """The oracle's config with the variant's side car (the interval :meth:`side_car` uses) and
        right-turn weight: the scenario the planner runs on the same variant."""
        half = 0.5 * self.settings.side_car_spread_m
        return dataclasses.replace(self.config, side_car_initial_s_m=(side_car_s_m - half, side_car_s_m + half),
                                   p_turn_right=turn_weight, p_turn_left=1.0 - turn_weight)

    def side_car_samples(self, side_car_s_m: float, hypothesis: str, set_index: int) -> ParticipantSamples:
        """Monte Carlo trajectories of the side car on ``hypothesis`` (``"turn_right"``/``"turn_left"``)."""
        car = self.side_car(side_car_s_m)
        h = [hyp.name for hyp in car.hypotheses].index(hypothesis)
        return self._sample(car, h, set_index, stream=1 + h)

    def counts(self, side_car_s_m: float, set_index: int) -> Counts:
        """Collision counts (bicycle or side car) per candidate and interval, per hypothesis, of one set."""
        out = {}
        for name in ("turn_right", "turn_left"):
            samples = self.side_car_samples(side_car_s_m, name, set_index)
            union = collision_events(self.ego, samples, self.per, self.n_intervals)
            union |= self.bicycle_events[set_index]
            out[name] = union.sum(axis=2)
        return Counts(out["turn_right"], out["turn_left"], self.settings.n_samples)

    def verdicts(self, side_car_s_m: float, turn_weights: Iterable[float]) -> tuple[OracleVerdict, ...]:
        """Decide every turn weight for one side-car initial position (module docstring)."""
        a, b = self.counts(side_car_s_m, 0), self.counts(side_car_s_m, 1)
        half = 0.5 * self.settings.side_car_spread_m
        interval = (float(side_car_s_m - half), float(side_car_s_m + half))
        z, nan = self.settings.z, float("nan")
        out = []
        for w in turn_weights:
            w = float(w)
            if not 0.0 <= w <= 1.0:
                raise ValueError(f"turn weight {w!r}: expected a probability")
            d = decide(a, b, w, self.tau_p, z, self.ego.start_s, self.ego.gap_m)
            if d.best < 0:
                out.append(OracleVerdict(float(side_car_s_m), interval, w, d.decision, None, None, None, nan, nan, nan,
                                         -1, (), (), self.tau_p, 0, 0, (), self.settings.n_samples))
                continue
            safe_starts = tuple(float(x) for x in np.unique(self.ego.start_s[d.safe]))
            p_b, lo_b, up_b = (x[d.best] for x in estimate(b, w, z))
            c = d.best
            out.append(OracleVerdict(
                side_car_s_m=float(side_car_s_m), side_car_initial_s_m=interval, turn_weight=w, decision=d.decision,
                start_s=float(self.ego.start_s[c]), return_gap_m=float(self.ego.gap_m[c]),
                return_s=float(self.ego.return_s[c]), p_max=float(p_b.max()), p_upper=float(up_b.max()),
                p_lower=float(lo_b.max()), worst_interval=int(np.argmax(up_b)),
                p_interval=tuple(float(x) for x in p_b), p_upper_interval=tuple(float(x) for x in up_b),
                tau_p=self.tau_p, n_candidates=self.ego.n, n_safe=int(d.safe.sum()), safe_starts_s=safe_starts,
                n_samples=self.settings.n_samples))
        return tuple(out)

    def judge_run(self, side_car_s_m: float, turn_weight: float, times_s: FloatArray, s_m: FloatArray,
                  d_m: FloatArray) -> RunJudgement:
        """Judge one ego run (recorded at the control instants) on the variant, by the oracle's rules."""
        cfg = self.config
        times = np.asarray(times_s, dtype=float)
        if times.shape != self.all_candidates.times_s.shape or np.max(np.abs(times - self.all_candidates.times_s)) > 1e-9:
            raise ValueError("the run must be recorded at the control instants of the oracle")
        s = np.asarray(s_m, dtype=float)[None, :]
        d = np.asarray(d_m, dtype=float)[None, :]
        speed = np.gradient(s[0], times)[None, :]
        rate = np.gradient(d[0], times)[None, :]
        heading = np.pi / 2.0 + np.arctan2(rate, np.maximum(speed, 1e-9))
        zeros = np.zeros_like(s)
        run = EgoCandidates(start_s=np.zeros(1), gap_m=np.zeros(1), return_s=np.zeros(1), overtakes=np.zeros(1, bool),
                            times_s=times, s_m=s, d_m=d, speed_mps=speed, d_rate_mps=rate, a_lat_mps2=zeros,
                            a_tan_mps2=zeros, x_m=EGO_LANE_X_M - d, y_m=s, heading_rad=heading,
                            half_length_m=0.5 * cfg.ego_length_m, half_width_m=0.5 * cfg.ego_width_m)
        counts = {}
        for name in ("turn_right", "turn_left"):
            union = collision_events(run, self.side_car_samples(side_car_s_m, name, 1), self.per, self.n_intervals)
            union |= collision_events(run, self.bicycle_samples[1], self.per, self.n_intervals)
            counts[name] = union.sum(axis=2)
        p, _, up = estimate(Counts(counts["turn_right"], counts["turn_left"], self.settings.n_samples),
                            float(turn_weight), self.settings.z)
        bicycle = self.bicycle_samples[0]
        front = float(np.quantile(bicycle.s_m[-1], 1.0 - cfg.p_lead_quantile)) + bicycle.half_length_m
        left = bool(np.any(d[0] > LANE_WIDTH_M / 2.0))
        back = back_in_lane(float(d[0, -1]), cfg)
        ahead = float(s[0, -1]) - 0.5 * cfg.ego_length_m >= front
        return RunJudgement(left and back and ahead, float(p.max()), float(up.max()))


@dataclass(frozen=True, slots=True)
class RunJudgement:
    """An ego run judged as the oracle judges its candidates (:meth:`OvertakingOracle.judge_run`).

    Attributes
    ----------
    overtakes : bool
        Left its lane (centre past the lane boundary), is back in it at ``horizon_s``
        (:func:`rapq_verify.overtaking.back_in_lane`), and its rear is then ahead of the
        bicycle's conservative (99%) front.
    p_max, p_upper : float
        Largest per-interval Monte Carlo collision probability of the run and its Wilson
        upper bound (set B, at the variant's turn weight).
    """

    overtakes: bool
    p_max: float
    p_upper: float


def judge_grid(config: OvertakingConfig, side_car_positions_m: Sequence[float], turn_weights: Sequence[float],
               settings: OracleSettings = OracleSettings()) -> tuple[OracleVerdict, ...]:
    """The oracle's verdicts over a grid, position-major (``positions x weights``)."""
    oracle = OvertakingOracle(config, settings)
    return tuple(v for s in side_car_positions_m for v in oracle.verdicts(s, turn_weights))
