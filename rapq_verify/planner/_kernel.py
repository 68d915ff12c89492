"""Compilation of a model (exact local MDP or preview samples) into operator arrays.

Every Bellman operator of the planner is a function of one :class:`Kernel`: for each
``(s, a)`` a list of ``K`` weighted successors. Writing :math:`V_n(k)` for the value of
successor ``k`` (0 when the successor is terminal or leaves the grid):

* risk averse (``alpha > 0``), with log weights :math:`w_k`,

  .. math:: (TQ)(s,a) = \\frac{1}{\\alpha}\\log\\sum_k e^{w_k + \\alpha\\gamma V_n(k)};

* risk neutral (``alpha = 0``), with probabilities :math:`p_k` and costs :math:`\\ell_k`,

  .. math:: (TQ)(s,a) = \\sum_k p_k\\,(\\ell_k + \\gamma V_n(k)).

The two variants (docs/theory.md, section 1: the three risk objects) differ only in the weights:

* ``"nested"`` (object 2, default): :math:`w_k = \\log p_k + \\log\\mathbb{E}e^{\\alpha R_k}`,
  :math:`\\ell_k = \\mathbb{E}R_k`: one expectation over the joint law of cost and next
  state;
* ``"paper"`` (object 3, eq. (13), (g_a)): :math:`w_k = \\log p_k + \\alpha g_a(s)` with
  :math:`g_a(s) = \\frac1\\alpha\\log\\sum_k p_k\\mathbb{E}e^{\\alpha\\gamma R_k}`, and
  :math:`\\ell_k = \\gamma\\,\\mathbb{E}R_k` (its ``alpha -> 0`` limit).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.special import logsumexp

from .._validate import real
from ..errors import ConfigError

Variant = Literal["nested", "paper"]
#: Below this risk factor the entropic operator is evaluated around the mean
#: (:func:`~rapq_verify.planner.operators.entropic_mean`): ``log-sum-exp / alpha`` would
#: carry rounding of order ``eps / alpha``.
STABLE_BELOW = 1e-3
Form = Literal["exact", "relaxed"]
VARIANTS = ("nested", "paper")
FORMS = ("exact", "relaxed")


def _present(name: str, arr: np.ndarray | None, needed: str) -> np.ndarray:
    """``arr``, which the operator at hand reads; a :class:`ConfigError` naming it if it is missing."""
    if arr is None:
        raise ConfigError(name, None, needed)
    return arr


def _lay(arr: np.ndarray) -> np.ndarray:
    """The sweep layout of a per-entry array: (S, A, K) -> (K, A, S), contiguous."""
    return np.ascontiguousarray(np.transpose(arr, (2, 1, 0)))


@dataclass(frozen=True, slots=True)
class Kernel:
    """Arrays of one Bellman operator; see the module docstring.

    ``next_state``, ``cont``, ``prob`` have shape (S, A, K); ``logw`` and ``ce``
    (``alpha > 0``) or ``cost`` (``alpha = 0``) too; ``terminal`` has shape (S,). ``ce`` is
    the certainty equivalent of entry ``k``'s cost, :math:`(w_k - \\log p_k)/\\alpha`
    computed without that cancellation. Rows of terminal states
    are never used: their Q is 0 by definition. ``discount`` (A,) is the factor on the
    successor's value per action, :math:`\\gamma^{k_a}` for a manoeuvre of ``k_a``
    columns (default ``gamma`` for every action); ``gamma``, the largest of them, is the
    operator's contraction modulus.
    """

    next_state: np.ndarray
    cont: np.ndarray
    prob: np.ndarray
    logw: np.ndarray | None
    cost: np.ndarray | None
    terminal: np.ndarray
    alpha: float
    gamma: float
    variant: Variant
    horizon: int | None
    discount: np.ndarray | None = None
    ce: np.ndarray | None = None
    fast_discount: np.ndarray = field(init=False, repr=False, compare=False)
    fast_succ: np.ndarray = field(init=False, repr=False, compare=False)
    fast_weight: np.ndarray = field(init=False, repr=False, compare=False)
    fast_cost: np.ndarray | None = field(init=False, repr=False, compare=False)
    fast_ce: np.ndarray | None = field(init=False, repr=False, compare=False)
    fast_p: np.ndarray | None = field(init=False, repr=False, compare=False)
    fast_gain: np.ndarray = field(init=False, repr=False, compare=False)
    fast_cost_sum: np.ndarray | None = field(init=False, repr=False, compare=False)
    rounding_constants: tuple[int, float, float, float] | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n_s, n_a = self.prob.shape[0], self.prob.shape[1]
        discount = np.full(n_a, self.gamma) if self.discount is None else np.asarray(self.discount, dtype=float)
        if discount.shape != (n_a,) or np.any(discount <= 0) or np.any(discount > self.gamma):
            raise ConfigError("kernel.discount", self.discount, f"{n_a} discounts in (0, gamma = {self.gamma}]")
        discount.setflags(write=False)
        object.__setattr__(self, "discount", discount)
        object.__setattr__(self, "fast_discount", discount)   # the same array, typed as present
        term = self.terminal[:, None, None]
        first = np.zeros(self.prob.shape, dtype=bool)
        first[:, :, 0] = True
        succ = np.where(self.cont & ~term, self.next_state, n_s)
        cost: np.ndarray | None
        if self.alpha > 0:
            logw = _present("kernel.logw", self.logw, "the per-entry log weights (alpha > 0)")
            weight = np.where(term, np.where(first, 0.0, -np.inf), logw)
            cost = None
        else:
            weight = np.where(term, first.astype(float), self.prob)
            cost = np.where(term, 0.0, _present("kernel.cost", self.cost, "the per-entry costs (alpha = 0)"))
        object.__setattr__(self, "fast_succ", _lay(succ))
        object.__setattr__(self, "fast_weight", _lay(weight))
        fast_cost = None if cost is None else _lay(weight * cost)
        object.__setattr__(self, "fast_cost", fast_cost)
        if self.alpha > 0 and self.ce is None:
            raise ConfigError("kernel.ce", None, "the per-entry certainty equivalents (alpha > 0)")
        if self.stable:
            # stable implies alpha > 0, so ce was checked present just above
            ce = _present("kernel.ce", self.ce, "the per-entry certainty equivalents (alpha > 0)")
            object.__setattr__(self, "fast_ce", _lay(np.where(term, 0.0, ce)))
            object.__setattr__(self, "fast_p", _lay(np.where(term, first.astype(float), self.prob)))
        else:
            object.__setattr__(self, "fast_ce", None)
            object.__setattr__(self, "fast_p", None)
        # per-sweep constants of value iteration's loop (planner.operators.Sweeper)
        object.__setattr__(self, "fast_gain", (self.alpha * discount[:, None]) if self.alpha > 0 else discount[:, None])
        object.__setattr__(self, "fast_cost_sum", None if fast_cost is None else fast_cost.sum(axis=0))
        # what the rounding bound of the certificate (planner.result.rounding_bound) reads of the kernel
        live = (self.prob > 0) & ~self.terminal[:, None, None]
        if live.any():
            n = self.prob.shape[2] + 3
            per_entry = (_present("kernel.ce", self.ce, "the per-entry certainty equivalents (alpha > 0)")
                         if self.alpha > 0 else _present("kernel.cost", self.cost, "the per-entry costs (alpha = 0)"))
            mass = self.prob.sum(axis=2)[~self.terminal]
            log_p = float(np.abs(np.log(self.prob[live])).max()) if self.alpha > 0 else 0.0
            consts = (n, float(np.abs(per_entry[live]).max()),
                      float(np.abs(mass - 1.0).max(initial=0.0)) + n * float(np.finfo(float).eps) / 2, log_p)
        else:
            consts = None
        object.__setattr__(self, "rounding_constants", consts)

    @property
    def stable(self) -> bool:
        """Whether the operator is evaluated around the mean
        (:func:`~rapq_verify.planner.operators.entropic_mean`), ``0 < alpha < STABLE_BELOW``,
        rather than as ``log-sum-exp / alpha``."""
        return 0.0 < self.alpha < STABLE_BELOW

    @property
    def shape(self) -> tuple[int, int]:
        return self.prob.shape[0], self.prob.shape[1]

    def step_bounds(self) -> tuple[float, float]:
        """Bounds ``lo <= one-step certainty equivalent <= hi`` over all live entries.

        For ``alpha > 0`` the certainty equivalent of entry ``k`` is
        :math:`(w_k - \\log p_k)/\\alpha`; since a weighted log-mean-exp lies between the
        minimum and the maximum of its terms, :math:`Q^*` lies in
        ``[min(lo, 0), max(hi, 0)] * sum_j gamma^j``.
        """
        live = (self.prob > 0) & ~self.terminal[:, None, None]
        if not live.any():
            return 0.0, 0.0
        if self.alpha > 0:
            ce = _present("kernel.ce", self.ce, "the per-entry certainty equivalents (alpha > 0)")[live]
        else:
            ce = _present("kernel.cost", self.cost, "the per-entry costs (alpha = 0)")[live]
        return float(ce.min()), float(ce.max())

    def horizon_factor(self) -> float:
        """:math:`\\sum_{j=0}^{H} \\gamma^j` (``H`` the longest run; ``1/(1-gamma)`` if unbounded)."""
        if self.horizon is None:
            return 1.0 / (1.0 - self.gamma)
        if self.gamma == 1.0:
            return float(self.horizon + 1)
        return (1.0 - self.gamma ** (self.horizon + 1)) / (1.0 - self.gamma)

    def q_bounds(self) -> tuple[float, float]:
        """A priori bounds on every entry of :math:`Q^*`."""
        lo, hi = self.step_bounds()
        factor = self.horizon_factor()
        return min(lo, 0.0) * factor, max(hi, 0.0) * factor


def entropic_mean(c: np.ndarray, p: np.ndarray, alpha: float, axis: int = 0) -> np.ndarray:
    """:math:`\\frac1\\alpha\\log\\sum_k \\bar p_k e^{\\alpha c_k}` with :math:`\\bar p = p/\\sum_k p_k`,
    accurate to a few rounding units of :math:`\\max_k |c_k|` for every ``alpha > 0``.

    The plain ``log-sum-exp / alpha`` carries an absolute rounding error of order
    ``eps / alpha``, which swamps the result for tiny ``alpha``. Here the terms are
    centred on their mean :math:`m`, :math:`x_k = \\alpha(c_k - m)`, and

    * where :math:`\\max_k |x_k| \\le 1`: :math:`m + \\operatorname{log1p}(\\sum_k \\bar p_k
      \\operatorname{expm1}(x_k))/\\alpha`, whose error is of order ``eps * max|c - m|``;
    * elsewhere (then ``1/alpha < max|c - m|``): :math:`m + (t + \\log\\sum_k \\bar p_k e^{x_k - t})/\\alpha`
      with :math:`t = \\max_k x_k`, whose ``eps / alpha`` is below ``eps * max|c - m|``.

    Entries with ``p_k = 0`` take no part; ``p`` need not be normalised.
    """
    live = p > 0
    total = p.sum(axis=axis)
    m = np.where(live, p * c, 0.0).sum(axis=axis) / total
    x = np.where(live, alpha * (c - np.expand_dims(m, axis)), 0.0)
    small = np.abs(x).max(axis=axis) <= 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        out = m + np.log1p((p * np.expm1(np.minimum(x, 1.0))).sum(axis=axis) / total) / alpha
        if not small.all():
            top = np.where(live, x, -np.inf).max(axis=axis)
            rest = (p * np.exp(x - np.expand_dims(top, axis))).sum(axis=axis) / total
            out = np.where(small, out, m + (top + np.log(rest)) / alpha)
    return out


def check_alpha(alpha: object) -> float:
    alpha = real("alpha", alpha)
    if alpha < 0:
        raise ConfigError("alpha", alpha, "a finite risk factor alpha >= 0 (alpha = 0 is risk neutral)")
    return alpha


def check_choice(name: str, value: object, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ConfigError(name, value, f"one of {list(choices)}")
    return str(value)


def build_kernel(next_state: np.ndarray, cont: np.ndarray, prob: np.ndarray, *,
                 logmgf_alpha: np.ndarray | None, logmgf_alpha_gamma: np.ndarray | None,
                 mean_cost: np.ndarray | None, terminal: np.ndarray, alpha: float, gamma: float,
                 variant: Variant, horizon: int | None, steps: np.ndarray | None = None) -> Kernel:
    """Assemble a :class:`Kernel` from per-entry cost moments.

    ``logmgf_alpha[s,a,k]`` is :math:`\\log\\mathbb{E}e^{\\alpha R_k}`, ``logmgf_alpha_gamma``
    the same at :math:`\\alpha\\gamma`, ``mean_cost`` is :math:`\\mathbb{E}R_k`; only those
    that the variant and ``alpha`` need are read. ``steps`` (A,) are the columns each
    action takes (default 1): the successor's value is discounted by :math:`\\gamma^{steps}`.
    """
    with np.errstate(divide="ignore"):
        logp = np.log(prob)
    logw: np.ndarray | None = None
    cost: np.ndarray | None = None
    ce: np.ndarray | None = None
    if alpha > 0:
        if variant == "nested":
            lm = _present("logmgf_alpha", logmgf_alpha, "log E exp(alpha R) per entry (alpha > 0, nested)")
            logw = logp + np.where(prob > 0, lm, 0.0)
            ce = np.where(prob > 0, lm, 0.0) / alpha
        else:
            lmg = _present("logmgf_alpha_gamma", logmgf_alpha_gamma,
                           "log E exp(alpha gamma R) per entry (alpha > 0, paper)")
            g_alpha = logsumexp(logp + np.where(prob > 0, lmg, 0.0), axis=2)
            logw = logp + g_alpha[:, :, None]
            # g_a(s) itself is an entropic mean: of gamma CE_{alpha gamma}(R_k), at alpha
            g = entropic_mean(np.where(prob > 0, lmg, 0.0) / alpha, prob, alpha, axis=2)
            ce = np.broadcast_to(g[:, :, None], prob.shape).copy()
    else:
        factor = 1.0 if variant == "nested" else gamma
        cost = factor * np.where(prob > 0, _present("mean_cost", mean_cost, "E R per entry (alpha = 0)"), 0.0)
    discount = None if steps is None or np.all(np.asarray(steps) == 1) else gamma ** np.asarray(steps, dtype=float)
    return Kernel(next_state=next_state, cont=cont, prob=prob, logw=logw, cost=cost, ce=ce,
                  terminal=terminal, alpha=alpha, gamma=gamma, variant=variant, horizon=horizon, discount=discount)
