"""Replanning and the tight value-iteration loop: every fast path gives the plain one's result bit for bit
(cost layout, blocked sweep, certificate read off the last sweep, the FCU's pre-filter, whole reports),
and a warm start changes the sweeps, never what is certified."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from hypothesis import given, strategies as st

import hybrid
import rapq_verify.fcu as fcu_module
import rapq_verify.planner.models as models_module
import rapq_verify.planner.operators as ops_module
from rapq_verify import report as rpt
from rapq_verify.errors import ConfigError
from rapq_verify.highway import paper_highway
from rapq_verify.pipeline import HighwaySettings, plan_mdp
from rapq_verify.planner import certify, kernel_of, shifted_q, solve, value_iteration
from rapq_verify.planner.models import swept_cost_moments, zone_weights
from rapq_verify.planner.operators import Sweeper, bellman_t

from .models import PROPERTY, SLOW_PROPERTY, random_mdps
from .oracles import PlainSweeper, plain_cost_moments, plain_zone_weights
from .test_report import highway_results, without_timings

# the module, not the function of the same name that rapq_verify.planner exports
vi_module = importlib.import_module("rapq_verify.planner.value_iteration")


@pytest.fixture(scope="module")
def manoeuvre_mdp():
    """The local manoeuvre MDP of Example 1 at t = 0 (lane changes over several columns, strips)."""
    sc = paper_highway()
    return plan_mdp(sc, HighwaySettings(), hybrid.TABLE_II_INITIAL_STATE, sc.predicted())[0]


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Bit for bit (NaN-free arrays): the comparison every test here makes."""
    return a.shape == b.shape and a.dtype == b.dtype and \
        np.ascontiguousarray(a).tobytes() == np.ascontiguousarray(b).tobytes()


def test_the_bit_comparison_sees_one_ulp() -> None:
    # what the tests below assert is exact: a one-ulp change anywhere fails it
    a = np.linspace(-3.0, 7.0, 50)
    b = a.copy()
    b[17] = np.nextafter(b[17], np.inf)
    assert _same(a, a.copy()) and not _same(a, b)


def test_cost_layout_gives_the_plain_zone_weights_and_moments(manoeuvre_mdp) -> None:
    for mdp in (manoeuvre_mdp, paper_highway().mdp()):
        assert _same(zone_weights(mdp), plain_zone_weights(mdp))
        (a, b), mean = swept_cost_moments(mdp, (0.2, 0.06))
        (pa, pb), pmean = plain_cost_moments(mdp, (0.2, 0.06))
        assert _same(a, pa) and _same(b, pb) and _same(mean, pmean)
    # a second MDP on the same transitions (the next replan) reuses the layout and is still exact
    moved = manoeuvre_mdp.with_safety(np.roll(manoeuvre_mdp.safety_map(), 3, axis=1))
    assert models_module.sweep_layout(moved.transitions, moved.gamma) is \
        models_module.sweep_layout(manoeuvre_mdp.transitions, manoeuvre_mdp.gamma)
    assert _same(zone_weights(moved), plain_zone_weights(moved))


@PROPERTY
@given(mdp=random_mdps(max_states=7), alpha=st.sampled_from([0.0, 1e-5, 0.2, 3.0]),
       variant=st.sampled_from(["nested", "paper"]), form=st.sampled_from(["exact", "relaxed"]),
       block=st.sampled_from([1, 3, 4096]), seed=st.integers(0, 2**31))
def test_the_sweep_is_bellman_bit_for_bit(mdp, alpha, variant, form, block, seed) -> None:
    kernel = kernel_of(mdp, alpha, variant)
    qt = np.random.default_rng(seed).normal(0.0, 5.0, kernel.shape[::-1])
    with pytest.MonkeyPatch.context() as m:
        m.setattr(ops_module, "SWEEP_BLOCK", block)          # blocks of 1 and 3 states: every edge of a block
        out = Sweeper(kernel, form)(qt, np.empty_like(qt))
    assert _same(out, bellman_t(kernel, qt, form))


