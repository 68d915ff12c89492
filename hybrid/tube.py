r"""Reach tube of the LQR-tracked vehicle over a plan horizon: :math:`\mathrm{Reach}_{\mathcal H}(q_0).S_o`.

For the sampled-data closed loop of :mod:`hybrid.simulate` with initial lateral states in a
zonotope :math:`\mathcal X_0` and disturbances :math:`w_k` held constant over each step
inside the box :math:`|w_{k,i}| \le \bar w_i`, the reachable lateral states at sample k are
exactly the zonotope

.. math::

    \mathcal X_k = \bar x_k \oplus \Phi^k (\mathcal X_0 - \bar x_0)
                   \oplus \bigoplus_{j=0}^{k-1} \Phi^{k-1-j}\,\Gamma_w \operatorname{diag}(\bar w)\,[-1, 1]^4,

where :math:`\bar x_k` is the nominal trajectory from the centre of :math:`\mathcal X_0` with
:math:`w = 0` (superposition: the loop is linear). The longitudinal position follows
Example 1's :math:`X = X_0 + v t` exactly. The tube holds the states at the sample times
:math:`k\,\Delta t`; an FCU that needs the motion between samples either chooses a small
``dt_s`` or enlarges the footprint by the distance travelled in :math:`\Delta t / 2`.
The tube is that of the linear loop (eq. (46), the LQR design model). The simulated vehicle
saturates (steering lock, friction circles; :mod:`hybrid.simulate`); where the nominal run
reaches a limit the linear superposition no longer describes the vehicle and the tube is
not sound for it. :attr:`ReachTube.saturated` says whether that happens. Its centres are the
*linear* nominal run either way (``simulate_tracking(..., saturate=False)``), so the tube's
maths does not depend on the limits. The flag only covers the nominal run: a member of the
tube far from the centre can reach a limit when the nominal does not.
The generators are computed in one batch from the powers :math:`\Phi^i` (no order
reduction: 4 + 4k generators at step k), so the tube is exact, not only an enclosure. They
are kept in factored form, :math:`\Phi^k G_0` per sample and
:math:`D_i = \Phi^i\Gamma_w\operatorname{diag}(\bar w)` per step (the generators of sample k
are :math:`\Phi^k G_0, D_{k-1}, \ldots, D_0`), so a tube over N samples takes O(N) memory and
its interval hull O(N) time (a running sum of :math:`|D_i|`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid._checks import array_of, positive
from hybrid.errors import HybridConfigError
from hybrid.lqr import LateralTracker
from hybrid.reference import LateralReference
from hybrid.simulate import TrackingTrajectory, discretise, scheduled_speed, simulate_tracking
from hybrid.vehicle import VehicleState
from hybrid.zonotope import Zonotope

__all__ = ["ReachTube", "reach_tube", "TubeHull", "reach_tube_hull"]


@dataclass(frozen=True, slots=True)
class ReachTube:
    """The lateral reach tube at N + 1 sample times, with what produced it.

    Parameters
    ----------
    time_s, x_m : ndarray, shape (N+1,)
        Sample times [s] and longitudinal positions [m].
    centers : ndarray, shape (N+1, 4)
        Nominal lateral states :math:`\\bar x_k`.
    initial_part : ndarray, shape (N+1, 4, p0)
        :math:`\\Phi^k G_0`: the initial set's generators propagated to sample k.
    disturbance_part : ndarray, shape (N, 4, nw)
        :math:`D_i = \\Phi^i \\Gamma_w \\operatorname{diag}(\\bar w)` (the columns of the
        disturbance bounds that are not 0); sample k has :math:`D_{k-1}, \\ldots, D_0`.
    initial : Zonotope
        :math:`\\mathcal X_0`.
    disturbance_bound : ndarray, shape (4,)
        :math:`\\bar w` [units of :math:`\\dot x`].
    speed_mps, dt_s : float
        Speed and step the tube was computed for.
    saturated : bool
        Whether the nominal run reaches a limit of the saturated plant (steering lock or a
        friction circle) at some sample or step midpoint. If ``True`` the tube, exact for the
        linear loop, is not sound for the simulated vehicle.
    """

    time_s: np.ndarray
    x_m: np.ndarray
    centers: np.ndarray
    initial_part: np.ndarray
    disturbance_part: np.ndarray
    initial: Zonotope
    disturbance_bound: np.ndarray
    speed_mps: float
    dt_s: float
    saturated: bool

    @property
    def generator_counts(self) -> np.ndarray:
        """Number of generators of :math:`\\mathcal X_k` at each sample, shape (N+1,)."""
        return self.initial_part.shape[2] + self.disturbance_part.shape[2] * np.arange(self.time_s.size)

    @property
    def generators(self) -> np.ndarray:
        """Generators of every :math:`\\mathcal X_k`, shape (N+1, 4, p0 + N nw): sample k's
        :math:`\\Phi^k G_0, D_{k-1}, \\ldots, D_0`, zero-padded to a common count (built on each call)."""
        n, nw = self.disturbance_part.shape[0], self.disturbance_part.shape[2]
        padded = np.concatenate([self.disturbance_part, np.zeros((1, 4, nw))])
        k, j = np.arange(n + 1)[:, None], np.arange(n)[None, :]
        blocks = padded[np.where(j < k, k - 1 - j, n)]  # (N+1, N, 4, nw): Phi^{k-1-j} Gamma_w diag(w)
        return np.concatenate([self.initial_part, blocks.transpose(0, 2, 1, 3).reshape(n + 1, 4, n * nw)], axis=2)

    def at(self, k: int) -> Zonotope:
        """:math:`\\mathcal X_k` as a :class:`Zonotope`."""
        d = self.disturbance_part[:k][::-1]                                  # D_{k-1}, ..., D_0
        blocks = d.transpose(1, 0, 2).reshape(4, d.shape[0] * d.shape[2])
        return Zonotope(self.centers[k], np.concatenate([self.initial_part[k], blocks], axis=1))

    def interval_hull(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds, shape (N+1, 4), of every lateral state at every sample."""
        radius = np.abs(self.initial_part).sum(axis=2)
        radius[1:] += np.cumsum(np.abs(self.disturbance_part).sum(axis=2), axis=0)
        return self.centers - radius, self.centers + radius

    def lateral_position_bounds_m(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds [m] on :math:`Y` at every sample (with :attr:`x_m`, the tube's :math:`S_o`)."""
        low, high = self.interval_hull()
        return low[:, 0], high[:, 0]

    def first_exit(self, lateral: np.ndarray, tol: float = 1e-6) -> int | None:
        """Index of the first sample of ``lateral`` (N+1, 4) outside the tube, or ``None`` (witness)."""
        states = array_of("lateral", lateral, (self.time_s.size, 4))
        low, high = self.interval_hull()
        slack = tol * (1.0 + np.abs(high - low))
        for k in range(states.shape[0]):
            if np.any(states[k] < low[k] - slack[k]) or np.any(states[k] > high[k] + slack[k]):
                return k
            if not self.at(k).contains(states[k], tol):
                return k
        return None


def reach_tube(
    tracker: LateralTracker,
    reference: LateralReference,
    initial: Zonotope,
    x0_m: float,
    speed_mps: float,
    dt_s: float,
    n_steps: int,
    disturbance_bound: np.ndarray,
    nominal: TrackingTrajectory | None = None,
) -> ReachTube:
    """Reach tube of the tracked vehicle along ``reference`` over ``n_steps`` samples.

    Parameters
    ----------
    tracker : LateralTracker
        Vehicle model and LQR weights.
    reference : LateralReference
        :math:`Y_p(x)` of the plan.
    initial : Zonotope
        Initial lateral states :math:`\\mathcal X_0 \\subset \\mathbb R^4` (e.g. :meth:`Zonotope.box`).
    x0_m : float
        Initial longitudinal position [m].
    speed_mps : float
        Constant speed [m/s] inside the model's range.
    dt_s : float
        Step [s], > 0 (Example 1's plan horizon: 39 steps of 0.2 s).
    n_steps : int
        Number of steps N >= 1.
    disturbance_bound : array_like, shape (4,)
        :math:`\\bar w \\ge 0`, the bound on the additive disturbance of each state derivative.
    nominal : TrackingTrajectory, optional
        The tube's centres if already simulated: the linear loop's run
        (``simulate_tracking(..., saturate=False)``) along ``reference`` from
        ``initial.center`` at ``x0_m`` and ``speed_mps``, ``n_steps`` steps of ``dt_s``. A run
        of the saturated plant that reaches no limit (``saturated`` nowhere set) is that
        same run. Its sample count, step, start and speed are checked.

    Returns
    -------
    ReachTube
        The linear loop's tube; :attr:`ReachTube.saturated` flags a nominal run that reaches
        a limit of the saturated plant (then the tube is not sound for the vehicle).
    """
    if initial.dim != 4:
        raise HybridConfigError("initial", f"zonotope of dimension {initial.dim}", "a zonotope in R^4")
    if not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise HybridConfigError("n_steps", n_steps, "an integer >= 1")
    n = int(n_steps)
    w_bar = array_of("disturbance_bound", disturbance_bound, (4,))
    if np.any(w_bar < 0.0):
        raise HybridConfigError("disturbance_bound", disturbance_bound, "bounds >= 0")
    dt = positive("dt_s", dt_s)
    d = discretise(tracker, speed_mps, dt)
    if nominal is None:
        start = VehicleState.from_lateral(x0_m, initial.center, speed_mps)
        nominal = simulate_tracking(tracker, reference, start, n * dt, dt, saturate=False)
    elif not (isinstance(nominal, TrackingTrajectory) and nominal.time_s.size == n + 1
              and np.array_equal(nominal.time_s, dt * np.arange(n + 1)) and nominal.x_m[0] == x0_m
              and np.all(nominal.speed_mps == speed_mps) and np.array_equal(nominal.lateral[0], initial.center)):
        raise HybridConfigError("nominal", type(nominal).__name__,
                                f"the run of {n} steps of {dt} s from the initial centre at x = {x0_m} m, "
                                f"{speed_mps} m/s")
    powers = np.empty((n + 1, 4, 4))
    powers[0] = np.eye(4)
    span = 1
    while span <= n:            # doubling: Phi^(span + j) = Phi^span Phi^j, j < span, in one batch
        step = d.phi @ powers[span - 1]
        top = min(2 * span, n + 1)
        powers[span:top] = step @ powers[:top - span]
        span = top
    w_gens = d.gamma_w[:, w_bar > 0.0] * w_bar[w_bar > 0.0]
    return ReachTube(nominal.time_s, nominal.x_m, nominal.lateral, powers @ initial.generators, powers[:n] @ w_gens,
                     initial, w_bar, float(speed_mps), dt, bool(nominal.saturated.any()))


@dataclass(frozen=True, slots=True)
class TubeHull:
    """Interval hull of the reach tube along a speed profile, at N + 1 samples.

    Parameters
    ----------
    time_s, x_m : ndarray, shape (N+1,)
        Sample times [s] (from 0) and longitudinal positions [m].
    low, high : ndarray, shape (N+1, 4)
        Bounds on :math:`[Y, \\Psi, \\alpha_T, \\dot\\Psi]` at every sample.
    saturated : bool
        Whether the nominal run reaches a limit of the saturated plant (then the hull, exact
        for the linear loop, is not sound for the simulated vehicle).
    """

    time_s: np.ndarray
    x_m: np.ndarray
    low: np.ndarray
    high: np.ndarray
    saturated: bool


def reach_tube_hull(
    tracker: LateralTracker,
    reference: LateralReference,
    initial: Zonotope,
    profile: tuple[np.ndarray, np.ndarray],
    dt_s: float,
    disturbance_bound: np.ndarray,
    plant: TrackingTrajectory | None = None,
) -> TubeHull:
    """Interval hull of the exact reach tube of the tracked vehicle along a given speed profile.

    The linear loop along a speed profile is time-varying: step k has the exact matrices
    :math:`\\Phi_k, \\Gamma_{w,k}` of the plant frozen at the gain table's speed of the step's
    start (as :func:`~hybrid.simulate.simulate_tracking` with ``profile`` flies it). The
    reachable lateral states at sample k are the zonotope :math:`\\bar x_k \\oplus G_k [-1, 1]^p`
    with :math:`G_0` the generators of :math:`\\mathcal X_0` and
    :math:`G_{k+1} = [\\Phi_k G_k,\\; \\Gamma_{w,k} \\operatorname{diag}(\\bar w)]` (no order
    reduction, so the hull is the tube's exact interval hull); the centres are the linear
    nominal run from the centre of :math:`\\mathcal X_0`.

    Parameters
    ----------
    tracker : LateralTracker
        Vehicle model and LQR weights.
    reference : LateralReference
        :math:`Y_p(x)` of the plan.
    initial : Zonotope
        Initial lateral states :math:`\\mathcal X_0 \\subset \\mathbb R^4`.
    profile : (ndarray, ndarray)
        Position [m] and speed [m/s] at the N + 1 samples (N >= 1), as for ``simulate_tracking``.
    dt_s : float
        Step [s], > 0.
    disturbance_bound : array_like, shape (4,)
        :math:`\\bar w \\ge 0`, the bound on the additive disturbance of each state derivative.
    plant : TrackingTrajectory, optional
        The saturated plant's run from the centre of :math:`\\mathcal X_0` along the same
        reference and profile, if already simulated (for :attr:`TubeHull.saturated`; where it
        reaches no limit it is the linear run, which is then not simulated again).
    """
    if initial.dim != 4:
        raise HybridConfigError("initial", f"zonotope of dimension {initial.dim}", "a zonotope in R^4")
    w_bar = array_of("disturbance_bound", disturbance_bound, (4,))
    if np.any(w_bar < 0.0):
        raise HybridConfigError("disturbance_bound", disturbance_bound, "bounds >= 0")
    dt = positive("dt_s", dt_s)
    x_m = array_of("profile.x_m", profile[0], (None,))
    n = x_m.size - 1
    if n < 1:
        raise HybridConfigError("profile", f"{x_m.size} samples", "at least 2 samples")
    start = VehicleState.from_lateral(float(x_m[0]), initial.center, float(np.asarray(profile[1])[0]))
    if plant is None:
        plant = simulate_tracking(tracker, reference, start, n * dt, dt, profile=profile)
    elif not (isinstance(plant, TrackingTrajectory) and plant.time_s.size == n + 1
              and np.array_equal(plant.x_m, x_m) and np.array_equal(plant.lateral[0], initial.center)):
        raise HybridConfigError("plant", type(plant).__name__,
                                f"the run of {n} steps along the profile from the initial set's centre")
    linear = plant if not plant.saturated.any() else simulate_tracking(tracker, reference, start, n * dt, dt,
                                                                       saturate=False, profile=profile)
    radius = np.empty((n + 1, 4))
    gens = initial.generators
    radius[0] = np.abs(gens).sum(axis=1)
    cols = w_bar > 0.0
    for k in range(n):
        d = discretise(tracker, scheduled_speed(tracker.params, float(linear.speed_mps[k])), dt)
        gens = np.concatenate([d.phi @ gens, d.gamma_w[:, cols] * w_bar[cols]], axis=1)
        radius[k + 1] = np.abs(gens).sum(axis=1)
    return TubeHull(linear.time_s, linear.x_m, linear.lateral - radius, linear.lateral + radius,
                    bool(plant.saturated.any()))
