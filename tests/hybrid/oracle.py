"""Independent and step-by-step implementations of the tracking loop and its tube, for cross-checks (tests, bench)."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from hybrid.lqr import LateralTracker
from hybrid.vehicle import single_track_matrices
from hybrid.zonotope import Zonotope


def integrate_loop(
    tracker: LateralTracker, speed_mps: float, reference: np.ndarray, x0: np.ndarray, w: np.ndarray, dt_s: float
) -> np.ndarray:
    """States (N+1, 4) of x' = A x - B K (x - [r, 0, 0, 0]) + w_k by scipy's DOP853, step by step.

    ``reference`` holds the N + 1 samples r_k (linearly interpolated within a step, as the
    digital controller sees them); ``w`` (N, 4) is held constant over each step.
    """
    A, B = single_track_matrices(tracker.params, speed_mps)
    K = tracker.gain(speed_mps)
    out = [np.asarray(x0, dtype=float)]
    for k in range(w.shape[0]):
        def rhs(t: float, z: np.ndarray, k: int = k) -> np.ndarray:
            ref = reference[k] + (reference[k + 1] - reference[k]) * (t - k * dt_s) / dt_s
            return A @ z - B @ (K @ (z - np.array([ref, 0.0, 0.0, 0.0]))) + w[k]

        step = solve_ivp(rhs, (k * dt_s, (k + 1) * dt_s), out[-1], method="DOP853", rtol=1e-11, atol=1e-12)
        out.append(step.y[:, -1])
    return np.array(out)


def stepwise_plant(tracker: LateralTracker, reference, initial, horizon_s: float, dt_s: float,
                   disturbance: np.ndarray | None = None, decel_mps2: float = 0.0,
                   floor_mps: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The saturated plant one step at a time, as :mod:`hybrid.simulate` first integrated it: lateral states
    (N+1, 4) and where a limit is active (N+1,): at the sample (steering command, or an axle force from
    the applied steering, beyond its limit) or inside the step from it (an RK4 stage).

    Every step is the exact linear step unless that step's linear trial exceeds a limit at its
    start, middle or end; such a step is integrated by the scalar RK4 (``_rk4_scalar``). No
    stretches, no affine regions, no prefix scan: the oracle of the fast paths.
    """
    from hybrid.simulate import _rk4_scalar, _step_model, scheduled_speed, speed_profile

    params = tracker.params
    n = round(horizon_s / dt_s)
    floor = params.min_speed_mps if floor_mps is None else floor_mps
    x_m, speed = speed_profile(initial.x_m, initial.speed_mps, dt_s, n, decel_mps2, floor)
    r = reference.y_m(x_m)
    constant = decel_mps2 == 0.0 or initial.speed_mps <= floor
    lateral = np.empty((n + 1, 4))
    lateral[0] = initial.lateral
    active = np.zeros(n + 1, dtype=bool)
    models = []
    for k in range(n + 1):
        if constant:
            models.append(_step_model(tracker, initial.speed_mps, initial.speed_mps, dt_s, 0.0))
        else:
            j = min(k, n - 1)
            decel = (speed[j] - speed[j + 1]) / dt_s
            models.append(_step_model(tracker, float(speed[k]), scheduled_speed(params, speed[k]), dt_s, float(decel)))
    for k in range(n):
        model = models[k]
        x, d = lateral[k], model.disc
        w = None if disturbance is None else disturbance[k]
        end = d.phi @ x + d.gamma_ref0 * r[k] + d.gamma_ref1 * r[k + 1] + (0.0 if w is None else d.gamma_w @ w)
        phi_h, g0_h, g1_h, gw_h = model.half
        mid = phi_h @ x + g0_h * r[k] + g1_h * r[k + 1] + (0.0 if w is None else gw_h @ w)
        over = [np.any(np.abs(model.rows @ z + ref * model.ref) > model.limits)
                for z, ref in ((x, r[k]), (mid, 0.5 * (r[k] + r[k + 1])), (end, r[k + 1]))]
        if any(over):
            lateral[k + 1], active[k] = _rk4_scalar(model, x, r[k], r[k + 1], w, dt_s)
        else:
            lateral[k + 1] = end
    for k, model in enumerate(models):
        command = model.rows[0] @ lateral[k] + model.ref[0] * r[k]
        delta = np.clip(command, -model.limits[0], model.limits[0])
        front = model.rows[1] @ lateral[k] + model.ref[1] * r[k] + params.cornering_stiffness_npr * (delta - command)
        rear = model.rows[2] @ lateral[k]
        active[k] |= bool(abs(command) > model.limits[0] or abs(front) > model.limits[1] or abs(rear) > model.limits[2])
    return lateral, active


def dense_generators(phi: np.ndarray, gamma_w: np.ndarray, initial: Zonotope, w_bar: np.ndarray,
                     n: int) -> np.ndarray:
    """Oracle: the (N+1, 4, p0 + N nw) generators as first built, from powers of Phi taken one at a time."""
    powers = [np.eye(4)]
    for _ in range(n):
        powers.append(phi @ powers[-1])
    w_gens = gamma_w[:, w_bar > 0.0] * w_bar[w_bar > 0.0]
    out = np.zeros((n + 1, 4, initial.generators.shape[1] + n * w_gens.shape[1]))
    for k in range(n + 1):
        blocks = [powers[k] @ initial.generators] + [powers[k - 1 - j] @ w_gens for j in range(k)]
        out[k, :, :sum(b.shape[1] for b in blocks)] = np.hstack(blocks)
    return out
