"""Zonotope laws and membership against exact answers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hybrid.errors import HybridConfigError
from hybrid.zonotope import Zonotope

PROPERTY = settings(derandomize=True, deadline=None, max_examples=40)
coeffs = arrays(float, 3, elements=st.floats(-1.0, 1.0))


def test_membership_oracle_on_a_parallelogram() -> None:
    z = Zonotope(np.zeros(2), np.array([[1.0, 1.0], [0.0, 1.0]]))
    assert z.norm_of([2.0, 1.0]) == pytest.approx(1.0)  # vertex
    assert z.norm_of([3.0, 0.0]) == pytest.approx(3.0)
    assert z.contains([0.5, -0.5]) and not z.contains([2.0, -0.5])
    assert z.interval_hull()[1].tolist() == [2.0, 1.0]


def test_degenerate_zonotope_excludes_points_off_its_span() -> None:
    segment = Zonotope(np.zeros(2), np.array([[1.0], [0.0]]))
    assert segment.norm_of([0.5, 0.0]) == pytest.approx(0.5)
    assert segment.norm_of([0.0, 1e-3]) == np.inf
    point = Zonotope(np.ones(2), np.zeros((2, 0)))
    assert point.contains([1.0, 1.0]) and not point.contains([1.0, 1.1])


@PROPERTY
@given(coeffs, coeffs)
def test_linear_map_distributes_over_minkowski_sum(beta1: np.ndarray, beta2: np.ndarray) -> None:
    rng = np.random.default_rng(3)
    z1 = Zonotope(rng.normal(size=3), rng.normal(size=(3, 3)))
    z2 = Zonotope(rng.normal(size=3), rng.normal(size=(3, 3)))
    M = rng.normal(size=(3, 3))
    lhs = z1.minkowski_sum(z2).linear_map(M)
    rhs = z1.linear_map(M).minkowski_sum(z2.linear_map(M))
    np.testing.assert_allclose(lhs.center, rhs.center)
    np.testing.assert_allclose(lhs.generators, rhs.generators)
    point = M @ (z1.center + z1.generators @ beta1 + z2.center + z2.generators @ beta2)
    assert lhs.contains(point, tol=1e-7)
    low, high = lhs.interval_hull()
    assert np.all(point >= low - 1e-9) and np.all(point <= high + 1e-9)


def test_box_and_bad_input() -> None:
    box = Zonotope.box([0.0, 1.0], [2.0, 0.0])
    assert box.generators.shape == (2, 1)
    with pytest.raises(HybridConfigError, match=r"^radius = "):
        Zonotope.box([0.0], [-1.0])
    with pytest.raises(HybridConfigError, match=r"^generators = "):
        Zonotope(np.zeros(2), np.zeros((3, 1)))
    with pytest.raises(HybridConfigError, match=r"^other = "):
        box.minkowski_sum(Zonotope(np.zeros(3), np.eye(3)))
