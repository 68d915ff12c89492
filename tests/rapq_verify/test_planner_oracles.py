"""Planner against hand-solvable MDPs with exact answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rapq_verify.mdp import LocalMDP, Transitions
from rapq_verify.planner import solve
from rapq_verify.rewards import Normal, RewardModel, TruncatedNormal
from rapq_verify.safety import SafetyState as Z

from .models import chain_mdp


def _rewards(sa=Normal(2.0, 0.5), un=Normal(1e4, 0.0), tg=Normal(-1e4, 0.0)) -> RewardModel:
    return RewardModel(sa=sa, un=un, hr=TruncatedNormal(1e3, 1.0, 0.0, 1e4), lr=TruncatedNormal(5.0, 1.0, 0.0, 10.0),
                       tg=tg)


@pytest.mark.parametrize("method", ["vi", "convex"])
@pytest.mark.parametrize("alpha", [0.0, 0.3])
def test_self_loop_has_the_geometric_value(method, alpha) -> None:
    # one state, cost ~ N(2, 0.5^2) every step forever: Q = (c + alpha sigma^2 / 2) / (1 - gamma)
    gamma = 0.6
    mdp = chain_mdp(Z.SA, gamma, _rewards())
    r = solve(mdp, alpha, method=method)
    expected = (2.0 + alpha * 0.25 / 2) / (1 - gamma)
    assert abs(r.q[0, 0] - expected) <= r.certificate.bound + 1e-12
    assert r.certificate.bound <= 1e-6 * expected


@pytest.mark.parametrize("alpha", [0.0, 0.3])
def test_self_loop_paper_variant_discounts_the_immediate_cost(alpha) -> None:
    # eq. (g_a): g = (1/alpha) log E exp(alpha gamma R) = gamma c + alpha gamma^2 sigma^2 / 2
    gamma = 0.6
    r = solve(chain_mdp(Z.SA, gamma, _rewards()), alpha, variant="paper")
    expected = (gamma * 2.0 + alpha * gamma**2 * 0.25 / 2) / (1 - gamma)
    assert r.q[0, 0] == pytest.approx(expected, rel=1e-9)


def _lottery(p_crash: float) -> LocalMDP:
    # state 0 --(one action)--> un (cost 1e4) w.p. p, tg (cost -1e4) otherwise; both terminal
    p = np.zeros((3, 1, 3))
    p[0, 0, 1], p[0, 0, 2] = p_crash, 1 - p_crash
    p[1:, 0, 0] = 1.0
    return LocalMDP(transitions=Transitions.from_dense(p), safety=np.array([Z.SA.code, Z.UN.code, Z.TG.code]),
                    rewards=_rewards(), gamma=0.3)


@pytest.mark.parametrize("p_crash", [0.5, 1e-3, 1e-12])
def test_lottery_with_paper_magnitudes_is_exact_in_log_space(p_crash) -> None:
    alpha = 0.2
    r = solve(_lottery(p_crash), alpha)
    # (1/alpha) log(p e^{alpha 1e4} + (1 - p) e^{-alpha 1e4}), evaluated without overflow
    expected = np.logaddexp(math.log(p_crash) + alpha * 1e4, math.log1p(-p_crash) - alpha * 1e4) / alpha
    assert r.q[0, 0] == pytest.approx(expected, rel=1e-12)
    assert 0 < r.q[0, 0] < 1e4  # a risk premium, but never above the worst outcome
    neutral = solve(_lottery(p_crash), 0.0)
    assert neutral.q[0, 0] == pytest.approx(p_crash * 1e4 - (1 - p_crash) * 1e4, rel=1e-12, abs=1e-9)


def _fork() -> LocalMDP:
    """State 0 moves to state 1 or 2 w.p. 1/2 (no cost); in 1 action 0 reaches the goal and
    action 1 crashes, in 2 the other way round. Exact: V(1) = V(2) = Gamma. The paper's
    relaxation must commit to one next action for both next states."""
    p = np.zeros((5, 2, 5))
    p[0, :, 1] = p[0, :, 2] = 0.5
    p[1, 0, 4] = p[1, 1, 3] = 1.0    # state 3 = un, state 4 = tg
    p[2, 0, 3] = p[2, 1, 4] = 1.0
    p[3:, :, 3] = 1.0
    safety = np.array([Z.SA.code, Z.SA.code, Z.SA.code, Z.UN.code, Z.TG.code])
    rewards = RewardModel(sa=Normal(0.0, 0.0), un=Normal(10.0, 0.0), hr=TruncatedNormal(1.0, 1.0, 0.0, 2.0),
                          lr=TruncatedNormal(0.1, 0.1, 0.0, 0.2), tg=Normal(-1.0, 0.0))
    return LocalMDP(transitions=Transitions.from_dense(p), safety=safety, rewards=rewards, gamma=0.5)


@pytest.mark.parametrize("method", ["vi", "convex"])
def test_relaxed_form_is_strictly_above_the_exact_optimum_on_a_fork(method) -> None:
    alpha, gamma = 0.5, 0.5
    mdp = _fork()
    exact = solve(mdp, alpha, method=method)
    relaxed = solve(mdp, alpha, method=method, form="relaxed")
    # each answer lies within its own certificate's bound of the exact value
    assert abs(exact.q[0, 0] - gamma * -1.0) <= exact.certificate.bound + 1e-12
    expected_relaxed = np.logaddexp(math.log(0.5) + alpha * gamma * -1.0, math.log(0.5) + alpha * gamma * 10.0) / alpha
    assert abs(relaxed.q[0, 0] - expected_relaxed) <= relaxed.certificate.bound + 1e-12
    assert relaxed.q[0, 0] > exact.q[0, 0] + 2.0  # Corollary 1 fails for stochastic transitions
