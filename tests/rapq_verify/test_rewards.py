"""Reward distributions: exact log-MGFs against quadrature, laws, and every error path."""

from __future__ import annotations

from typing import Any

import math

import numpy as np
import pytest
from hypothesis import given, strategies as st
from scipy import integrate, stats

from rapq_verify.errors import ConfigError
from rapq_verify.rewards import Normal, RewardModel, TruncatedNormal, paper_reward_model
from rapq_verify.safety import SafetyState

from .models import PROPERTY


def _quad_log_mgf(dist: TruncatedNormal, t: float) -> float:
    a, b = (dist.low - dist.mean) / dist.std, (dist.high - dist.mean) / dist.std
    law = stats.truncnorm(a, b, loc=dist.mean, scale=dist.std)
    lo, hi = law.ppf(1e-15), law.ppf(1 - 1e-15)
    shift = t * hi  # integrate exp(t (x - hi)) to stay in range
    val, _ = integrate.quad(lambda x: np.exp(t * x - shift) * law.pdf(x), lo, hi, limit=200, epsabs=0, epsrel=1e-12)
    return math.log(val) + shift


@pytest.mark.parametrize("dist, t", [
    (TruncatedNormal(0.0, 1.0, -1.0, 2.0), 0.7),
    (TruncatedNormal(5.0, 1.0, 0.0, 10.0), 0.2),
    (TruncatedNormal(5.0, 1.0, 0.0, 10.0), -3.0),
    (TruncatedNormal(1.0e3, 1.0, 0.0, 1.0e4), 0.2),
    (TruncatedNormal(2.0, 3.0, 2.5, 3.0), 4.0),
    (TruncatedNormal(0.0, 1.0, 3.0, 4.0), 1.5),   # interval in the upper tail
    (TruncatedNormal(0.0, 1.0, -np.inf, 0.0), 2.0),
])
def test_truncated_log_mgf_matches_quadrature(dist: TruncatedNormal, t: float) -> None:
    assert dist.log_mgf(t) == pytest.approx(_quad_log_mgf(dist, t), rel=1e-9, abs=1e-9)


def test_normal_log_mgf_is_the_closed_form() -> None:
    d = Normal(3.0, 2.0)
    xs = np.linspace(-40, 46, 200001)
    numeric = math.log(np.trapezoid(np.exp(0.3 * xs) * stats.norm.pdf(xs, 3.0, 2.0), xs))
    assert d.log_mgf(0.3) == pytest.approx(numeric, rel=1e-8)
    assert Normal(1e4, 0.0).log_mgf(0.2) == pytest.approx(2000.0)


def test_paper_magnitudes_never_overflow() -> None:
    for state in SafetyState:
        d = paper_reward_model().distribution(state)
        for t in (0.2, 0.06, 1.0, 10.0):
            assert math.isfinite(d.log_mgf(t))
    # e^(0.2 * 1e4) overflows a double; its logarithm does not. Parent mean at the upper
    # bound: R = 1e4 - |Z|, so log E e^{tR} = t 1e4 + log E e^{-t|Z|}.
    val, _ = integrate.quad(lambda z: 2 * stats.norm.pdf(z) * np.exp(-0.2 * z), 0, 40, epsrel=1e-13)
    assert TruncatedNormal(1e4, 1.0, 0.0, 1e4).log_mgf(0.2) == pytest.approx(2000.0 + math.log(val), rel=1e-13)


@PROPERTY
@given(mean=st.floats(-1e4, 1e4), std=st.floats(1e-3, 1e3), width=st.floats(1e-2, 1e4),
       offset=st.floats(-3, 3), t=st.floats(1e-4, 5.0))
def test_truncated_log_mgf_jensen_and_support_bounds(mean, std, width, offset, t) -> None:
    low = mean + offset * std - width / 2
    d = TruncatedNormal(mean, std, low, low + width)
    value = d.log_mgf(t)
    assert math.isfinite(value)
    # Jensen: t E R <= log E e^{tR} <= t * high   (t > 0)
    scale = max(1.0, abs(t * d.high), abs(t * d.low))
    assert t * d.expected <= value + 1e-9 * scale
    assert value <= t * d.high + 1e-9 * scale


