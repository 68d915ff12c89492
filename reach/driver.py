"""Driver model: the input Markov chain ``Gamma`` with priorities and curve speed limits.

The input cell of a road user evolves as a Markov chain whose transition matrix depends
on the state cell (Althoff et al. 2009; NOTES.md section 4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from reach._validate import check_nonnegative, check_positive, check_probability_vector
from reach.errors import ReachConfigError
from reach.partition import InputPartition, StatePartition
from reach.path import Path

__all__ = ["DriverModel"]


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
        rho = path.radius_m(s_path)
        b = self.anticipation_decel_mps2
        s = np.asarray(s_m, dtype=float)
        out = np.empty((len(self.lat_accel_mps2),) + s.shape)
        for k, a_lat in enumerate(self.lat_accel_mps2):
            term = a_lat * rho + 2.0 * b * s_path
            v2 = np.minimum.accumulate(term[::-1])[::-1] - 2.0 * b * s_path
            finite = np.isfinite(v2)
            if not finite.any():
                out[k] = np.inf
                continue
            last = int(np.flatnonzero(finite)[-1])  # v2 is a suffix minimum: finite up to `last`
            v_k = np.sqrt(np.maximum(np.interp(s, s_path[: last + 1], v2[: last + 1]), 0.0))
            out[k] = np.where(s > s_path[last], np.inf, v_k)
        return out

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

    def input_matrices(self, path: Path, partition: StatePartition, inputs: InputPartition) -> NDArray[np.float64]:
        """Input-cell transition matrix of every state cell, incl. the outside cell.

        ``Gamma(x) = (1 - p_r) Gamma_free + p_r Gamma_restricted`` with ``p_r`` evaluated at
        the cell centre.

        Returns
        -------
        ndarray, shape (n_cells + 1, n_u, n_u)
            ``out[i]`` is the column-stochastic ``Gamma`` applied in state cell ``i``
            (the identity in the outside cell).
        """
        free, restricted = self.free_and_restricted(inputs)
        s_lo, s_hi, v_lo, v_hi = partition.bounds()
        p_r = self.p_restricted(path, 0.5 * (s_lo + s_hi), 0.5 * (v_lo + v_hi))
        gamma = np.empty((partition.n_cells + 1, inputs.n_u, inputs.n_u))
        gamma[:-1] = (1.0 - p_r)[:, None, None] * free + p_r[:, None, None] * restricted
        gamma[-1] = np.eye(inputs.n_u)
        return gamma
