"""reach.markov: oracles with exact answers, laws of propagation and pruning, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings as hsettings, strategies as st

from reach import MarkovChain, ReachConfigError, as_column_stochastic

PROPS = hsettings(derandomize=True, deadline=None, max_examples=40)


def gamblers_ruin(n: int, p_win: float) -> sp.csc_array:
    """Column-stochastic chain on capital 0..n; 0 and n absorbing."""
    rows, cols, vals = [0, n], [0, n], [1.0, 1.0]
    for i in range(1, n):
        rows += [i + 1, i - 1]
        cols += [i, i]
        vals += [p_win, 1.0 - p_win]
    return sp.csc_array((vals, (rows, cols)), shape=(n + 1, n + 1))


def ruin_oracle(n: int, p_win: float) -> np.ndarray:
    """P(reach n before 0 | start i) = (1 - r^i) / (1 - r^n), r = q / p (i / n when fair)."""
    i = np.arange(n + 1)
    if p_win == 0.5:
        return i / n
    r = (1.0 - p_win) / p_win
    return (1.0 - r**i) / (1.0 - r**n)


@pytest.mark.parametrize("p_win", [0.3, 0.5, 0.55])
def test_gamblers_ruin_absorption_matches_closed_form(p_win: float) -> None:
    n = 10
    chain = MarkovChain(gamblers_ruin(n, p_win))
    b = chain.absorption_probabilities([0, n])
    np.testing.assert_allclose(b[1], ruin_oracle(n, p_win), atol=1e-12)
    np.testing.assert_allclose(b.sum(axis=0), 1.0, atol=1e-12)


def test_gamblers_ruin_propagation_converges_to_absorption() -> None:
    n, p_win, start = 8, 0.45, 3
    chain = MarkovChain(gamblers_ruin(n, p_win))
    p0 = np.zeros(n + 1)
    p0[start] = 1.0
    prop = chain.propagate(p0, 2000)
    assert prop.p_time[-1][n] == pytest.approx(ruin_oracle(n, p_win)[start], abs=1e-10)
    assert prop.p_time[-1][0] == pytest.approx(1.0 - ruin_oracle(n, p_win)[start], abs=1e-10)


@pytest.mark.parametrize(("a", "b"), [(0.1, 0.3), (0.9, 0.05), (0.5, 0.5)])
def test_two_state_stationary_distribution(a: float, b: float) -> None:
    # column j is the distribution after leaving j: P(0 -> 1) = a, P(1 -> 0) = b
    chain = MarkovChain(np.array([[1 - a, b], [a, 1 - b]]))
    np.testing.assert_allclose(chain.stationary_distribution(), [b / (a + b), a / (a + b)], atol=1e-12)
    prop = chain.propagate([1.0, 0.0], 400)
    np.testing.assert_allclose(prop.p_time[-1], [b / (a + b), a / (a + b)], atol=1e-9)


@st.composite
def stochastic_matrices(draw: st.DrawFn) -> np.ndarray:
    n = draw(st.integers(2, 12))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    m = rng.random((n, n)) * (rng.random((n, n)) < 0.5)
    m[rng.integers(n, size=n), np.arange(n)] += 1e-3  # no empty column
    return m / m.sum(axis=0, keepdims=True)


@PROPS
@given(stochastic_matrices(), st.sampled_from([0.0, 1e-3, 0.05]))
def test_propagation_keeps_probabilities_and_accounts_pruned_mass(m: np.ndarray, prune: float) -> None:
    n = m.shape[0]
    chain = MarkovChain(m, interval=m)
    p0 = np.full(n, 1.0 / n)
    prop = chain.propagate(p0, 12, prune_below=prune)
    assert np.all(prop.p_time >= 0.0) and np.all(prop.p_time <= 1.0)
    cumulative = np.concatenate([[0.0], np.cumsum(prop.pruned_mass)])
    np.testing.assert_allclose(prop.p_time.sum(axis=1) + cumulative, 1.0, atol=1e-12)
    assert prop.p_interval is not None  # the chain has an interval matrix
    np.testing.assert_allclose(prop.p_interval.sum(axis=1) + cumulative[:-1], 1.0, atol=1e-12)
    if prune > 0.0:
        assert np.all((prop.p_time[1:] == 0.0) | (prop.p_time[1:] >= prune))
    else:
        assert prop.total_pruned_mass == 0.0


def test_pruning_reports_exactly_the_removed_mass() -> None:
    m = np.array([[0.999, 0.0], [0.001, 1.0]])
    prop = MarkovChain(m).propagate([1.0, 0.0], 1, prune_below=0.01)
    assert prop.pruned_mass[0] == pytest.approx(0.001, abs=1e-15)
    np.testing.assert_array_equal(prop.p_time[1], [0.999, 0.0])


def test_inputs_are_not_modified_and_results_read_only() -> None:
    p0 = np.array([0.25, 0.75])
    prop = MarkovChain(np.array([[0.5, 0.5], [0.5, 0.5]])).propagate(p0, 2)
    np.testing.assert_array_equal(p0, [0.25, 0.75])
    with pytest.raises(ValueError):
        prop.p_time[0, 0] = 1.0


def test_non_stochastic_matrix_is_rejected() -> None:
    with pytest.raises(ReachConfigError, match=r"transition = 'column 1 sums to 0.9'"):
        MarkovChain(np.array([[1.0, 0.4], [0.0, 0.5]]))
    with pytest.raises(ReachConfigError, match=r"entries in \[0, 1\]"):
        as_column_stochastic("phi", np.array([[1.5, 0.0], [-0.5, 1.0]]))
    with pytest.raises(ReachConfigError, match=r"square"):
        as_column_stochastic("phi", np.ones((2, 3)) / 2)


def test_probability_vector_not_summing_to_one_is_rejected() -> None:
    chain = MarkovChain(np.eye(3))
    with pytest.raises(ReachConfigError, match=r"p0 = .*sum = 0.9"):
        chain.propagate([0.3, 0.3, 0.3], 2)
    with pytest.raises(ReachConfigError, match=r"p0 = .*3 probabilities, found 2"):
        chain.propagate([0.5, 0.5], 2)
    with pytest.raises(ReachConfigError, match=r"n_steps = 0"):
        chain.propagate([1.0, 0.0, 0.0], 0)
    with pytest.raises(ReachConfigError, match=r"prune_below = -1"):
        chain.propagate([1.0, 0.0, 0.0], 1, prune_below=-1.0)


def test_absorbing_states_are_checked() -> None:
    chain = MarkovChain(gamblers_ruin(4, 0.5))
    with pytest.raises(ReachConfigError, match=r"absorbing = \[1\]: expected states with Phi_aa = 1"):
        chain.absorption_probabilities([1])
    with pytest.raises(ReachConfigError, match=r"absorbing = \[9\]"):
        chain.absorption_probabilities([9])


def test_reducible_chain_has_no_unique_stationary_distribution() -> None:
    with pytest.raises(ReachConfigError, match=r"irreducible"):
        MarkovChain(np.eye(2)).stationary_distribution()
