"""Driver model: the input Markov chain ``Gamma`` with priorities and curve speed limits.

The input cell of a road user evolves as a Markov chain whose transition matrix depends
on the state cell (Althoff et al. 2009; docs/scenarios.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from reach._validate import check_nonnegative, check_positive, check_probability_vector
from reach.errors import ReachConfigError
from reach.partition import InputPartition, StatePartition, centred_samples
from reach.path import Path

__all__ = ["DriverModel", "GammaEvaluation"]

GammaEvaluation = Literal["centre", "mean", "bound"]
"""Where :meth:`DriverModel.input_matrices` evaluates the curve restriction in a state cell:
``"centre"`` at the cell centre, ``"mean"`` averaged over the cell (a better estimate),
``"bound"`` over the whole cell so that the support of ``Gamma`` contains the support at
every state of the cell (sound for the over-approximation)."""


@dataclass(frozen=True, slots=True)
class DriverModel:
    """Stochastic driver: input-cell transitions, free-driving priorities, curve speed limits.

    The base input chain prefers small changes of the input cell,

    .. math::

        \\Gamma^0_{ab} = \\frac{1 / ((a - b)^2 + c)}{\\sum_{a'} 1 / ((a' - b)^2 + c)},

    and is reweighted in every state cell by a priority vector ``lambda``:
    ``Gamma_ab = lambda_a Gamma^0_ab / sum_c lambda_c Gamma^0_cb``. The priority is the
    free-driving vector ``p_free`` unless the cell's speed exceeds the speed the driver
    accepts before a curve; then only braking inputs (cell centre ``u < 0``) keep their
    free-driving priority. The accepted speed at position ``s`` for a lateral acceleration
    limit ``a_lat`` anticipates curves ahead with deceleration ``b``:

    .. math::

        v_{lim}(s) = \\min_{s' \\ge s} \\sqrt{a_{lat}\\, \\rho(s') + 2 b \\max(s' - s, 0)},

    from the lateral acceleration bound ``a_N = v^2 / rho(s) <= a_lat``. The limit
    ``a_lat`` is random (``lat_accel_mps2`` with probabilities ``p_lat_accel``), so
    ``Gamma`` at ``(s, v)`` is the mixture ``(1 - p_r) Gamma_free + p_r Gamma_restricted``
    with ``p_r`` the probability that ``v`` exceeds ``v_lim``. The Markov chain evaluates
    it at cell centres, the Monte Carlo simulator at the continuous state.

    Parameters
    ----------
    p_free : tuple of float
        Free-driving priority of each input cell (sum 1).
    gamma_offset : float
        The constant ``c`` > 0 of the base chain.
    lat_accel_mps2 : tuple of float
        Accepted lateral accelerations [m/s^2].
    p_lat_accel : tuple of float
        Probability of each accepted lateral acceleration (sum 1).
    anticipation_decel_mps2 : float
        Deceleration ``b`` [m/s^2] with which the driver anticipates a curve.
    """

    p_free: tuple[float, ...] = (0.01, 0.04, 0.1, 0.4, 0.4, 0.05)
    gamma_offset: float = 0.2
    lat_accel_mps2: tuple[float, ...] = (7.0, 5.0, 3.0, 1.0)
    p_lat_accel: tuple[float, ...] = (0.05, 0.05, 0.1, 0.8)
    anticipation_decel_mps2: float = 2.0

    def __post_init__(self) -> None:
        p_free = check_probability_vector("p_free", self.p_free)
        object.__setattr__(self, "p_free", tuple(float(x) for x in p_free))
        check_positive("gamma_offset", self.gamma_offset)
        lat = tuple(check_positive(f"lat_accel_mps2[{k}]", a) for k, a in enumerate(self.lat_accel_mps2))
        if not lat:
            raise ReachConfigError("lat_accel_mps2", self.lat_accel_mps2, "at least one value")
        object.__setattr__(self, "lat_accel_mps2", lat)
        p_lat = check_probability_vector("p_lat_accel", self.p_lat_accel, len(lat))
        object.__setattr__(self, "p_lat_accel", tuple(float(x) for x in p_lat))
        check_nonnegative("anticipation_decel_mps2", self.anticipation_decel_mps2)

    @property
    def n_u(self) -> int:
        """Number of input cells the model is made for."""
        return len(self.p_free)

    def base_matrix(self) -> NDArray[np.float64]:
        """Column-stochastic base chain ``Gamma^0`` (n_u x n_u)."""
        idx = np.arange(self.n_u)
        raw = 1.0 / ((idx[:, None] - idx[None, :]) ** 2 + self.gamma_offset)
        return raw / raw.sum(axis=0, keepdims=True)

    def reweighted(self, priority: NDArray[np.float64]) -> NDArray[np.float64]:
        """``Gamma`` for priority vectors ``priority`` of shape (..., n_u): shape (..., n_u, n_u)."""
        weighted = priority[..., :, None] * self.base_matrix()
        return weighted / weighted.sum(axis=-2, keepdims=True)

    def _speed_limit_sq_at_vertices(self, path: Path) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """``v_lim^2`` per level at the path's vertices (``inf`` where no curve lies ahead) and the last finite vertex per level."""
        s_path = path.s_m
        rho = path.radius_m(s_path)
        b = self.anticipation_decel_mps2
        v2 = np.empty((len(self.lat_accel_mps2), s_path.size))
        last = np.full(len(self.lat_accel_mps2), -1, dtype=np.int64)
        for k, a_lat in enumerate(self.lat_accel_mps2):
            term = a_lat * rho + 2.0 * b * s_path
            v2[k] = np.minimum.accumulate(term[::-1])[::-1] - 2.0 * b * s_path
            finite = np.flatnonzero(np.isfinite(v2[k]))
            if finite.size:
                last[k] = finite[-1]  # v2 is a suffix minimum: finite up to `last`
        return v2, last

    def speed_limits_mps(self, path: Path, s_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """Accepted speed ``v_lim(s)`` [m/s] per lateral-acceleration level at positions ``s_m``.

        ``v_lim^2`` is computed exactly at the path's vertices by a suffix minimum,
        ``min_{j >= i} (a_lat rho_j + 2 b s_j) - 2 b s_i``, and interpolated linearly; it is
        ``inf`` past the last curved vertex.

        Returns
        -------
        ndarray, shape (len(lat_accel_mps2),) + shape of ``s_m``
            ``inf`` where no curve lies ahead.
        """
        s_path = path.s_m
        s = np.asarray(s_m, dtype=float)
        v2, last = self._speed_limit_sq_at_vertices(path)
        out = np.empty((len(self.lat_accel_mps2),) + s.shape)
        for k in range(len(self.lat_accel_mps2)):
            if last[k] < 0:
                out[k] = np.inf
                continue
            n = int(last[k]) + 1
            v_k = np.sqrt(np.maximum(np.interp(s, s_path[:n], v2[k, :n]), 0.0))
            out[k] = np.where(s > s_path[last[k]], np.inf, v_k)
        return out

    def speed_limit_range_mps(
        self, path: Path, s_lo_m: NDArray[np.float64], s_hi_m: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Exact minimum and maximum of ``v_lim`` over position intervals ``[s_lo, s_hi]``.

        ``v_lim^2`` is piecewise linear between the path's vertices, so its extremes over an
        interval are attained at the interval's ends or at the vertices inside; the vertex
        extremes come from a sparse table (``O(1)`` per interval, vectorised).

        Returns
        -------
        (v_min, v_max) : ndarrays, shape (len(lat_accel_mps2), n)
            ``inf`` where no curve lies ahead (``v_max`` is ``inf`` as soon as the interval
            reaches past the last curved vertex).
        """
        lo = np.atleast_1d(np.asarray(s_lo_m, dtype=float))
        hi = np.atleast_1d(np.asarray(s_hi_m, dtype=float))
        ends = self.speed_limits_mps(path, np.stack([lo, hi]))  # (n_levels, 2, n)
        v_min = ends.min(axis=1)
        v_max = ends.max(axis=1)
        s_path = path.s_m
        first = np.searchsorted(s_path, lo, side="right")  # vertices strictly inside (lo, hi)
        stop = np.searchsorted(s_path, hi, side="left")
        inner = stop > first
        if np.any(inner):
            v2, _ = self._speed_limit_sq_at_vertices(path)
            vert = np.sqrt(np.maximum(v2, 0.0))
            a, b = first[inner], stop[inner]
            lo_tab, hi_tab = _sparse_tables(vert)
            level = np.floor(np.log2(b - a)).astype(np.int64)
            width = 1 << level
            mins = np.minimum(lo_tab[level, :, a], lo_tab[level, :, b - width]).T
            maxs = np.maximum(hi_tab[level, :, a], hi_tab[level, :, b - width]).T
            v_min[:, inner] = np.minimum(v_min[:, inner], mins)
            v_max[:, inner] = np.maximum(v_max[:, inner], maxs)
        return v_min, v_max

    def p_restricted_range(
        self, path: Path, s_lo_m: NDArray[np.float64], s_hi_m: NDArray[np.float64],
        v_lo_mps: NDArray[np.float64], v_hi_mps: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Smallest and largest restriction probability ``p_r`` over boxes ``[s_lo, s_hi] x [v_lo, v_hi]``.

        ``p_max = sum_k P(a_k) [v_hi > min_s v_lim(s; a_k)]`` (some state of the box is too
        fast), ``p_min = sum_k P(a_k) [v_lo > max_s v_lim(s; a_k)]`` (every state is), so
        ``p_min <= p_r(s, v) <= p_max`` for every state of the box.
        """
        v_min, v_max = self.speed_limit_range_mps(path, s_lo_m, s_hi_m)
        p = np.asarray(self.p_lat_accel)
        p_max = p @ (np.atleast_1d(np.asarray(v_hi_mps, dtype=float))[None] > v_min).astype(float)
        p_min = p @ (np.atleast_1d(np.asarray(v_lo_mps, dtype=float))[None] > v_max).astype(float)
        return p_min, p_max

    def p_restricted(self, path: Path, s_m: NDArray[np.float64], v_mps: NDArray[np.float64]) -> NDArray[np.float64]:
        """Probability that a driver at ``(s, v)`` is over the accepted curve speed.

        .. math:: p_r(s, v) = \\sum_k P(a_{lat} = a_k)\\, [v > v_{lim}(s; a_k)]
        """
        v = np.asarray(v_mps, dtype=float)
        too_fast = v[None] > self.speed_limits_mps(path, s_m)
        return np.tensordot(np.asarray(self.p_lat_accel), too_fast.astype(float), axes=1)

    def free_and_restricted(self, inputs: InputPartition) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The two column-stochastic matrices ``Gamma_free`` and ``Gamma_restricted`` (n_u x n_u).

        Raises
        ------
        ReachConfigError
            If ``p_free`` does not have ``inputs.n_u`` entries or gives no braking input
            cell a positive priority.
        """
        if self.n_u != inputs.n_u:
            raise ReachConfigError("p_free", self.p_free, f"{inputs.n_u} priorities (one per input cell)")
        p_free = np.asarray(self.p_free)
        braking = np.where(inputs.centres < 0.0, p_free, 0.0)
        if braking.sum() <= 0.0:
            raise ReachConfigError("p_free", self.p_free, "a positive priority on some braking input cell")
        free, restricted = self.reweighted(np.stack([p_free, braking / braking.sum()]))
        return free, restricted

    def input_matrices(
        self, path: Path, partition: StatePartition, inputs: InputPartition, evaluate: GammaEvaluation = "centre",
        n_samples: int = 5,
    ) -> NDArray[np.float64]:
        """Input-cell transition matrix of every state cell, incl. the outside cell.

        ``Gamma(x) = (1 - p_r) Gamma_free + p_r Gamma_restricted`` with ``p_r`` evaluated
        according to ``evaluate``: at the cell centre (``"centre"``, the original
        abstraction), averaged over ``n_samples x n_samples`` cell-centred points
        (``"mean"``), or over the whole cell (``"bound"``): with ``p_min <= p_r <= p_max``
        on the cell (:meth:`p_restricted_range`), ``p_r = (p_min + p_max) / 2``, so an
        input cell that some state of the cell can switch to has positive probability
        (the support covers every state of the cell, also on curved paths).

        Returns
        -------
        ndarray, shape (n_cells + 1, n_u, n_u)
            ``out[i]`` is the column-stochastic ``Gamma`` applied in state cell ``i``
            (the identity in the outside cell).
        """
        free, restricted = self.free_and_restricted(inputs)
        s_lo, s_hi, v_lo, v_hi = partition.bounds()
        if evaluate == "centre":
            p_r = self.p_restricted(path, 0.5 * (s_lo + s_hi), 0.5 * (v_lo + v_hi))
        elif evaluate == "mean":
            s = np.repeat(centred_samples(s_lo, s_hi, n_samples), n_samples, axis=1)
            v = np.tile(centred_samples(v_lo, v_hi, n_samples), (1, n_samples))
            p_r = self.p_restricted(path, s, v).mean(axis=-1)
        elif evaluate == "bound":
            p_min, p_max = self.p_restricted_range(path, s_lo, s_hi, v_lo, v_hi)
            p_r = 0.5 * (p_min + p_max)
        else:
            raise ReachConfigError("evaluate", evaluate, "'centre', 'mean' or 'bound'")
        gamma = np.empty((partition.n_cells + 1, inputs.n_u, inputs.n_u))
        gamma[:-1] = (1.0 - p_r)[:, None, None] * free + p_r[:, None, None] * restricted
        gamma[-1] = np.eye(inputs.n_u)
        return gamma


def _sparse_tables(values: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Range-minimum and range-maximum sparse tables of ``values`` (levels, rows, n) along the last axis."""
    n = values.shape[-1]
    levels = max(1, int(np.floor(np.log2(max(n, 1)))) + 1)
    lo = np.empty((levels,) + values.shape)
    hi = np.empty((levels,) + values.shape)
    lo[0], hi[0] = values, values
    for j in range(1, levels):
        half = 1 << (j - 1)
        lo[j], hi[j] = lo[j - 1], hi[j - 1]
        lo[j, :, : n - half] = np.minimum(lo[j - 1, :, : n - half], lo[j - 1, :, half:])
        hi[j, :, : n - half] = np.maximum(hi[j - 1, :, : n - half], hi[j - 1, :, half:])
    return lo, hi