@PROPERTY
@given(mdp=random_mdps(max_states=7), alpha=st.sampled_from([0.0, 1e-5, 0.2, 3.0]),
       variant=st.sampled_from(["nested", "paper"]), form=st.sampled_from(["exact", "relaxed"]))
def test_value_iteration_is_the_plain_loop_and_its_certificate_is_certify(mdp, alpha, variant, form) -> None:
    kernel = kernel_of(mdp, alpha, variant)
    fast = value_iteration(kernel, form=form)
    with pytest.MonkeyPatch.context() as m:
        m.setattr(vi_module, "Sweeper", PlainSweeper)
        m.setattr(vi_module, "finish", _finish_by_certify)
        plain = value_iteration(kernel, form=form)
    assert _same(fast.q, plain.q) and fast.certificate == plain.certificate
    assert fast.iterations == plain.iterations and _same(fast.policy, plain.policy)
    # the certificate read off the last sweep is the one certify computes on the result
    assert fast.certificate == certify(kernel, fast.q, form)


def _finish_by_certify(kernel, q, *, tq=None, **kwargs):
    from rapq_verify.planner.result import finish
    return finish(kernel, q, **kwargs)                # the separate operator application, as before


def test_the_loops_planner_results_are_the_plain_ones(manoeuvre_mdp, monkeypatch) -> None:
    for alpha in (0.0, 0.2):
        fast = solve(manoeuvre_mdp, alpha)
        with monkeypatch.context() as m:
            m.setattr(models_module, "zone_weights", plain_zone_weights)
            m.setattr(vi_module, "Sweeper", PlainSweeper)
            m.setattr(vi_module, "finish", _finish_by_certify)
            plain = solve(manoeuvre_mdp, alpha)
        assert _same(fast.q, plain.q) and fast.certificate == plain.certificate and _same(fast.policy, plain.policy)


@SLOW_PROPERTY
@given(mdp=random_mdps(max_states=7), alpha=st.sampled_from([0.0, 1e-5, 0.2, 3.0]),
       variant=st.sampled_from(["nested", "paper"]), form=st.sampled_from(["exact", "relaxed"]),
       seed=st.integers(0, 2**31), spread=st.sampled_from([0.0, 1e-3, 10.0, 1e4]))
def test_a_warm_start_changes_the_sweeps_not_what_is_certified(mdp, alpha, variant, form, seed, spread) -> None:
    kernel = kernel_of(mdp, alpha, variant)
    cold = value_iteration(kernel, form=form, rtol=1e-12)
    q0 = cold.q + spread * np.random.default_rng(seed).standard_normal(cold.q.shape)
    warm = value_iteration(kernel, form=form, rtol=1e-12, q0=q0)
    assert warm.certificate == certify(kernel, warm.q, form)        # computed from scratch on the result
    assert np.abs(warm.q - cold.q).max() <= warm.certificate.bound + cold.certificate.bound
    assert warm.certificate.bound <= 1e-9 * max(1.0, np.abs(cold.q).max())     # and accurate, as from 0
    if spread == 0.0:
        assert warm.iterations <= 2                                    # started at the answer


def test_a_replan_warm_started_from_the_shifted_plan(manoeuvre_mdp) -> None:
    sc = paper_highway()
    ego = hybrid.TABLE_II_INITIAL_STATE
    speed = ego.speed_mps
    dt = sc.grid.cell_length_m / speed
    later = sc.predicted(x_m=np.array([v.x_m + v.speed_mps * dt for v in sc.vehicles]))
    ego1 = hybrid.VehicleState(x_m=ego.x_m + sc.grid.cell_length_m, y_m=ego.y_m, yaw_rad=0.0, sideslip_rad=0.0,
                               yaw_rate_radps=0.0, speed_mps=speed)
    second = plan_mdp(sc, HighwaySettings(), ego1, later)[0]
    assert second.transitions is manoeuvre_mdp.transitions            # one grid, one controller: one kernel layout
    assert second.grid is not None
    for alpha in (0.0, 0.2):
        previous = solve(manoeuvre_mdp, alpha)
        warm = solve(second, alpha, warm_start=shifted_q(previous, second.grid, 1))
        cold = solve(second, alpha)
        assert warm.certificate == certify(kernel_of(second, alpha, "nested"), warm.q, "exact")
        assert np.abs(warm.q - cold.q).max() <= warm.certificate.bound + cold.certificate.bound
        # each one's certified choice is optimal for the other to within both certificates (where the
        # two Q differ by less than that, the greedy's tie rule may pick differently: a plan can change)
        slack = 2 * (warm.certificate.bound + cold.certificate.bound) * (1 + 1e-9)
        rows = np.arange(second.n_states)
        assert np.all(cold.q[rows, warm.policy] <= cold.values + slack)
        assert np.all(warm.q[rows, cold.policy] <= warm.values + slack)


