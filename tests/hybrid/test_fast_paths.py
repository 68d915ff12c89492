"""The simulator's fast paths against the plain step-by-step plant they replace.

The linear recursion runs as a prefix scan and the saturated plant in stretches of steps
that stay in one saturation region (an affine map of RK4's stages); both only reassociate
floating-point sums, so they agree with the step-by-step oracle (``tests/hybrid/oracle.py``:
the exact linear step, or the scalar RK4 wherever the linear trial exceeds a limit) to
rounding, and every flag of an active limit is the same.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from hybrid.lqr import LateralTracker
from hybrid.manoeuvre import lane_change_reference
from hybrid.reference import LateralReference
from hybrid.simulate import (_affine_run, _doublings, _region_at, _region_step, _rk4_scalar, _step_model,
                             simulate_tracking)
from hybrid.vehicle import TABLE_II_INITIAL_STATE, VehicleState

from .oracle import stepwise_plant

TRACKER = LateralTracker()
REL_TOL = 1e-12
"""Agreement with the oracle, relative to max(1, |state|) (measured: at most a few 1e-14)."""


def _close(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.maximum(np.abs(a), np.abs(b))), initial=0.0))


def _reference(kind: int, y0: float, rng: np.random.Generator) -> LateralReference:
    if kind == 0:
        return LateralReference.constant(y0 + rng.uniform(-4.0, 4.0))        # a step: saturates hard
    if kind == 1:
        return lane_change_reference(rng.uniform(0.0, 20.0), y0, rng.choice([-1.0, 1.0]) * rng.uniform(1.0, 4.0),
                                     rng.uniform(5.0, 60.0))
    starts = np.cumsum(rng.uniform(5.0, 40.0, 3))
    return LateralReference(y0, starts, np.full(3, 4.0), rng.uniform(-3.0, 3.0, 3), np.zeros(3))


@settings(derandomize=True, deadline=None, max_examples=60)
@given(seed=st.integers(0, 2**32 - 1), kind=st.integers(0, 2), dt=st.sampled_from([0.01, 0.02, 0.05]),
       noise=st.booleans(), braking=st.booleans(), table_ii=st.booleans())
def test_simulation_equals_the_step_by_step_plant(seed, kind, dt, noise, braking, table_ii) -> None:
    rng = np.random.default_rng(seed)
    speed = float(rng.uniform(4.0, 25.0))
    if table_ii:
        start = VehicleState.from_lateral(0.0, TABLE_II_INITIAL_STATE.lateral, speed)
    else:
        start = VehicleState(0.0, rng.normal(0.0, 1.0), rng.normal(0.0, 0.1), rng.normal(0.0, 0.05),
                             rng.normal(0.0, 0.3), speed)
    n = int(rng.integers(1, 250))
    w = None
    if noise:
        w = np.zeros((n, 4))
        w[:, 3] = rng.normal(0.0, rng.choice([0.05, 2.0]), n)
    decel = float(rng.uniform(1.0, 6.0)) if braking else 0.0
    reference = _reference(kind, start.y_m, rng)
    run = simulate_tracking(TRACKER, reference, start, n * dt, dt, disturbance=w, decel_mps2=decel)
    lateral, saturated = stepwise_plant(TRACKER, reference, start, n * dt, dt, w, decel)
    assert _close(run.lateral, lateral) <= REL_TOL
    assert np.array_equal(run.saturated, saturated)


def test_table_ii_start_and_a_four_metre_step_agree_with_the_oracle_and_saturate() -> None:
    for reference, start in ((LateralReference.constant(0.0), TABLE_II_INITIAL_STATE),
                             (LateralReference.constant(4.0), VehicleState(0.0, 0.0, 0.0, 0.0, 0.0, 16.75))):
        for dt in (0.02, 0.05):
            run = simulate_tracking(TRACKER, reference, start, 8.0, dt)
            lateral, saturated = stepwise_plant(TRACKER, reference, start, 8.0, dt)
            assert saturated.sum() > 10                   # the fast saturated path is exercised
            assert _close(run.lateral, lateral) <= REL_TOL
            assert np.array_equal(run.saturated, saturated)


@pytest.mark.parametrize("steps", [1, 2, 3, 7, 8, 100, 5000, 9000])
def test_the_prefix_scan_is_the_recursion(steps: int) -> None:
    rng = np.random.default_rng(steps)
    phi = _step_model(TRACKER, 16.75, 16.75, 0.02, 0.0).disc.phi
    forcing = rng.normal(size=(3, steps, 4))
    x0 = rng.normal(size=(3, 4))
    expected = np.empty_like(forcing)
    x = x0
    for k in range(steps):
        x = x @ phi.T + forcing[:, k]
        expected[:, k] = x
    assert _close(_affine_run(_doublings(phi), x0, forcing), expected) <= REL_TOL


@settings(derandomize=True, deadline=None, max_examples=200)
@given(seed=st.integers(0, 2**32 - 1), dt=st.sampled_from([0.01, 0.02, 0.05]), speed=st.floats(3.0, 30.0))
def test_a_region_step_is_the_scalar_rk4_inside_its_region(seed, dt, speed) -> None:
    rng = np.random.default_rng(seed)
    model = _step_model(TRACKER, speed, speed, dt, 0.0)
    scale = rng.choice([0.02, 0.1, 0.3, 1.0])         # from the free region to every limit clipped
    x = rng.normal(0.0, scale * np.array([2.0, 0.3, 0.2, 1.0]))
    r0, r1 = rng.normal(0.0, 3.0 * scale, 2)
    w = rng.normal(0.0, [0.0, 0.0, 0.0, 1.0])
    region = _region_step(model.key, _region_at(model, x, float(r0)))
    inputs = np.concatenate([x, [r0, r1], w, [1.0]])
    flagged, inside = region.check(inputs[None])
    assert flagged[0] == model.trial(x[None], r0, r1, w[None])[1][0]
    if inside[0]:
        expected, active = _rk4_scalar(model, x, r0, r1, w, dt)
        assert _close(region.phi @ x + region.gamma @ inputs[4:], np.array(expected)) <= REL_TOL
        assert active == region.saturating
