"""The Bellman operators of the planner, vectorised over all state-action pairs.

``bellman(kernel, Q, form)`` applies

* ``form="exact"`` — the optimal operator (eq. (16a)) with the minimum over the next
  action *inside* the expectation, :math:`V(s') = \\min_{a'} Q(s', a')`;
* ``form="relaxed"`` — the paper's operator of Problem 2 / eq. (17) with one next
  action for all next states, minimised outside:
  :math:`\\min_{a'} \\frac1\\alpha\\log\\sum_k e^{w_k + \\alpha\\gamma Q(s'_k, a')}`.

Both are monotone and satisfy :math:`TQ + \\gamma_{min} c \\le T(Q + c) \\le TQ + \\gamma c`
for ``c >= 0`` (an action of ``k`` columns discounts by :math:`\\gamma^k \\le \\gamma`), hence
are :math:`\\gamma`-contractions in the sup norm. All sums of exponentials are log-sum-exp,
exact for any cost magnitude; for ``alpha`` below
:data:`~rapq_verify.planner._kernel.STABLE_BELOW` they are evaluated around the mean
(:func:`entropic_mean`), so the rounding stays a few units of ``||Q||`` instead of growing
as ``eps / alpha``.
"""

from __future__ import annotations

import numpy as np

from ._kernel import Form, Kernel, entropic_mean

__all__ = ["bellman", "entropic_mean", "greedy", "Sweeper"]


def _lse0(x: np.ndarray) -> np.ndarray:
    """Log-sum-exp over axis 0 (the successor axis of the fast layout)."""
    top = x.max(axis=0)
    x = x - top
    np.exp(x, out=x)
    return top + np.log(x.sum(axis=0))


def bellman_t(kernel: Kernel, qt: np.ndarray, form: Form = "exact") -> np.ndarray:
    """:math:`TQ` on the transposed layout: ``qt`` and the result have shape (A, S)."""
    a = kernel.alpha
    g = kernel.fast_discount[:, None]                              # (A, 1): gamma^(columns of the action)
    succ, weight = kernel.fast_succ, kernel.fast_weight
    if form == "exact":
        v = np.append(qt.min(axis=0), 0.0)                    # (S + 1,), sentinel value 0
        vn = v[succ]                                          # (K, A, S)
        if kernel.stable:
            assert kernel.fast_ce is not None and kernel.fast_p is not None   # a stable kernel has them
            return entropic_mean(kernel.fast_ce + g * vn, kernel.fast_p, a, axis=0)
        if a > 0:
            vn *= a * g
            vn += weight
            return _lse0(vn) / a
        assert kernel.fast_cost is not None   # alpha = 0: the kernel has costs
        return kernel.fast_cost.sum(axis=0) + g * (weight * vn).sum(axis=0)
    q_ext = np.concatenate([qt, np.zeros((qt.shape[0], 1))], axis=1)   # (A', S + 1)
    qn = q_ext[:, succ]                                       # (A', K, A, S)
    if kernel.stable:
        assert kernel.fast_ce is not None and kernel.fast_p is not None   # a stable kernel has them
        return entropic_mean(kernel.fast_ce[None] + g * qn, kernel.fast_p[None], a, axis=1).min(axis=0)
    if a > 0:
        qn *= a * g
        qn += weight
        top = qn.max(axis=1)
        qn -= top[:, None]
        np.exp(qn, out=qn)
        return ((top + np.log(qn.sum(axis=1))) / a).min(axis=0)
    assert kernel.fast_cost is not None   # alpha = 0: the kernel has costs
    return (kernel.fast_cost.sum(axis=0) + g * (weight * qn).sum(axis=1)).min(axis=0)


#: States per block of :class:`Sweeper`: a block's (K, A, states) temporaries (about 0.3 MB) stay in cache.
SWEEP_BLOCK = 4096