def test_shifted_q_moves_the_plan_by_the_columns_travelled() -> None:
    grid = paper_highway().grid
    q = np.arange(grid.n_states * 3, dtype=float).reshape(grid.n_states, 3)
    cube = q.reshape(grid.rows, grid.cols, 3)
    moved = shifted_q(q, grid, 2).reshape(grid.rows, grid.cols, 3)
    assert np.array_equal(moved[:, :-2], cube[:, 2:])
    assert np.array_equal(moved[:, -2:], np.repeat(cube[:, -1:], 2, axis=1))
    assert np.array_equal(shifted_q(q, grid, 0), q) and not shifted_q(q, grid, grid.cols).any()
    with pytest.raises(ConfigError, match="columns"):
        shifted_q(q, grid, -1)
    with pytest.raises(ConfigError, match=r"previous\.q"):
        shifted_q(q[:10], grid, 1)
    with pytest.raises(ConfigError, match="q0"):
        value_iteration(kernel_of(paper_highway().mdp(), 0.0, "nested"), q0=np.zeros((3, 3)))


def _plain_check(self, footprints, risk):
    """The FCU's check with every pair near touching decided by FCL (the pre-filter's numpy "in contact"
    class switched off): the check before the pre-filter decided overlaps itself."""
    original = fcu_module._classify
    fcu_module._classify = lambda *a: (original(*a)[0], np.zeros_like(original(*a)[0]))
    try:
        return _FAST_CHECK(self, footprints, risk)
    finally:
        fcu_module._classify = original


_FAST_CHECK = fcu_module.FeasibilityChecker.check


def test_reports_are_byte_identical_with_and_without_the_fast_paths(monkeypatch) -> None:
    # the built-in highway scenario (both variants), as the report tests run it, with every fast
    # path of this change and with the plain implementation each one replaced. The report keeps
    # fixed significant digits, so this sees a change of 1e-9 relative in value iteration's sweep
    # or one wrong FCU pair class (checked with such stubs), not a last bit: the tests above
    # show those bit for bit
    fast = without_timings(rpt.build_report(None, highway_results(0)))
    with monkeypatch.context() as m:
        m.setattr(models_module, "zone_weights", plain_zone_weights)
        m.setattr(vi_module, "Sweeper", PlainSweeper)
        m.setattr(vi_module, "finish", _finish_by_certify)
        m.setattr(fcu_module.FeasibilityChecker, "check", _plain_check)
        plain = without_timings(rpt.build_report(None, highway_results(0)))
    assert fast == plain


def test_the_occupancy_is_computed_once_per_env_update_and_shared_with_the_planner(monkeypatch) -> None:
    # the RAU of an env update and the planner's local MDP at that instant read one occupancy
    # (rapq_verify.highway keeps the last few, keyed by every argument): one computation per
    # risk assessment, none for the plans
    import rapq_verify.highway as highway_module
    from rapq_verify.pipeline import run_highway

    calls = []
    original = highway_module.cv_occupancy_strips

    def counted(*args, **kwargs):
        calls.append(args[0].x_min_m)
        return original(*args, **kwargs)

    monkeypatch.setattr(highway_module, "cv_occupancy_strips", counted)
    highway_module._occupancy_strips.cache_clear()
    run = run_highway(settings=HighwaySettings(horizon_s=3.0), seed=0)
    assert run.plans and len(calls) == len(run.rau)
    assert sorted(calls) == sorted(r.x_min_m for r in run.rau)
