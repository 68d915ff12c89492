"""An independent integrator of the sampled-data tracking loop, for cross-checks."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from hybrid.lqr import LateralTracker
from hybrid.vehicle import single_track_matrices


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