def test_samples_have_the_exact_mean_and_lie_in_the_interval() -> None:
    d = TruncatedNormal(1.0, 2.0, 0.0, 3.0)
    x = d.sample(np.random.default_rng(1), 200_000)
    assert x.min() >= 0.0 and x.max() <= 3.0
    assert x.mean() == pytest.approx(d.expected, abs=4 * x.std() / math.sqrt(x.size))
    # the sampled log-MGF converges to the exact one
    assert math.log(np.mean(np.exp(0.8 * x))) == pytest.approx(d.log_mgf(0.8), abs=0.01)


@pytest.mark.parametrize("make, field", [
    (lambda: Normal(float("nan"), 1.0), "mean"),
    (lambda: Normal(0.0, float("inf")), "std"),
    (lambda: Normal(0.0, -1.0), "std"),
    (lambda: TruncatedNormal(0.0, 0.0, 0.0, 1.0), "std"),
    (lambda: TruncatedNormal(float("inf"), 1.0, 0.0, 1.0), "mean"),
    (lambda: TruncatedNormal(0.0, 1.0, float("nan"), 1.0), "low"),
    (lambda: TruncatedNormal(0.0, 1.0, 2.0, 2.0), "low, high"),
    (lambda: TruncatedNormal(0.0, 1.0, 3.0, 1.0), "low, high"),
])
def test_bad_distribution_parameters_name_the_field(make, field) -> None:
    with pytest.raises(ConfigError, match=rf"^{field} = "):
        make()


def _model(**change: Any) -> RewardModel:
    base: dict[str, Any] = dict(sa=Normal(0, 0.1), un=Normal(1e4, 0.1), hr=TruncatedNormal(1e3, 1, 0, 1e4),
                lr=TruncatedNormal(5, 1, 0, 10), tg=Normal(-1e4, 0.1))
    base.update(change)
    return RewardModel(**base)


@pytest.mark.parametrize("change, field", [
    (dict(lr=TruncatedNormal(-1, 1, -2, 10)), r"rewards\.lr\.mean = -1\.0: expected M_lr > 0"),
    (dict(hr=TruncatedNormal(20, 1, 0, 1e4)), r"rewards\.hr\.mean = 20\.0: expected M_hr >> M_lr"),
    (dict(un=Normal(5e3, 0.1)), r"rewards\.un\.mean = 5000\.0: expected M >> M_hr"),
    (dict(tg=Normal(10.0, 0.1)), r"rewards\.tg\.mean = 10\.0: expected Gamma << 0"),
    (dict(hr=Normal(1e3, 1)), r"rewards\.hr = "),
    (dict(dominance_ratio=0.5), r"rewards\.dominance_ratio = 0\.5"),
])
def test_reward_model_enforces_the_papers_ordering(change, field) -> None:
    with pytest.raises(ConfigError, match=field):
        _model(**change)


def test_reward_model_from_mapping_names_nested_fields() -> None:
    good: dict[str, Any] = {"sa": {"mean": 0, "std": 0.1}, "un": {"mean": 1e4, "std": 0.1}, "tg": {"mean": -1e4, "std": 0.1},
            "hr": {"mean": 1e3, "std": 1, "low": 0, "high": 1e4}, "lr": {"mean": 5, "std": 1, "low": 0, "high": 10}}
    assert RewardModel.from_mapping(good) == paper_reward_model()
    bad = dict(good, hr={"mean": 1e3, "std": 1, "low": 5, "high": 5})
    with pytest.raises(ConfigError, match=r"rewards\.hr\.low, high"):
        RewardModel.from_mapping(bad)
    with pytest.raises(ConfigError, match=r"rewards\.xx"):
        RewardModel.from_mapping(dict(good, xx={}))
    with pytest.raises(ConfigError, match=r"rewards\.sa = .*missing"):
        RewardModel.from_mapping({k: v for k, v in good.items() if k != "sa"})
    with pytest.raises(ConfigError, match=r"rewards\.sa = "):
        RewardModel.from_mapping(dict(good, sa={"mean": 0, "sd": 1}))


def test_scaling_scales_every_moment() -> None:
    m = paper_reward_model()
    s = m.scaled(1e-3)
    assert np.allclose(s.mean_table(), 1e-3 * m.mean_table())
    with pytest.raises(ConfigError, match=r"factor = 0\.0"):
        m.scaled(0.0)
