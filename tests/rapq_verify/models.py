"""Small models and Hypothesis strategies shared by the planner tests."""

from __future__ import annotations

import numpy as np
from hypothesis import settings, strategies as st

from rapq_verify.mdp import LocalMDP, Transitions
from rapq_verify.rewards import Normal, RewardModel, TruncatedNormal
from rapq_verify.safety import SafetyState

PROPERTY = settings(derandomize=True, deadline=None, max_examples=60)
SLOW_PROPERTY = settings(derandomize=True, deadline=None, max_examples=15)


def small_rewards(scale: float = 1.0) -> RewardModel:
    return RewardModel(
        sa=Normal(0.0, 0.3 * scale),
        un=Normal(10.0 * scale, 0.5 * scale),
        hr=TruncatedNormal(4.0 * scale, 1.0 * scale, 0.0, 6.0 * scale),
        lr=TruncatedNormal(1.0 * scale, 0.5 * scale, 0.0, 2.0 * scale),
        tg=Normal(-3.0 * scale, 0.2 * scale),
        dominance_ratio=2.0,
    )


@st.composite
def random_mdps(draw, max_states: int = 6, max_actions: int = 3, gamma=None, absorbing: bool | None = None):
    """Random dense MDPs with random safety states; costs of order 1-10."""
    n_s = draw(st.integers(2, max_states))
    n_a = draw(st.integers(1, max_actions))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    p = rng.random((n_s, n_a, n_s)) * (rng.random((n_s, n_a, n_s)) < 0.6)
    p[:, :, 0] += 1e-3  # every row has mass
    p /= p.sum(axis=2, keepdims=True)
    safety = rng.integers(0, len(SafetyState), n_s)
    use_absorbing = draw(st.booleans()) if absorbing is None else absorbing
    g = draw(st.floats(0.1, 0.95)) if gamma is None else gamma
    scale = draw(st.sampled_from([0.1, 1.0]))
    return LocalMDP(transitions=Transitions.from_dense(p), safety=safety, rewards=small_rewards(scale),
                    gamma=g, absorbing=frozenset({SafetyState.UN, SafetyState.TG}) if use_absorbing else frozenset())


def chain_mdp(costs_state: SafetyState, gamma: float, rewards: RewardModel) -> LocalMDP:
    """One non-terminal state looping on itself with certainty."""
    tr = Transitions.from_dense(np.ones((1, 1, 1)))
    return LocalMDP(transitions=tr, safety=np.array([costs_state.code]), rewards=rewards, gamma=gamma,
                    absorbing=frozenset())
