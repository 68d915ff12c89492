"""Reward (cost) distributions of the local MDP and their exact moment terms.

Costs are minimised throughout. The paper (Section III, list after Definition 2) draws the
immediate cost of a transition from a distribution keyed by the safety state of the
*next* cell:

=========  ==============================================  =====================
state      distribution                                    paper's magnitude
=========  ==============================================  =====================
``sa``     normal, mean 0, very small variance              0
``un``     normal, mean ``M``                               ``M >> 0``
``hr``     truncated normal, parent mean ``M_hr``           ``M > M_hr >> 0``
``lr``     truncated normal, parent mean ``M_lr``           ``M_hr > M_lr > 0``
``tg``     normal, mean ``Gamma``                           ``-Gamma >> 0``
``cp``     as ``sa`` (the ego's own cell)                   0
=========  ==============================================  =====================

The risk-averse Bellman operators need the moment generating function
:math:`\\mathbb{E}\\exp(tR)` with :math:`t = \\alpha` or :math:`t = \\alpha\\gamma`. With
the paper's magnitudes (``1e4``) and ``alpha = 0.2`` it is ``e^2000``: it is therefore only
ever computed as a logarithm, :meth:`Normal.log_mgf` and :meth:`TruncatedNormal.log_mgf`,
which are exact and finite for any finite ``t``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
from scipy import special, stats

from ._validate import real, std_dev
from .errors import ConfigError
from .safety import SafetyState

__all__ = [
    "Normal",
    "TruncatedNormal",
    "RewardDistribution",
    "RewardModel",
    "paper_reward_model",
]


@dataclass(frozen=True, slots=True)
class Normal:
    """Normal cost distribution :math:`\\mathcal{N}(\\mu, \\sigma^2)`.

    Parameters
    ----------
    mean : float
        Mean :math:`\\mu` (cost units).
    std : float
        Standard deviation :math:`\\sigma \\ge 0`; ``0`` is a deterministic cost.
    """

    mean: float
    std: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "mean", real("mean", self.mean))
        object.__setattr__(self, "std", std_dev("std", self.std))

    @property
    def expected(self) -> float:
        """:math:`\\mathbb{E} R = \\mu`."""
        return self.mean

    def log_mgf(self, t: float) -> float:
        """Exact :math:`\\log \\mathbb{E} \\exp(tR) = \\mu t + \\sigma^2 t^2 / 2`."""
        return self.mean * t + 0.5 * (self.std * t) ** 2

    def sample(self, rng: np.random.Generator, size: int | tuple[int, ...]) -> np.ndarray:
        """Draw ``size`` samples with the generator ``rng``."""
        return rng.normal(self.mean, self.std, size=size)


@dataclass(frozen=True, slots=True)
class TruncatedNormal:
    """Normal :math:`\\mathcal{N}(\\mu, \\sigma^2)` truncated to ``[low, high]``.

    Parameters
    ----------
    mean, std : float
        Mean and standard deviation of the *parent* normal; ``std > 0``.
    low, high : float
        Truncation interval, ``low < high``; either end may be infinite, not both equal.
    """

    mean: float
    std: float
    low: float
    high: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "mean", real("mean", self.mean))
        std = real("std", self.std)
        if std <= 0:
            raise ConfigError("std", std, "a parent standard deviation > 0")
        object.__setattr__(self, "std", std)
        for name in ("low", "high"):
            object.__setattr__(self, name, real(name, getattr(self, name), allow_inf=True))
        if not self.low < self.high:
            raise ConfigError(
                "low, high", (self.low, self.high), "a non-empty truncation interval low < high"
            )
        a, b = self._standard_bounds()
        if not math.isfinite(_log_ndtr_diff(b, a)):
            raise ConfigError(
                "low, high",
                (self.low, self.high),
                f"an interval with positive probability under N({self.mean}, {self.std}^2)",
            )

    def _standard_bounds(self) -> tuple[float, float]:
        return (self.low - self.mean) / self.std, (self.high - self.mean) / self.std

    @property
    def expected(self) -> float:
        """:math:`\\mathbb{E} R` of the truncated distribution."""
        a, b = self._standard_bounds()
        log_z = _log_ndtr_diff(b, a)
        pdf_a = math.exp(float(stats.norm.logpdf(a)) - log_z)
        pdf_b = math.exp(float(stats.norm.logpdf(b)) - log_z)
        return self.mean + self.std * (pdf_a - pdf_b)

    def log_mgf(self, t: float) -> float:
        """Exact log moment generating function, evaluated in log space.

        .. math::

            \\log \\mathbb{E} e^{tR} = \\mu t + \\frac{\\sigma^2 t^2}{2}
              + \\log\\bigl[\\Phi(b' - \\sigma t) - \\Phi(a' - \\sigma t)\\bigr]
              - \\log\\bigl[\\Phi(b') - \\Phi(a')\\bigr],

        with :math:`a' = (\\text{low} - \\mu)/\\sigma`, :math:`b' = (\\text{high} - \\mu)/\\sigma`.
        Differences of :math:`\\Phi` are formed from ``scipy.special.log_ndtr`` on the
        side of the distribution where they do not cancel, so the result is finite and
        accurate for costs of ``1e4`` and more.
        """
        a, b = self._standard_bounds()
        s = self.std * t
        return self.mean * t + 0.5 * s * s + _log_ndtr_diff(b - s, a - s) - _log_ndtr_diff(b, a)

    def sample(self, rng: np.random.Generator, size: int | tuple[int, ...]) -> np.ndarray:
        """Draw ``size`` samples with the generator ``rng`` (inverse-CDF in log space)."""
        a, b = self._standard_bounds()
        return stats.truncnorm.rvs(a, b, loc=self.mean, scale=self.std, size=size, random_state=rng)


def _log_ndtr_diff(x: float, y: float) -> float:
    """``log(Phi(x) - Phi(y))`` for ``x > y``, without cancellation.

    In the upper tail (``y > 0``) the identity ``Phi(x) - Phi(y) = Phi(-y) - Phi(-x)``
    moves the computation to where ``log_ndtr`` is accurate.
    """
    if y > 0:
        x, y = -y, -x
    hi = float(special.log_ndtr(x))
    lo = float(special.log_ndtr(y))
    if lo == -math.inf:
        return hi
    # log(e^hi - e^lo) = hi + log(1 - e^(lo - hi)); lo < hi here.
    return hi + math.log(-math.expm1(lo - hi)) if lo < hi else -math.inf


RewardDistribution = Normal | TruncatedNormal


@dataclass(frozen=True, slots=True)
class RewardModel:
    """Cost distribution per safety state of the next cell, with the paper's ordering.

    The ordering of Section III, :math:`M \\gg M_{hr} \\gg M_{lr} > 0` and
    :math:`\\Gamma \\ll 0`, is enforced on the distributions' means as

    .. math::

        M \\ge \\rho M_{hr},\\quad M_{hr} \\ge \\rho M_{lr},\\quad M_{lr} > 0,
        \\quad -\\Gamma \\ge \\rho M_{lr},

    with the dominance ratio :math:`\\rho` = ``dominance_ratio`` (``>= 1``; ``1`` keeps
    only the strict order). ``cp`` (the ego's own cell) is costed like ``sa``.

    Parameters
    ----------
    sa, un, tg : Normal
        Safe, unsafe and terminal-goal costs.
    hr, lr : TruncatedNormal
        High-risk and low-risk costs.
    dominance_ratio : float
        What ``>>`` means, see above.
    """

    sa: Normal
    un: Normal
    hr: TruncatedNormal
    lr: TruncatedNormal
    tg: Normal
    dominance_ratio: float = 10.0
    _by_state: tuple[RewardDistribution, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name, kind in (("sa", Normal), ("un", Normal), ("tg", Normal),
                           ("hr", TruncatedNormal), ("lr", TruncatedNormal)):
            value = getattr(self, name)
            if not isinstance(value, kind):
                raise ConfigError(f"rewards.{name}", value, f"a {kind.__name__} distribution")
        rho = real("rewards.dominance_ratio", self.dominance_ratio)
        if rho < 1:
            raise ConfigError("rewards.dominance_ratio", rho, "a ratio >= 1")
        m, m_hr, m_lr, g = self.un.mean, self.hr.mean, self.lr.mean, self.tg.mean
        if not m_lr > 0:
            raise ConfigError("rewards.lr.mean", m_lr, "M_lr > 0")
        if not (m_hr > m_lr and m_hr >= rho * m_lr):
            raise ConfigError("rewards.hr.mean", m_hr, f"M_hr >> M_lr: M_hr > {m_lr} and >= {rho} * M_lr")
        if not (m > m_hr and m >= rho * m_hr):
            raise ConfigError("rewards.un.mean", m, f"M >> M_hr: M > {m_hr} and >= {rho} * M_hr")
        if not (g < 0 and -g >= rho * m_lr):
            raise ConfigError("rewards.tg.mean", g, f"Gamma << 0: Gamma < 0 and -Gamma >= {rho} * M_lr")
        by_state = {SafetyState.SA: self.sa, SafetyState.UN: self.un, SafetyState.HR: self.hr,
                    SafetyState.LR: self.lr, SafetyState.TG: self.tg, SafetyState.CP: self.sa}
        object.__setattr__(self, "_by_state", tuple(by_state[z] for z in SafetyState))

    def distribution(self, state: SafetyState) -> RewardDistribution:
        """The cost distribution of a transition into a cell of safety state ``state``."""
        return self._by_state[SafetyState(state).code]

    def log_mgf_table(self, t: float) -> np.ndarray:
        """:math:`\\log \\mathbb{E} e^{tR}` per safety state, indexed by ``SafetyState.code`` (read-only, cached)."""
        return _log_mgf_table(self, float(t))

    def mean_table(self) -> np.ndarray:
        """:math:`\\mathbb{E} R` per safety state, indexed by ``SafetyState.code`` (read-only, cached)."""
        return _mean_table(self)

    def scaled(self, factor: float) -> "RewardModel":
        """The same model with every cost (means, deviations, bounds) multiplied by ``factor > 0``."""
        factor = real("factor", factor)
        if factor <= 0:
            raise ConfigError("factor", factor, "a scale factor > 0")

        def n(d: Normal) -> Normal:
            return Normal(d.mean * factor, d.std * factor)

        def tn(d: TruncatedNormal) -> TruncatedNormal:
            return TruncatedNormal(d.mean * factor, d.std * factor, d.low * factor, d.high * factor)

        return RewardModel(sa=n(self.sa), un=n(self.un), hr=tn(self.hr), lr=tn(self.lr),
                           tg=n(self.tg), dominance_ratio=self.dominance_ratio)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Mapping[str, float]], dominance_ratio: float = 10.0) -> "RewardModel":
        """Build from ``{"sa": {"mean": .., "std": ..}, "hr": {"mean", "std", "low", "high"}, ...}``."""
        expected = {"sa": Normal, "un": Normal, "tg": Normal, "hr": TruncatedNormal, "lr": TruncatedNormal}
        unknown = set(data) - set(expected)
        if unknown:
            raise ConfigError(f"rewards.{sorted(unknown)[0]}", data[sorted(unknown)[0]],
                              f"one of {sorted(expected)}")
        kwargs = {}
        for name, kind in expected.items():
            if name not in data:
                raise ConfigError(f"rewards.{name}", None, "a reward distribution (missing)")
            params = dict(data[name])
            fields = ("mean", "std") if kind is Normal else ("mean", "std", "low", "high")
            extra = set(params) - set(fields)
            if extra or set(fields) - set(params):
                raise ConfigError(f"rewards.{name}", params, f"exactly the keys {list(fields)}")
            try:
                kwargs[name] = kind(**params)
            except ConfigError as err:
                raise ConfigError(f"rewards.{name}.{err.field}", err.value, err.expected) from None
        return cls(**kwargs, dominance_ratio=dominance_ratio)


@functools.lru_cache(maxsize=256)
def _log_mgf_table(model: RewardModel, t: float) -> np.ndarray:
    table = np.array([d.log_mgf(t) for d in model._by_state])
    table.setflags(write=False)
    return table


@functools.lru_cache(maxsize=64)
def _mean_table(model: RewardModel) -> np.ndarray:
    table = np.array([d.expected for d in model._by_state])
    table.setflags(write=False)
    return table


def paper_reward_model() -> RewardModel:
    """The paper's Example 1 costs, under the documented reading of its parameter list.

    The paper lists "tau = 15, M = -10000, tau_l = 10000, tau_h = 0, sigma = 1,
    tau_l_bar = 10, tau_h_bar = 0, sigma_bar = 1". Our reading (docs/scenarios.md):
    goal reward magnitude ``1e4`` (``Gamma = -1e4``); high-risk costs truncated to
    ``[0, 1e4]`` with ``sigma = 1``; low-risk costs truncated to ``[0, 10]`` with
    ``sigma = 1``. The parent means are not given: we take ``M_lr = 5`` (the middle of
    its interval), ``M_hr = 1e3`` and ``M = 1e4`` (each ten times the next, the paper's
    ``>>``), and deviation ``0.1`` for the "very small variance" normals.
    """
    return RewardModel(
        sa=Normal(0.0, 0.1),
        un=Normal(1.0e4, 0.1),
        hr=TruncatedNormal(1.0e3, 1.0, 0.0, 1.0e4),
        lr=TruncatedNormal(5.0, 1.0, 0.0, 10.0),
        tg=Normal(-1.0e4, 0.1),
    )