class Sweeper:
    """Value iteration's sweep :math:`Q \\leftarrow TQ` of one kernel and form, its buffers allocated once.

    For the exact form at ``alpha = 0`` and ``alpha >= STABLE_BELOW`` (the planner's cases)
    the sweep runs the operations of :func:`bellman_t` in the same order into preallocated
    arrays: the same result bit for bit, without a temporary per operation. A kernel has at
    most ``K`` successors per action, gathered with precomputed indices
    (``Kernel.fast_succ``); the states are swept in blocks of :data:`SWEEP_BLOCK`, so that
    every pass over a block's temporaries hits the cache and the time per sweep grows
    linearly with the states. Other cases call :func:`bellman_t`.

    Parameters
    ----------
    kernel : Kernel
    form : {"exact", "relaxed"}
    """

    __slots__ = ("_blocks", "_fast", "_top", "_v", "_vn", "form", "kernel")

    def __init__(self, kernel: Kernel, form: Form = "exact") -> None:
        self.kernel, self.form = kernel, form
        n_s, n_a = kernel.shape
        self._fast = form == "exact" and not kernel.stable
        if self._fast:
            width = min(n_s, SWEEP_BLOCK)
            self._v = np.zeros(n_s + 1)                                    # sentinel value 0 at index n_s
            self._vn = np.empty((kernel.fast_succ.shape[0], n_a, width))  # (K, A, block)
            self._top = np.empty((n_a, width))
            self._blocks = [(lo, min(lo + width, n_s)) for lo in range(0, n_s, width)]

    def __call__(self, qt: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Write :math:`TQ` of ``qt`` (shape (A, S)) into ``out`` (shape (A, S), not ``qt``) and return it."""
        k = self.kernel
        if not self._fast:
            out[...] = bellman_t(k, qt, self.form)
            return out
        v = self._v
        np.minimum.reduce(qt, axis=0, out=v[:-1])
        for lo, hi in self._blocks:
            n = hi - lo
            vn, dst = self._vn[:, :, :n], out[:, lo:hi]
            np.take(v, k.fast_succ[:, :, lo:hi], out=vn, mode="clip")
            if k.alpha > 0:
                vn *= k.fast_gain
                vn += k.fast_weight[:, :, lo:hi]
                top = self._top[:, :n]
                np.maximum.reduce(vn, axis=0, out=top)
                vn -= top
                np.exp(vn, out=vn)
                np.add.reduce(vn, axis=0, out=dst)
                np.log(dst, out=dst)
                dst += top
                dst /= k.alpha
            else:
                assert k.fast_cost_sum is not None   # alpha = 0: the kernel has costs
                vn *= k.fast_weight[:, :, lo:hi]
                np.add.reduce(vn, axis=0, out=dst)
                dst *= k.fast_gain
                dst += k.fast_cost_sum[:, lo:hi]
        return out


def bellman(kernel: Kernel, q: np.ndarray, form: Form = "exact") -> np.ndarray:
    """:math:`TQ` for ``q`` of shape (S, A); rows of terminal states are 0."""
    return np.ascontiguousarray(bellman_t(kernel, np.ascontiguousarray(q.T), form).T)


def greedy(q: np.ndarray, tol: float = 0.0) -> np.ndarray:
    """Greedy policy :math:`\\pi(s) = \\arg\\min_a Q(s, a)` (eq. (26)), certified.

    Actions whose Q lies within ``tol`` (plus a few rounding units) of the minimum cannot
    be told apart: when ``Q`` is only known to within a certificate bound ``b``,
    ``tol = 2 b``. Among those the lowest action index wins (``straight`` first: the
    manoeuvre the low-level controller executes best), so a turn is only chosen when it
    is provably better.
    """
    best = q.min(axis=1, keepdims=True)
    slack = tol + 64 * np.finfo(float).eps * max(1.0, float(np.abs(q).max(initial=0.0)))
    return np.argmax(q <= best + slack, axis=1)
