r"""Lane-change manoeuvres on the planner's grid: their length in columns and measured outcomes.

The planner's local MDP has rows of ``cell_width_m`` laterally and columns of
``cell_length_m`` forward. A left (right) action is a lane change: one row over, spread over
k columns, flown along one quintic smoothstep move (:func:`lane_change_reference`, the
profile of :mod:`hybrid.reference`). :func:`lane_change_columns` derives k from the physics:
the least k whose reference stays within ``accel_fraction`` :math:`\mu g` *and* whose
closed-loop run (LQR tracker on the saturated plant, :mod:`hybrid.simulate`) stays within it
too, without saturating the steering command. :func:`measure_outcomes` then measures, by
seeded closed-loop simulation under a yaw-acceleration disturbance, the row the vehicle's
centre ends in after the straight action (one column) and after the lane change (k columns),
relative to the intended row.

Left and right lane changes are mirror images: the plant's limits are odd functions, the
tracker is linear and the disturbances are zero-mean and symmetric, so the outcome of a right
lane change at offset o has the probability of the left one at offset -o. Only the left one
(:math:`\Delta y = +w`) is simulated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from statistics import NormalDist
from typing import Any

import numpy as np

from hybrid._checks import finite, non_negative, positive
from hybrid.errors import HybridConfigError
from hybrid.lqr import LateralTracker
from hybrid.reference import SMOOTHSTEP_PEAK_CURVATURE, LateralReference, check_accel_fraction
from hybrid.simulate import simulate_tracking, simulate_tracking_batch
from hybrid.vehicle import EGO_LENGTH_M, VehicleState

__all__ = [
    "body_offset_m",
    "lane_change_reference",
    "lane_change_columns",
    "lane_change_sweep",
    "ManoeuvreSpec",
    "ActionOutcome",
    "ManoeuvreOutcomes",
    "measure_outcomes",
]

SETTLE_S = 3.0
"""Time [s] after the end of the move over which :func:`lane_change_columns` still checks the
closed-loop peaks (the tracker lags and overshoots after the reference has arrived)."""

_COLUMNS_DT_S = 0.01


def lane_change_reference(x_start_m: float, y_start_m: float, delta_y_m: float, length_m: float) -> LateralReference:
    """The lane-change profile: one quintic smoothstep move of ``delta_y_m`` over ``length_m``.

    :math:`Y_p(x) = y_s + \\Delta y\\,\\sigma((x - x_s)/L)`,
    :math:`\\sigma(\\xi) = 10\\xi^3 - 15\\xi^4 + 6\\xi^5`, held at :math:`y_s` before and at
    :math:`y_s + \\Delta y` after; peak lateral acceleration at speed v is
    :math:`v^2 |\\Delta y|\\, (10/\\sqrt 3) / L^2`.

    Parameters
    ----------
    x_start_m : float
        Longitudinal position [m] where the move starts.
    y_start_m : float
        Lateral position [m] before the move (the start row's centre).
    delta_y_m : float
        Lateral change [m] (+ one row to the left, - to the right).
    length_m : float
        Length [m] of the move, > 0.

    Returns
    -------
    LateralReference
        One move, arrival delay 0.
    """
    x0 = finite("x_start_m", x_start_m)
    length = positive("length_m", length_m)
    return LateralReference(finite("y_start_m", y_start_m), np.array([x0]), np.array([length]),
                            np.array([finite("delta_y_m", delta_y_m)]), np.zeros(1))


def body_offset_m(lateral: np.ndarray, centre_m: np.ndarray | float, body_length_m: float) -> np.ndarray:
    """How far the body's side reaches past where it would be on ``centre_m``: :math:`|Y - c| + \\frac{l}{2}|\\sin\\Psi|`.

    The settling criterion of a manoeuvre: within a margin of its row's centre line.

    Parameters
    ----------
    lateral : ndarray, shape (..., 4)
        Lateral states :math:`[Y, \\Psi, \\alpha_T, \\dot\\Psi]`.
    centre_m : float or ndarray
        The centre line :math:`c` [m] (broadcast against ``lateral[..., 0]``).
    body_length_m : float
        The body's length :math:`l` [m].

    Returns
    -------
    ndarray
        The offset [m], shape ``lateral.shape[:-1]``.
    """
    return np.abs(lateral[..., 0] - centre_m) + body_length_m / 2 * np.abs(np.sin(lateral[..., 1]))


def lane_change_columns(
    tracker: LateralTracker,
    speed_mps: float,
    cell_length_m: float,
    cell_width_m: float,
    accel_fraction: float = 0.5,
    max_columns: int = 200,
    settle_m: float | None = None,
    body_length_m: float = EGO_LENGTH_M,
) -> int:
    """Least number of columns k >= 1 a one-row lane change needs at ``speed_mps`` (cached).

    k is the least integer such that the move over :math:`k\\,` ``cell_length_m``
    (:func:`lane_change_reference`, :math:`\\Delta y` = ``cell_width_m``)

    - has a reference peak lateral acceleration :math:`\\le` ``accel_fraction`` :math:`\\mu g`, and
    - tracked by ``tracker`` on the saturated plant from steady state on the start row's
      centre, without disturbance, over the move plus :data:`SETTLE_S`, keeps
      :math:`|a_y| \\le` ``accel_fraction`` :math:`\\mu g` and the commanded steering within
      :math:`\\pm\\delta_{max}` (the command never saturates);
    - with ``settle_m``: once past column k (:math:`x \\ge (k + \\frac12) L`) the tracked
      body has arrived, :math:`|Y - w| + \\frac{l}{2}|\\sin\\Psi| \\le` ``settle_m`` (``l`` =
      ``body_length_m``), so the manoeuvre ends where the next one may start from the row.

    Parameters
    ----------
    tracker : LateralTracker
        Vehicle model (friction, steering limit) and LQR weights.
    speed_mps : float
        Constant speed [m/s], inside the model's range.
    cell_length_m, cell_width_m : float
        Column length and row width [m] of the grid, > 0.
    accel_fraction : float
        Share of :math:`\\mu g` the manoeuvre may use, in (0, 1].
    max_columns : int
        Largest k tried, >= 1.

    Returns
    -------
    int
        k.

    Raises
    ------
    HybridConfigError
        On invalid input, or (field ``max_columns``) if no k <= ``max_columns`` qualifies.
    """
    if not isinstance(tracker, LateralTracker):
        raise HybridConfigError("tracker", tracker, "a LateralTracker")
    speed = tracker.params.check_speed(speed_mps)
    if isinstance(max_columns, bool) or not isinstance(max_columns, (int, np.integer)) or max_columns < 1:
        raise HybridConfigError("max_columns", max_columns, "an integer >= 1")
    settle = None if settle_m is None else non_negative("settle_m", settle_m)
    return _lane_change_columns(tracker, speed, positive("cell_length_m", cell_length_m),
                                positive("cell_width_m", cell_width_m), check_accel_fraction(accel_fraction),
                                int(max_columns), settle, positive("body_length_m", body_length_m))


@lru_cache(maxsize=1024)
def _lane_change_columns(tracker: LateralTracker, speed: float, cell_length: float, cell_width: float,
                         fraction: float, max_columns: int, settle_m: float | None = None,
                         body_length_m: float = EGO_LENGTH_M) -> int:
    params = tracker.params
    a_lat = fraction * params.max_lateral_accel_mps2
    needed_m = speed * math.sqrt(SMOOTHSTEP_PEAK_CURVATURE * cell_width / a_lat)
    first = max(1, math.ceil(needed_m / cell_length - 1e-12))
    gain = tracker.gain(speed)[0]
    start = VehicleState(0.0, 0.0, 0.0, 0.0, 0.0, speed)
    for k in range(first, max_columns + 1):
        reference = lane_change_reference(0.0, 0.0, cell_width, k * cell_length)
        if reference.peak_lateral_accel_mps2(speed) > a_lat * (1.0 + 1e-12):
            continue
        steps = math.ceil((k * cell_length / speed + SETTLE_S) / _COLUMNS_DT_S)
        run = simulate_tracking(tracker, reference, start, steps * _COLUMNS_DT_S, _COLUMNS_DT_S)
        command = -(run.tracking_error @ gain)
        if np.abs(run.lateral_accel_mps2).max() > a_lat or np.abs(command).max() > params.max_steering_rad:
            continue
        if settle_m is not None:
            after = run.x_m >= (k + 0.5) * cell_length
            spread = body_offset_m(run.lateral[after], cell_width, body_length_m)
            if spread.max(initial=0.0) > settle_m:
                continue
        return k
    raise HybridConfigError("max_columns", max_columns,
                            f"enough columns for a {cell_width} m lane change at {speed} m/s within "
                            f"{fraction} mu g")


def lane_change_sweep(tracker: LateralTracker, speed_mps: float, cell_length_m: float, cell_width_m: float,
                      columns: int, body_length_m: float, body_width_m: float,
                      margin_m: float = 0.0) -> tuple[tuple[float, float], ...]:
    """Lateral extent of the tracked body in each column of a one-row lane change (cached).

    The vehicle starts in steady state on the start row's centre and tracks
    :func:`lane_change_reference` over ``columns`` columns (:math:`\\Delta y` = +``cell_width_m``)
    on the saturated plant without disturbance. Column ``j`` (1-based) holds the samples
    with :math:`x \\in [(j - \\frac12)L, (j + \\frac12)L]`; there the body (``body_length_m``
    by ``body_width_m``, rotated by the yaw) reaches laterally
    :math:`Y \\pm (\\frac{l}{2}|\\sin\\Psi| + \\frac{w}{2} + m)`, ``m`` = ``margin_m``.

    Parameters
    ----------
    tracker : LateralTracker
        Vehicle model and LQR weights.
    speed_mps : float
        Constant speed [m/s], inside the model's range.
    cell_length_m, cell_width_m : float
        Column length and row width [m] of the grid.
    columns : int
        Columns ``k`` of the lane change.
    body_length_m, body_width_m : float
        The vehicle body [m].
    margin_m : float
        Lateral margin [m] added on each side (e.g. the FCU's initial-state uncertainty).

    Returns
    -------
    tuple of (lo, hi)
        Per column, the lowest and highest lateral coordinate reached, in rows (units of
        ``cell_width_m``) relative to the start row's centre. A right lane change is the
        mirror image, ``(-hi, -lo)``.
    """
    if not isinstance(tracker, LateralTracker):
        raise HybridConfigError("tracker", tracker, "a LateralTracker")
    if isinstance(columns, bool) or not isinstance(columns, (int, np.integer)) or columns < 1:
        raise HybridConfigError("columns", columns, "an integer >= 1")
    return _lane_change_sweep(tracker, tracker.params.check_speed(speed_mps), positive("cell_length_m", cell_length_m),
                              positive("cell_width_m", cell_width_m), int(columns),
                              positive("body_length_m", body_length_m), positive("body_width_m", body_width_m),
                              non_negative("margin_m", margin_m))


@lru_cache(maxsize=1024)
def _lane_change_sweep(tracker: LateralTracker, speed: float, cell_length: float, cell_width: float, columns: int,
                       body_length: float, body_width: float, margin: float) -> tuple[tuple[float, float], ...]:
    reference = lane_change_reference(0.0, 0.0, cell_width, columns * cell_length)
    steps = math.ceil(((columns + 0.5) * cell_length / speed) / _COLUMNS_DT_S) + 1
    run = simulate_tracking(tracker, reference, VehicleState(0.0, 0.0, 0.0, 0.0, 0.0, speed),
                            steps * _COLUMNS_DT_S, _COLUMNS_DT_S)
    reach = body_length / 2 * np.abs(np.sin(run.lateral[:, 1])) + body_width / 2 + margin
    y = run.lateral[:, 0]
    out = []
    for j in range(1, columns + 1):
        inside = (run.x_m >= (j - 0.5) * cell_length) & (run.x_m <= (j + 0.5) * cell_length)
        out.append((float((y - reach)[inside].min() / cell_width), float((y + reach)[inside].max() / cell_width)))
    return tuple(out)


@dataclass(frozen=True, slots=True)
class ManoeuvreSpec:
    """What :func:`measure_outcomes` simulates (hashable: results are cached per spec).

    Parameters
    ----------
    tracker : LateralTracker
        Vehicle model and LQR weights.
    speed_mps : float
        Constant speed [m/s], inside the model's range.
    cell_length_m, cell_width_m : float
        Column length and row width [m] of the grid, > 0.
    columns : int
        k, the columns of the lane change (e.g. :func:`lane_change_columns`); the straight
        action always uses 1 column.
    dt_s : float
        Integration step [s], > 0 (default 0.02).
    yaw_accel_noise : float
        Standard deviation [rad/s^2] >= 0 of the disturbance on :math:`\\ddot\\Psi`, drawn per
        step and held over it (the pipeline's ``lateral_noise``; default 0.05).
    initial_y_sd_m : float
        Standard deviation [m] >= 0 of the initial lateral offset from the row centre
        (default 0); the other initial states are 0 (steady straight driving).
    n_runs : int
        Simulated runs per action, >= 1 (default 400).
    seed : int
        Seed >= 0 of ``np.random.default_rng``; both actions use the same draws (common
        random numbers: the straight action sees the first steps of the lane change's noise).
    """

    tracker: LateralTracker
    speed_mps: float
    cell_length_m: float
    cell_width_m: float
    columns: int
    dt_s: float = 0.02
    yaw_accel_noise: float = 0.05
    initial_y_sd_m: float = 0.0
    n_runs: int = 400
    seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.tracker, LateralTracker):
            raise HybridConfigError("tracker", self.tracker, "a LateralTracker")
        object.__setattr__(self, "speed_mps", self.tracker.params.check_speed(self.speed_mps))
        for name in ("cell_length_m", "cell_width_m", "dt_s"):
            object.__setattr__(self, name, positive(name, getattr(self, name)))
        for name in ("yaw_accel_noise", "initial_y_sd_m"):
            object.__setattr__(self, name, non_negative(name, getattr(self, name)))
        for name, low in (("columns", 1), ("n_runs", 1), ("seed", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise HybridConfigError(name, value, f"an integer >= {low}")
            object.__setattr__(self, name, int(value))

    @classmethod
    def for_lane_change(
        cls,
        tracker: LateralTracker,
        speed_mps: float,
        cell_length_m: float,
        cell_width_m: float,
        accel_fraction: float = 0.5,
        **options: Any,
    ) -> ManoeuvreSpec:
        """A spec whose ``columns`` is :func:`lane_change_columns` (``options``: the other fields)."""
        k = lane_change_columns(tracker, speed_mps, cell_length_m, cell_width_m, accel_fraction)
        return cls(tracker, speed_mps, cell_length_m, cell_width_m, k, **options)


@dataclass(frozen=True, slots=True)
class ActionOutcome:
    """Measured outcome of one action: the row offset the vehicle's centre ends in.

    Parameters
    ----------
    counts : tuple of 3 ints
        Runs ending at row offset -1, 0, +1 from the intended row (offsets beyond +-1 folded
        into +-1). Offsets are in the +y (left) direction.
    beyond : int
        How many of the runs counted at +-1 actually ended two or more rows off.
    max_deviation_m : float
        Largest :math:`|Y - Y_p|` [m] over all runs and samples of the manoeuvre.
    saturated_runs : int
        Runs in which the plant reached a limit (steering lock or friction circle).
    """

    counts: tuple[int, int, int]
    beyond: int
    max_deviation_m: float
    saturated_runs: int

    @property
    def n_runs(self) -> int:
        """Total number of runs."""
        return int(sum(self.counts))

    def probabilities(self) -> dict[int, float]:
        """Empirical probabilities of the offsets -1, 0, +1 (they sum to 1)."""
        return {offset: count / self.n_runs for offset, count in zip((-1, 0, 1), self.counts, strict=True)}

    @property
    def success_probability(self) -> float:
        """Share of runs ending in the intended row."""
        return self.counts[1] / self.n_runs

    def success_interval(self, confidence: float = 0.95) -> tuple[float, float]:
        """Wilson score interval for the success probability at ``confidence`` in (0, 1)."""
        level = positive("confidence", confidence)
        if level >= 1.0:
            raise HybridConfigError("confidence", confidence, "a level in (0, 1)")
        z = NormalDist().inv_cdf(0.5 + 0.5 * level)
        n, p = self.n_runs, self.success_probability
        denominator = 1.0 + z * z / n
        centre = (p + z * z / (2 * n)) / denominator
        half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n)) / denominator
        return max(0.0, centre - half), min(1.0, centre + half)


@dataclass(frozen=True, slots=True)
class ManoeuvreOutcomes:
    """Measured outcomes of the straight action and the lane change for one :class:`ManoeuvreSpec`.

    Parameters
    ----------
    spec : ManoeuvreSpec
        What was simulated.
    straight : ActionOutcome
        One column at :math:`\\Delta y = 0`.
    lane_change : ActionOutcome
        ``spec.columns`` columns at :math:`\\Delta y = +` ``cell_width_m`` (a left lane change).
    """

    spec: ManoeuvreSpec
    straight: ActionOutcome
    lane_change: ActionOutcome

    def _outcome(self, action: str) -> ActionOutcome:
        if action == "straight":
            return self.straight
        if action in ("lane_change", "left", "right"):
            return self.lane_change
        raise HybridConfigError("action", action, 'one of "straight", "lane_change", "left", "right"')

    def probabilities(self, action: str) -> dict[int, float]:
        """Offset probabilities of ``action`` in {"straight", "lane_change", "left", "right"} (offsets in +y).

        ``"lane_change"`` is ``"left"``; ``"right"`` is its mirror image: its offset o has the
        probability of the left lane change's offset -o.
        """
        probabilities = self._outcome(action).probabilities()
        if action == "right":
            return {offset: probabilities[-offset] for offset in (-1, 0, 1)}
        return probabilities

    def success_probability(self, action: str) -> float:
        """Share of runs of ``action`` ending in the intended row (left and right are equal)."""
        return self._outcome(action).success_probability

    def failure_split(self, action: str) -> tuple[float, float]:
        """Probabilities of ending one row short of / beyond the intended row, along the move.

        For a lane change "short" is the start side (offset -1 of the left move) and "beyond"
        the far side (+1); the same numbers hold for the right move, mirrored. For the straight
        action they are the offsets -1 (right) and +1 (left).
        """
        probabilities = self._outcome(action).probabilities()
        return probabilities[-1], probabilities[1]

    def success_interval(self, action: str, confidence: float = 0.95) -> tuple[float, float]:
        """Wilson interval of ``action``'s success probability (left and right are equal)."""
        return self._outcome(action).success_interval(confidence)


def measure_outcomes(spec: ManoeuvreSpec) -> ManoeuvreOutcomes:
    """Simulate ``spec.n_runs`` seeded closed-loop runs per action and count the end rows (cached per spec).

    Each run starts on the start row's centre (plus an offset of standard deviation
    ``initial_y_sd_m``) in steady straight driving, tracks the action's reference with the
    LQR tracker on the saturated plant under the yaw-acceleration disturbance, and is read
    at the end of the manoeuvre (after 1 or k columns of travel; Y linearly interpolated
    between the two samples around that instant). Its row offset is
    :math:`\\operatorname{round}((Y - y_{target}) / w)`. The runs are vectorised.

    Parameters
    ----------
    spec : ManoeuvreSpec
        Tracker, speed, grid, disturbance, number of runs and seed.

    Returns
    -------
    ManoeuvreOutcomes
    """
    if not isinstance(spec, ManoeuvreSpec):
        raise HybridConfigError("spec", spec, "a ManoeuvreSpec")
    return _measure(spec)


@lru_cache(maxsize=256)
def _measure(spec: ManoeuvreSpec) -> ManoeuvreOutcomes:
    rng = np.random.default_rng(spec.seed)
    y0 = rng.normal(0.0, spec.initial_y_sd_m, spec.n_runs) if spec.initial_y_sd_m > 0.0 else np.zeros(spec.n_runs)
    n_change = _steps(spec, spec.columns)
    noise = rng.normal(0.0, spec.yaw_accel_noise, (spec.n_runs, n_change))
    width = spec.cell_width_m
    straight = _action(spec, LateralReference.constant(0.0), 1, 0.0, y0, noise)
    change = _action(spec, lane_change_reference(0.0, 0.0, width, spec.columns * spec.cell_length_m),
                     spec.columns, width, y0, noise)
    return ManoeuvreOutcomes(spec, straight, change)


def _steps(spec: ManoeuvreSpec, columns: int) -> int:
    return max(1, math.ceil(columns * spec.cell_length_m / spec.speed_mps / spec.dt_s - 1e-9))


def _action(spec: ManoeuvreSpec, reference: LateralReference, columns: int, target_m: float, y0: np.ndarray,
            noise: np.ndarray) -> ActionOutcome:
    n = _steps(spec, columns)
    initial = np.zeros((spec.n_runs, 4))
    initial[:, 0] = y0
    w = np.zeros((spec.n_runs, n, 4))
    w[:, :, 3] = noise[:, :n]
    batch = simulate_tracking_batch(spec.tracker, reference, initial, 0.0, spec.speed_mps, n * spec.dt_s, spec.dt_s,
                                    disturbance=w if spec.yaw_accel_noise > 0.0 else None)
    end_s = columns * spec.cell_length_m / spec.speed_mps
    frac = float(np.clip((end_s - (n - 1) * spec.dt_s) / spec.dt_s, 0.0, 1.0))
    y_end = (1.0 - frac) * batch.lateral[:, n - 1, 0] + frac * batch.lateral[:, n, 0]
    offset = np.floor((y_end - target_m) / spec.cell_width_m + 0.5).astype(int)
    folded = np.clip(offset, -1, 1)
    down, stay, up = (int(np.count_nonzero(folded == o)) for o in (-1, 0, 1))
    counts = (down, stay, up)
    deviation = float(np.abs(batch.lateral[:, :, 0] - batch.reference_y_m).max())
    return ActionOutcome(counts, int(np.count_nonzero(np.abs(offset) > 1)), deviation,
                         int(np.count_nonzero(batch.saturated.any(axis=1))))
