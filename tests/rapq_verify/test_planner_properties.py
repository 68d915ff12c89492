"""Laws of the Bellman operators and cross-checks between independent solvers (Hypothesis)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import assume, event, given, strategies as st

from rapq_verify.planner import bellman, certify, draw_preview_samples, kernel_of, solve
from rapq_verify.planner.convex import ConvexProgram

from rapq_verify.errors import SolverError

from .models import PROPERTY, SLOW_PROPERTY, random_mdps, small_rewards

variants = st.sampled_from(["nested", "paper"])
forms = st.sampled_from(["exact", "relaxed"])
alphas = st.one_of(st.just(0.0), st.floats(1e-3, 2.0))


def _random_q(kernel, seed: int, spread: float = 20.0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-spread, spread, kernel.shape)


@PROPERTY
@given(mdp=random_mdps(), alpha=alphas, variant=variants, form=forms, seed=st.integers(0, 2**31))
def test_monotone(mdp, alpha, variant, form, seed) -> None:
    # Proposition 1: Q1 <= Q2  =>  T Q1 <= T Q2
    k = kernel_of(mdp, alpha, variant)
    q1 = _random_q(k, seed)
    q2 = q1 + np.random.default_rng(seed + 1).uniform(0, 5, k.shape)
    assert np.all(bellman(k, q1, form) <= bellman(k, q2, form) + 1e-9)


@PROPERTY
@given(mdp=random_mdps(), alpha=alphas, variant=variants, form=forms, seed=st.integers(0, 2**31),
       shift=st.floats(-50, 50))
def test_gamma_contraction_and_translation(mdp, alpha, variant, form, seed, shift) -> None:
    k = kernel_of(mdp, alpha, variant)
    q1, q2 = _random_q(k, seed), _random_q(k, seed + 7)
    d = np.abs(bellman(k, q1, form) - bellman(k, q2, form)).max()
    assert d <= mdp.gamma * np.abs(q1 - q2).max() + 1e-9
    # T(Q + c) = TQ + gamma c where every successor continues; never more than gamma |c| apart
    gap = bellman(k, q1 + shift, form) - bellman(k, q1, form)
    assert np.all(np.abs(gap) <= mdp.gamma * abs(shift) + 1e-9)
    full = (k.cont | (k.prob == 0)).all(axis=2) & ~k.terminal[:, None]
    assert np.allclose(gap[full], mdp.gamma * shift, atol=1e-8)


@PROPERTY
@given(mdp=random_mdps(), alpha=alphas, variant=variants, form=forms)
def test_bellman_inequality_chain_stays_below_the_fixed_point(mdp, alpha, variant, form) -> None:
    # Proposition 3 / eq. (24): Q <= TQ  =>  Q <= TQ <= T^2 Q <= ... <= Q*
    k = kernel_of(mdp, alpha, variant)
    star = solve(mdp, alpha, variant=variant, form=form).q
    lo, _ = k.q_bounds()
    q = np.full(k.shape, lo)
    q[k.terminal] = 0.0
    tol = 1e-9 * max(1.0, np.abs(star).max())
    for _ in range(6):
        nq = bellman(k, q, form)
        assert np.all(q <= nq + tol)
        assert np.all(nq <= star + tol)
        q = nq


@PROPERTY
@given(mdp=random_mdps(), alpha=alphas, variant=variants, form=forms, seed=st.integers(0, 2**31))
def test_certificate_bounds_the_true_error_of_any_q(mdp, alpha, variant, form, seed) -> None:
    k = kernel_of(mdp, alpha, variant)
    star = solve(mdp, alpha, variant=variant, form=form, rtol=1e-13).q
    q = star + np.random.default_rng(seed).normal(0, 1, k.shape)
    q[k.terminal] = 0.0
    cert = certify(k, q, form)
    assert np.abs(q - star).max() <= cert.bound * (1 + 1e-9) + 1e-9


@PROPERTY
@given(mdp=random_mdps(), alpha=st.floats(1e-3, 2.0), variant=variants)
def test_relaxed_form_is_never_below_the_exact_optimum(mdp, alpha, variant) -> None:
    exact = solve(mdp, alpha, variant=variant)
    relaxed = solve(mdp, alpha, variant=variant, form="relaxed")
    assert np.all(relaxed.q >= exact.q - 1e-8 * max(1.0, np.abs(exact.q).max()))


@SLOW_PROPERTY
@given(mdp=random_mdps(), alpha=st.one_of(st.just(0.0), st.floats(0.05, 0.2)), variant=variants, form=forms)
def test_convex_program_equals_value_iteration(mdp, alpha, variant, form) -> None:
    mdp = mdp.with_rewards(small_rewards()).with_gamma(min(mdp.gamma, 0.8))
    vi = solve(mdp, alpha, variant=variant, form=form)
    try:
        cvx = solve(mdp, alpha, method="convex", variant=variant, form=form)
    except SolverError as err:
        # the contract allows a refusal with a clear error, never a wrong answer; Hypothesis
        # fails the test (filter health check) if refusals are more than occasional
        event(f"convex refused: {err.status}")
        assume(False)
    scale = max(1.0, np.abs(vi.q).max())
    assert np.abs(cvx.q - vi.q).max() <= 1e-6 * scale
    assert np.abs(cvx.q - vi.q).max() <= cvx.certificate.bound + vi.certificate.bound + 1e-12


def test_convex_program_is_reused_through_parameters() -> None:
    from rapq_verify.highway import paper_highway

    mdp = paper_highway().mdp()
    m1 = mdp.with_rewards(mdp.rewards.scaled(1e-3))
    k1 = kernel_of(m1, 0.2, "nested")
    program = ConvexProgram(k1)
    first = program.solve(k1)
    # the next local MDP: new safety states (terminals move) and costs, same structure
    z = mdp.safety_map().copy()
    z[:, 30] = z[:, 10]
    m2 = m1.with_safety(z).with_rewards(mdp.rewards.scaled(2e-3))
    k2 = kernel_of(m2, 0.2, "nested")
    problem = program.problem
    second = program.solve(k2)
    assert program.problem is problem and program.solves == 2
    for res, model in ((first, m1), (second, m2)):
        ref = solve(model, 0.2).q
        assert np.abs(res.q - ref).max() <= 1e-6 * np.abs(ref).max()
    assert not np.allclose(first.q, second.q)


@pytest.mark.parametrize("variant", ["nested", "paper"])
def test_entropic_solution_is_continuous_as_alpha_goes_to_zero(variant) -> None:
    from rapq_verify.highway import paper_highway

    mdp = paper_highway().mdp()
    mdp = mdp.with_rewards(mdp.rewards.scaled(1e-3))
    neutral = solve(mdp, 0.0, variant=variant).q
    gaps = [np.abs(solve(mdp, a, variant=variant).q - neutral).max() for a in (1e-2, 1e-3, 1e-4, 1e-5)]
    assert all(b < a for a, b in itertools.pairwise(gaps))
    # first order in alpha (Lemma 1): the gap shrinks ten-fold per decade
    assert gaps[-1] > 0 and gaps[-1] / gaps[-2] == pytest.approx(0.1, rel=0.05)


@pytest.mark.parametrize("variant", ["nested", "paper"])
def test_sampled_model_converges_to_the_exact_one(variant) -> None:
    from .models import small_rewards
    from rapq_verify.mdp import LocalMDP, Transitions

    rng = np.random.default_rng(3)
    p = rng.random((5, 3, 5))
    p /= p.sum(axis=2, keepdims=True)
    mdp = LocalMDP(transitions=Transitions.from_dense(p), safety=np.array([1, 2, 3, 1, 4]), rewards=small_rewards(),
                   gamma=0.5)
    exact = solve(mdp, 0.4, variant=variant).q
    errors = []
    for n in (10, 100, 1000, 10000, 100000):
        sampled = solve(draw_preview_samples(mdp, n, 11), 0.4, variant=variant)
        assert sampled.model == "sampled" and sampled.seed == 11
        errors.append(np.abs(sampled.q - exact).max())
    # Monte Carlo rate: about sqrt(10) per decade; demand a 30-fold drop over four decades
    assert errors[-1] < errors[0] / 30 and errors[-1] < 0.05
    # reproducible from the seed
    again = solve(draw_preview_samples(mdp, 1000, 11), 0.4, variant=variant).q
    assert np.array_equal(again, solve(draw_preview_samples(mdp, 1000, 11), 0.4, variant=variant).q)


def test_lemma1_expansion_against_monte_carlo_of_the_static_objective() -> None:
    """For gamma = 1 the nested value is the static entropic risk of the policy's total cost
    (docs/planner.md: object 2 = object 1), and for small alpha it is E L + alpha/2 Var L (Lemma 1)."""
    from .models import small_rewards
    from rapq_verify.mdp import LocalMDP, Transitions
    from rapq_verify.safety import SafetyState as Z

    # acyclic: 0 -> {1, 2} -> {3, 4} -> terminal 5; one action
    p = np.zeros((6, 1, 6))
    p[0, 0, [1, 2]] = [0.3, 0.7]
    p[1, 0, [3, 4]] = [0.5, 0.5]
    p[2, 0, [3, 4]] = [0.2, 0.8]
    p[3, 0, 5] = p[4, 0, 5] = p[5, 0, 5] = 1.0
    safety = [Z.SA, Z.HR, Z.LR, Z.SA, Z.HR, Z.TG]
    mdp = LocalMDP(transitions=Transitions.from_dense(p), safety=np.array([z.code for z in safety]),
                   rewards=small_rewards(), gamma=1.0)
    rng = np.random.default_rng(5)
    n = 400_000
    s1 = np.where(rng.random(n) < 0.3, 1, 2)
    s2 = np.where(rng.random(n) < np.where(s1 == 1, 0.5, 0.2), 3, 4)
    law = {z: mdp.rewards.distribution(z) for z in Z}
    cost = np.zeros(n)
    for state_index, z in enumerate(safety):
        for hop in (s1, s2):
            mask = hop == state_index
            cost[mask] += law[z].sample(rng, int(mask.sum()))
    cost += law[Z.TG].sample(rng, n)
    mean, var = cost.mean(), cost.var()
    for alpha in (0.02, 0.05):
        value = solve(mdp, alpha).q[0, 0]
        mc = np.logaddexp.reduce(alpha * cost - np.log(n)) / alpha
        assert value == pytest.approx(mc, abs=0.02)           # object 2 == object 1 at gamma = 1
        assert value == pytest.approx(mean + alpha / 2 * var, abs=0.02 + 10 * alpha**2)
    assert solve(mdp, 0.0).q[0, 0] == pytest.approx(mean, abs=0.02)
