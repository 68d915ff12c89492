"""Acceptance on the paper's 11 x 39 x 3 grid (alpha = 0.2, gamma = 0.3), and solver errors."""

from __future__ import annotations

import re
from typing import Any

import numpy as np
import pytest

from rapq_verify.errors import ConfigError, RangeError, SolverError
from rapq_verify.highway import paper_highway
from rapq_verify.planner import ConvexSettings, draw_preview_samples, plan_path, solve

ALPHA = 0.2


@pytest.fixture(scope="module")
def mdp():
    return paper_highway().mdp()


@pytest.fixture(scope="module")
def reference(mdp):
    return {(v, f): solve(mdp, ALPHA, variant=v, form=f) for v in ("nested", "paper") for f in ("exact", "relaxed")}


def test_value_iteration_certificate_is_below_1e_8_relative(mdp, reference) -> None:
    for result in reference.values():
        assert result.certificate.relative <= 1e-8
        assert result.status == "converged" and result.solver == "value-iteration"
        assert np.all(np.isfinite(result.q)) and np.abs(result.q).max() > 1e3  # paper magnitudes: costs ~1e4


SOLVERS: dict[str, dict[str, Any]] = {
    "value iteration": dict(method="vi"),
    "convex": dict(method="convex"),
    "convex, widest range": dict(method="convex", convex=ConvexSettings(max_log_range=700)),
    "convex with fallback": dict(method="convex", fallback=True),
}


@pytest.mark.parametrize("variant", ["nested", "paper"])
@pytest.mark.parametrize("form", ["exact", "relaxed"])
@pytest.mark.parametrize("solver", sorted(SOLVERS))
def test_every_solver_agrees_or_refuses_with_the_range(mdp, reference, variant, form, solver) -> None:
    """Each solver either returns Q within its and the reference's certificates of the reference
    (value iteration, certified to 1e-8), or refuses with a RangeError naming the range. A
    refusal states an a-priori bound on the range, which must be at least the spread the
    reference's Q needs, alpha (max Q* - min Q*), and above what the settings accept; where that
    spread itself is above what they accept, a refusal (or the fallback) is due."""
    options = SOLVERS[solver]
    ref = reference[(variant, form)]
    needed = ALPHA * float(ref.q.max() - ref.q.min())
    accepted = options["convex"].max_log_range if "convex" in options else ConvexSettings().max_log_range
    try:
        result = solve(mdp, ALPHA, variant=variant, form=form, **options)
    except RangeError as err:
        assert options["method"] == "convex" and not options.get("fallback")
        assert re.search(r"alpha \* \(Q_max - Q_min\) <= .* exponential coordinates would span e\^", str(err))
        assert err.log_range >= needed                 # the bound holds for the true fixed point
        assert err.log_range > accepted
        return
    assert options["method"] == "vi" or needed <= accepted or options.get("fallback"), "no refusal where one is due"
    gap = float(np.abs(result.q - ref.q).max())
    assert gap <= result.certificate.bound + ref.certificate.bound
    assert result.certificate.relative <= 1e-8
    if options.get("fallback"):
        assert result.solver == "value-iteration" and result.fallback_reason is not None
        assert "exponential coordinates would span" in result.fallback_reason


def test_risk_neutral_lp_agrees_with_value_iteration_at_paper_magnitudes(mdp) -> None:
    for form in ("exact", "relaxed"):
        vi = solve(mdp, 0.0, form=form)
        lp = solve(mdp, 0.0, method="convex", form=form)
        assert lp.solver == f"lp-{form}/CLARABEL"
        assert np.abs(lp.q - vi.q).max() <= 1e-6 * np.abs(vi.q).max()


@pytest.mark.parametrize("variant", ["nested", "paper"])
@pytest.mark.parametrize("form", ["exact", "relaxed"])
def test_convex_program_agrees_on_a_representable_instance(mdp, variant, form) -> None:
    small = mdp.with_rewards(mdp.rewards.scaled(1e-3))
    vi = solve(small, ALPHA, variant=variant, form=form)
    cvx = solve(small, ALPHA, method="convex", variant=variant, form=form)
    assert cvx.q.size == 1287
    assert np.abs(cvx.q - vi.q).max() <= 1e-6 * np.abs(vi.q).max()
    assert cvx.certificate.relative <= 1e-6


def test_relaxed_is_above_exact_on_the_paper_grid(reference) -> None:
    for variant in ("nested", "paper"):
        gap = reference[(variant, "relaxed")].q - reference[(variant, "exact")].q
        assert gap.min() >= -1e-8 * np.abs(reference[(variant, "exact")].q).max()


def test_the_plan_avoids_every_unsafe_cell(mdp, reference) -> None:
    scenario = paper_highway()
    plan = plan_path(mdp, reference[("nested", "exact")], scenario.start_cell())
    assert plan.reached_goal and plan.cells[0] == (6, 0) and len(plan.cells) == 39
    z = mdp.safety_map()
    assert all(z[r, c] not in (0, 2) for r, c in plan.cells)  # never un (0) or hr (2)
    assert np.allclose(plan.waypoints_m[0], (0.0, 2.0)) and np.allclose(np.diff(plan.waypoints_m[:, 0]), 3.5)


def test_a_certificate_above_tolerance_is_refused(mdp) -> None:
    small = mdp.with_rewards(mdp.rewards.scaled(1e-3))
    with pytest.raises(SolverError, match=r"certificate bounds its error by .* above the tolerance 1e-12") as info:
        solve(small, ALPHA, method="convex", convex=ConvexSettings(certificate_rtol=1e-12))
    assert info.value.status == "certificate"


def test_an_inaccurate_status_is_refused(mdp) -> None:
    small = mdp.with_rewards(mdp.rewards.scaled(1e-3))
    with pytest.raises(SolverError, match=r"\((optimal_inaccurate|user_limit|solver_error)\)"):
        solve(small, ALPHA, method="convex", convex=ConvexSettings(clarabel=(("max_iter", 3),)))


def test_sampled_planner_is_reproducible_on_the_paper_grid(mdp) -> None:
    a = solve(draw_preview_samples(mdp, 50, 7), ALPHA)
    b = solve(draw_preview_samples(mdp, 50, 7), ALPHA)
    c = solve(draw_preview_samples(mdp, 50, 8), ALPHA)
    assert np.array_equal(a.q, b.q) and not np.array_equal(a.q, c.q)
    assert a.certificate.relative <= 1e-8 and a.seed == 7


@pytest.mark.parametrize("kwargs, match", [
    (dict(alpha=-0.1), r"alpha = -0\.1: expected a finite risk factor alpha >= 0"),
    (dict(alpha=float("nan")), r"alpha = nan"),
    (dict(alpha=0.2, method="newton"), r"method = 'newton'"),
    (dict(alpha=0.2, variant="x"), r"variant = 'x'"),
    (dict(alpha=0.2, form="y"), r"form = 'y'"),
    (dict(alpha=0.2, rtol=2.0), r"rtol = 2\.0"),
])
def test_bad_solver_arguments(mdp, kwargs, match) -> None:
    with pytest.raises(ConfigError, match=match):
        solve(mdp, **kwargs)


def test_bad_sampling_arguments(mdp) -> None:
    with pytest.raises(ConfigError, match=r"n_samples = 0"):
        draw_preview_samples(mdp, 0, 1)
    with pytest.raises(ConfigError, match=r"rng = 'seed'"):
        draw_preview_samples(mdp, 10, "seed")  # type: ignore[arg-type]  # the wrong type is the point
