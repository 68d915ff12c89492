"""Risk assessment unit (RAU): predicted traffic -> occupancy probabilities -> safety states.

The RAU of the paper (Section III-A, Fig. "cat") turns the preview into the local MDP:

1. predicted traffic: here constant-velocity prediction with Gaussian uncertainty
   (:class:`PredictedVehicle`), or the Markov-chain occupancy of :mod:`reach`;
2. per cell and time interval, the probability that a road user occupies the cell
   (:func:`cv_occupancy`);
3. a safety state per cell by thresholds (:class:`RiskThresholds`, :func:`categorise`);
4. the reward distributions follow from the safety states (:class:`~rapq_verify.rewards.RewardModel`);
5. the high-risk set :math:`R_h` for the FCU as time-indexed cell boxes (:func:`risk_set`).

**Thresholds.** The paper's caption: "considering the risk threshold :math:`0 < \\tau_p < 1`,
the tiles with probability :math:`1 - \\tau_p` are high-risk, and the tiles with probability
less than :math:`\\tau_p` are low-risk", and unsafe cells are the occupied ones. It leaves
the band :math:`[\\tau_p, 1 - \\tau_p)` unassigned and does not define "occupied". We read
"occupied" as :math:`p \\ge 1 - \\tau_p` and give the middle band the conservative state:

=================================  ======
occupancy probability ``p``         state
=================================  ======
``p >= 1 - tau_p``                  ``un``
``tau_p <= p < 1 - tau_p``          ``hr``
``p_negligible < p < tau_p``        ``lr``
``p <= p_negligible``               ``sa``
=================================  ======

(goal and current-position cells are set by the scenario afterwards).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

from ._validate import positive, positive_int, probability, real, std_dev
from .errors import ConfigError
from .fcu import RiskSet
from .mdp import GridSpec
from .safety import SafetyState

__all__ = ["RiskThresholds", "categorise", "PredictedVehicle", "cv_occupancy", "risk_set", "combine", "strip_grid",
           "cv_occupancy_strips"]


@dataclass(frozen=True, slots=True)
class RiskThresholds:
    """Occupancy-probability thresholds of the safety states (see the module docstring).

    Parameters
    ----------
    tau_p : float
        The paper's risk threshold, ``0 < tau_p < 0.5``.
    p_negligible : float
        Probabilities at or below this are safe, ``0 <= p_negligible < tau_p``.
    """

    tau_p: float = 0.1
    p_negligible: float = 1e-3

    def __post_init__(self) -> None:
        tau = probability("thresholds.tau_p", self.tau_p)
        if not 0.0 < tau < 0.5:
            raise ConfigError("thresholds.tau_p", tau, "a risk threshold with 0 < tau_p < 0.5")
        low = probability("thresholds.p_negligible", self.p_negligible)
        if not low < tau:
            raise ConfigError("thresholds.p_negligible", low, f"a probability below tau_p = {tau}")
        object.__setattr__(self, "tau_p", tau)
        object.__setattr__(self, "p_negligible", low)


def categorise(p_occupancy: np.ndarray, thresholds: RiskThresholds = RiskThresholds()) -> np.ndarray:
    """Safety-state codes (``int8``, same shape) of occupancy probabilities ``p_occupancy``."""
    p = np.asarray(p_occupancy, dtype=float)
    if not np.all(np.isfinite(p)) or np.any((p < 0) | (p > 1)):
        bad = p[~(np.isfinite(p) & (p >= 0) & (p <= 1))].ravel()[0]
        raise ConfigError("p_occupancy", float(bad), "probabilities in [0, 1]")
    z = np.full(p.shape, SafetyState.SA.code, dtype=np.int8)
    z[p > thresholds.p_negligible] = SafetyState.LR.code
    z[p >= thresholds.tau_p] = SafetyState.HR.code
    z[p >= 1.0 - thresholds.tau_p] = SafetyState.UN.code
    return z


@dataclass(frozen=True, slots=True)
class PredictedVehicle:
    """A road user predicted at constant velocity with Gaussian uncertainty.

    The centre at time ``t`` (seconds after the observation) is normal with mean
    ``(x_m + speed_mps * t, y_m + lateral_speed_mps * t)`` and standard deviations
    ``sigma_x_m + sigma_speed_mps * t`` and ``sigma_y_m``. With ``y_stop_m`` the lateral
    motion ends there (a lane change ends on the next lane's centre): the mean's ``y`` is
    held at ``y_stop_m`` once it reaches it. ``lateral_speed_mps = 0`` (default) is the
    paper's prediction along ``x`` only.
    """

    x_m: float
    y_m: float
    speed_mps: float
    length_m: float = 7.0
    width_m: float = 4.0
    sigma_x_m: float = 0.25
    sigma_y_m: float = 0.25
    sigma_speed_mps: float = 0.3
    lateral_speed_mps: float = 0.0
    y_stop_m: float | None = None

    def __post_init__(self) -> None:
        for name in ("x_m", "y_m", "speed_mps", "lateral_speed_mps"):
            object.__setattr__(self, name, real(f"vehicle.{name}", getattr(self, name)))
        if self.y_stop_m is not None:
            object.__setattr__(self, "y_stop_m", real("vehicle.y_stop_m", self.y_stop_m))
        for name in ("length_m", "width_m", "sigma_x_m", "sigma_y_m"):
            object.__setattr__(self, name, positive(f"vehicle.{name}", getattr(self, name)))
        object.__setattr__(self, "sigma_speed_mps", std_dev("vehicle.sigma_speed_mps", self.sigma_speed_mps))


def _interval_probability(lo: np.ndarray, hi: np.ndarray, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    """P(lo <= X <= hi) for X ~ N(mean, std^2), computed on the side without cancellation."""
    a, b = (lo - mean) / std, (hi - mean) / std
    upper = a > 0
    side = np.where(upper, -1.0, 1.0)       # upper tail: ndtr(-a) - ndtr(-b); lower: ndtr(b) - ndtr(a)
    at_a, at_b = ndtr(side * a), ndtr(side * b)
    return np.where(upper, at_a - at_b, at_b - at_a)


def cv_occupancy(grid: GridSpec, times_s: np.ndarray, dt_s: float, vehicles: tuple[PredictedVehicle, ...],
                 ) -> np.ndarray:
    """Occupancy probability of every cell during every time interval, shape (T, rows, cols).

    Interval ``k`` is ``[times_s[k] - dt_s / 2, times_s[k] + dt_s / 2]``. A vehicle occupies a
    cell during it when its footprint overlaps the cell at some instant, i.e. (at its
    mean speed) when its centre lies in the cell grown by half the footprint and by the
    distance covered in half an interval. Probabilities of several vehicles combine as
    independent events, :math:`1 - \\prod_i (1 - p_i)`. Vectorised over intervals, rows,
    columns; a loop over vehicles only.
    """
    return cv_occupancy_strips(grid, times_s, dt_s, vehicles, 1)[0]


def cv_occupancy_strips(grid: GridSpec, times_s: np.ndarray, dt_s: float, vehicles: tuple[PredictedVehicle, ...],
                        strips: int) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`cv_occupancy` of ``grid`` and, for ``strips = m > 1``, of its :func:`strip_grid` (else ``None``).

    One pass: the along-road probabilities are shared by the rows and their strips, and
    each vehicle updates only the block of rows and columns where its factor
    :math:`1 - p_y p_x` differs from exactly 1 (:func:`_reach`).
    """
    t = np.asarray(times_s, dtype=float)
    if t.ndim != 1 or not np.all(np.isfinite(t)):
        raise ConfigError("times_s", t.shape, "a 1-d array of finite times")
    dt = positive("dt_s", dt_s)
    m = positive_int("strips", strips)
    x_lo = grid.x_min_m + np.arange(grid.cols) * grid.cell_length_m
    bands = [(grid.y_min_m + np.arange(grid.rows) * grid.cell_width_m, grid.cell_width_m)]
    if m > 1:
        fine = strip_grid(grid, m)
        bands.append((fine.y_min_m + np.arange(fine.rows) * fine.cell_width_m, fine.cell_width_m))
    free = [np.ones((t.size, y_lo.size, grid.cols)) for y_lo, _w in bands]
    for v in vehicles:
        sweep = 0.5 * abs(v.speed_mps) * dt
        mean_x = v.x_m + v.speed_mps * t                              # (T,)
        std_x = v.sigma_x_m + v.sigma_speed_mps * np.abs(t)
        px = _interval_probability(x_lo[None, :] - v.length_m / 2 - sweep,
                                   x_lo[None, :] + grid.cell_length_m + v.length_m / 2 + sweep,
                                   mean_x[:, None], std_x[:, None])    # (T, cols)
        for out, (y_lo, width) in zip(free, bands, strict=True):
            if v.lateral_speed_mps == 0.0:
                py = _interval_probability(y_lo - v.width_m / 2, y_lo + width + v.width_m / 2,
                                           np.full(y_lo.size, v.y_m), np.full(y_lo.size, v.sigma_y_m))  # (rows,)
                py_t = py[None, :]
            else:                                                     # (T, rows): the lateral motion
                py_t = _lateral_probability(v, t, dt, y_lo, width)
                py = py_t.max(axis=0)
            rows, cols = _reach(py, float(px.max())), _reach(px.max(axis=0), float(py.max()))
            if rows.stop > rows.start and cols.stop > cols.start:
                out[:, rows, cols] *= 1.0 - py_t[:, rows, None] * px[:, None, cols]
    for f in free:                          # p = clip(1 - free, 0, 1), in place
        np.clip(np.subtract(1.0, f, out=f), 0.0, 1.0, out=f)
    return free[0], (free[1] if m > 1 else None)


def _lateral_probability(v: PredictedVehicle, t: np.ndarray, dt: float, y_lo: np.ndarray, width: float,
                         ) -> np.ndarray:
    """P(the footprint of ``v`` meets band ``[y_lo, y_lo + width]`` during each interval), shape (T, bands).

    The mean's ``y`` moves at ``lateral_speed_mps`` (held at ``y_stop_m`` once there); the band
    is grown by half the footprint and by the lateral distance covered in half an interval.
    """
    mean_y = v.y_m + v.lateral_speed_mps * t
    sweep = np.full(t.shape, 0.5 * abs(v.lateral_speed_mps) * dt)
    if v.y_stop_m is not None:
        past = (mean_y - v.y_stop_m) * np.sign(v.lateral_speed_mps) > 0
        mean_y = np.where(past, v.y_stop_m, mean_y)
        sweep = np.where(past, 0.0, sweep)
    return _interval_probability(y_lo[None, :] - v.width_m / 2 - sweep[:, None],
                                 y_lo[None, :] + width + v.width_m / 2 + sweep[:, None],
                                 mean_y[:, None], np.full((t.size, 1), v.sigma_y_m))


_NO_CHANGE = 2.0**-54
"""Below this a probability ``q`` leaves ``1 - q`` at exactly 1.0 (half an ulp of 1, ties to even)."""


def _reach(p: np.ndarray, other_max: float) -> slice:
    """The entries of ``p`` (1-d) whose product with any entry up to ``other_max`` can change ``1 - product``.

    Outside the returned span every ``p[i] * q`` with ``0 <= q <= other_max`` is below
    :data:`_NO_CHANGE` (the rounded product is monotone in both factors), so the factor
    ``1 - p[i] * q`` of the independent-events product is exactly 1.0 and can be skipped
    without changing a bit of the result.
    """
    hit = np.flatnonzero(p * other_max >= _NO_CHANGE)
    return slice(int(hit[0]), int(hit[-1]) + 1) if hit.size else slice(0, 0)


def combine(*p_occupancy: np.ndarray) -> np.ndarray:
    """Occupancy of independent road users combined: :math:`1 - \\prod_i (1 - p_i)`."""
    free = np.ones(np.broadcast_shapes(*(np.shape(p) for p in p_occupancy)))
    for p in p_occupancy:
        free = free * (1.0 - np.asarray(p, dtype=float))
    return np.clip(1.0 - free, 0.0, 1.0)


def risk_set(grid: GridSpec, times_s: np.ndarray, dt_s: float, p_occupancy: np.ndarray,
             thresholds: RiskThresholds = RiskThresholds(), p_strips: np.ndarray | None = None) -> RiskSet:
    """The high-risk set :math:`R_h`: every (interval, cell) whose state is ``hr`` or ``un``.

    Each becomes an axis-aligned box valid over ``[t_k - dt_s / 2, t_k + dt_s / 2]`` with the
    cell's occupancy probability as its collision probability.

    ``p_strips`` (shape (T, rows * m, cols)) is the occupancy of the same grid with every
    row split into ``m`` strips (:func:`strip_grid`). With it a box spans only the strips
    of its cell whose own probability is at least ``tau_p`` (from the lowest to the
    highest, so the box is still one box per cell); a cell that is high risk as a whole
    but in none of its strips keeps its whole box. A footprint that meets a box still
    gets the whole cell's probability.
    """
    p = np.asarray(p_occupancy, dtype=float)
    t = np.asarray(times_s, dtype=float)
    if p.shape != (t.size, grid.rows, grid.cols):
        raise ConfigError("p_occupancy", p.shape, f"an array of shape {(t.size, grid.rows, grid.cols)}")
    k, r, c = np.nonzero(p >= thresholds.tau_p)
    x0 = grid.x_min_m + c * grid.cell_length_m
    y0 = grid.y_min_m + r * grid.cell_width_m
    y_lo, y_hi = y0, y0 + grid.cell_width_m
    if p_strips is not None:
        strips = np.asarray(p_strips, dtype=float)
        m = strips.shape[1] // grid.rows if strips.ndim == 3 and strips.shape[1] % grid.rows == 0 else 0
        if m < 1 or strips.shape != (t.size, grid.rows * m, grid.cols):
            raise ConfigError("p_strips", strips.shape, f"an array of shape {(t.size, 'rows * m', grid.cols)}")
        high = strips[k[:, None], r[:, None] * m + np.arange(m), c[:, None]] >= thresholds.tau_p    # (n, m)
        some = high.any(axis=1)
        first = np.argmax(high, axis=1)
        last = m - 1 - np.argmax(high[:, ::-1], axis=1)
        width = grid.cell_width_m / m
        y_lo = np.where(some, y0 + first * width, y_lo)
        y_hi = np.where(some, y0 + (last + 1) * width, y_hi)
    return RiskSet(t_start_s=t[k] - dt_s / 2, t_end_s=t[k] + dt_s / 2, x_min_m=x0, x_max_m=x0 + grid.cell_length_m,
                   y_min_m=y_lo, y_max_m=y_hi, p_collision=p[k, r, c], cells=np.column_stack([r, c]))


def strip_grid(grid: GridSpec, strips: int) -> GridSpec:
    """``grid`` with every row split into ``strips`` equal strips (row ``r`` is strips ``r * m ... r * m + m - 1``)."""
    m = positive_int("strips", strips)
    return GridSpec(rows=grid.rows * m, cols=grid.cols, cell_width_m=grid.cell_width_m / m,
                    cell_length_m=grid.cell_length_m, y_min_m=grid.y_min_m, x_min_m=grid.x_min_m)
