"""The Bellman operators of the planner, vectorised over all state-action pairs.

``bellman(kernel, Q, form)`` applies

* ``form="exact"`` — the optimal operator (eq. (16a)) with the minimum over the next
  action *inside* the expectation, :math:`V(s') = \\min_{a'} Q(s', a')`;
* ``form="relaxed"`` — the paper's operator of Problem 2 / eq. (17) with one next
  action for all next states, minimised outside:
  :math:`\\min_{a'} \\frac1\\alpha\\log\\sum_k e^{w_k + \\alpha\\gamma Q(s'_k, a')}`.

Both are monotone and satisfy :math:`T(Q + c) = TQ + \\gamma c`, hence are
:math:`\\gamma`-contractions in the sup norm. All sums of exponentials are log-sum-exp,
exact for any cost magnitude.
"""

from __future__ import annotations

import numpy as np

from ._kernel import Form, Kernel

__all__ = ["bellman", "greedy"]


def _lse_last(x: np.ndarray) -> np.ndarray:
    top = x.max(axis=-1)
    return top + np.log(np.exp(x - top[..., None]).sum(axis=-1))


def bellman(kernel: Kernel, q: np.ndarray, form: Form = "exact") -> np.ndarray:
    """:math:`TQ` for ``q`` of shape (S, A); rows of terminal states are 0."""
    a, g = kernel.alpha, kernel.gamma
    if form == "exact":
        v = q.min(axis=1)
        vn = np.where(kernel.cont, v[kernel.next_state], 0.0)               # (S, A, K)
        if a > 0:
            out = _lse_last(kernel.logw + (a * g) * vn) / a
        else:
            out = (kernel.prob * (kernel.cost + g * vn)).sum(axis=2)
    else:
        qn = np.where(kernel.cont[..., None], q[kernel.next_state], 0.0)    # (S, A, K, A')
        if a > 0:
            x = kernel.logw[..., None] + (a * g) * qn
            out = (_lse_last(np.moveaxis(x, 2, 3)) / a).min(axis=2)
        else:
            out = (kernel.prob[..., None] * (kernel.cost[..., None] + g * qn)).sum(axis=2).min(axis=2)
    out[kernel.terminal] = 0.0
    return out


def greedy(q: np.ndarray) -> np.ndarray:
    """Greedy policy :math:`\\pi(s) = \\arg\\min_a Q(s, a)` (eq. (26)); ties go to the lowest action index."""
    return np.argmin(q, axis=1)
