"""Certificates against exact arithmetic at every risk factor, tiny ones included.

The oracle solves the same small MDPs in 60-digit decimal arithmetic: the kernel's
probabilities (normalised exactly), successors and discounts as stored, and the exact
certainty equivalents of Normal costs, :math:`\\mu + \\alpha\\sigma^2/2` (nested) or
:math:`g_a(s) = \\frac1\\alpha\\log\\sum_k \\bar p_k e^{\\alpha\\gamma\\mu_k + (\\alpha\\gamma\\sigma_k)^2/2}` (paper).
A certificate is sound when the true error of the planner's Q never exceeds its bound.
"""

from __future__ import annotations

from decimal import Decimal, localcontext

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from rapq_verify.planner import _kernel
from rapq_verify.planner import result as result_module
from rapq_verify.planner._kernel import Variant, build_kernel
from rapq_verify.planner.result import certify
from rapq_verify.planner.value_iteration import value_iteration

ALPHAS = (0.0, 1e-14, 1e-12, 1e-10, 1e-8, 1e-4, 0.2, 5.0)
DIGITS = 60
ORACLE = settings(derandomize=True, deadline=None, max_examples=12)


def _problem(seed: int) -> dict:
    """A random kernel: 2-4 states (one may be terminal), 1-3 actions, 1-4 successors."""
    rng = np.random.default_rng(seed)
    n_s, n_a, n_k = int(rng.integers(2, 5)), int(rng.integers(1, 4)), int(rng.integers(1, 5))
    nxt = rng.integers(0, n_s, (n_s, n_a, n_k))
    prob = rng.random((n_s, n_a, n_k)) * (rng.random((n_s, n_a, n_k)) < 0.7)
    prob[:, :, 0] += 0.05
    prob /= prob.sum(axis=2, keepdims=True)
    terminal = np.zeros(n_s, dtype=bool)
    terminal[-1] = n_s > 2 and bool(rng.random() < 0.5)
    cont = (prob > 0) & (rng.random((n_s, n_a, n_k)) < 0.8) & ~terminal[nxt]
    scale = float(rng.choice([1.0, 100.0]))
    mu = rng.uniform(-1.0, 1.0, (n_s, n_a, n_k)) * scale
    sigma = rng.uniform(0.0, 0.3, (n_s, n_a, n_k)) * scale
    steps = rng.integers(1, 3, n_a) if n_a > 1 and rng.random() < 0.5 else None
    gamma = float(rng.choice([0.3, 0.6]))
    return dict(nxt=nxt, prob=prob, terminal=terminal, cont=cont, mu=mu, sigma=sigma, steps=steps, gamma=gamma)


def _kernel_of(pb: dict, alpha: float, variant: Variant) -> _kernel.Kernel:
    mu, sigma, ag = pb["mu"], pb["sigma"], alpha * pb["gamma"]
    return build_kernel(pb["nxt"], pb["cont"], pb["prob"], logmgf_alpha=alpha * mu + alpha**2 * sigma**2 / 2,
                        logmgf_alpha_gamma=ag * mu + ag**2 * sigma**2 / 2, mean_cost=mu, terminal=pb["terminal"],
                        alpha=alpha, gamma=pb["gamma"], variant=variant, horizon=None, steps=pb["steps"])


def _exact_q(pb: dict, alpha: float, variant: Variant, form: str) -> np.ndarray:
    """Q* by value iteration in DIGITS-digit decimals, to far below double precision."""
    with localcontext() as ctx:
        ctx.prec = DIGITS
        D = Decimal
        n_s, n_a, n_k = pb["prob"].shape
        a, g = D(alpha), D(pb["gamma"])
        steps = [1] * n_a if pb["steps"] is None else [int(s) for s in pb["steps"]]
        disc = [g ** k for k in steps]
        p = [[[D(float(x)) for x in row] for row in act] for act in pb["prob"]]
        p = [[[x / sum(row) for x in row] for row in act] for act in p]
        mu = [[[D(float(x)) for x in row] for row in act] for act in pb["mu"]]
        var = [[[D(float(x)) ** 2 for x in row] for row in act] for act in pb["sigma"]]
        live = [[[p[s][i][k] > 0 for k in range(n_k)] for i in range(n_a)] for s in range(n_s)]
        if alpha == 0:
            ce = mu
        elif variant == "nested":
            ce = [[[mu[s][i][k] + a * var[s][i][k] / 2 for k in range(n_k)] for i in range(n_a)] for s in range(n_s)]
        else:
            ag = a * g
            ce = [[[(sum((p[s][i][k] * (ag * mu[s][i][k] + ag * ag * var[s][i][k] / 2).exp()
                          for k in range(n_k) if live[s][i][k]), D(0)).ln() / a)] * n_k
                   for i in range(n_a)] for s in range(n_s)]
        if alpha == 0 and variant == "paper":
            ce = [[[g * x for x in row] for row in act] for act in ce]

        def mean(values, s, i):
            ks = [k for k in range(n_k) if live[s][i][k]]
            if alpha == 0:
                return sum(p[s][i][k] * values[k] for k in ks)
            return sum(p[s][i][k] * (a * values[k]).exp() for k in ks).ln() / a

        q = [[D(0)] * n_a for _ in range(n_s)]
        for _ in range(100_000):
            v = [min(row) for row in q]
            new = [[D(0)] * n_a for _ in range(n_s)]
            for s in range(n_s):
                if pb["terminal"][s]:
                    continue
                for i in range(n_a):
                    def succ(k, j=None, s=s, i=i, v=v, q=q):
                        if not pb["cont"][s, i, k]:
                            return D(0)
                        t = int(pb["nxt"][s, i, k])
                        return v[t] if j is None else q[t][j]
                    if form == "exact":
                        new[s][i] = mean([ce[s][i][k] + disc[i] * succ(k) for k in range(n_k)], s, i)
                    else:
                        new[s][i] = min(mean([ce[s][i][k] + disc[i] * succ(k, j) for k in range(n_k)], s, i)
                                        for j in range(n_a))
            step = max(abs(new[s][i] - q[s][i]) for s in range(n_s) for i in range(n_a))
            q = new
            if step <= D(10) ** (-(DIGITS - 15)):
                break
        return np.array([[float(x) for x in row] for row in q])


@pytest.mark.parametrize("alpha", ALPHAS)
@ORACLE
@given(seed=st.integers(0, 2**31), variant=st.sampled_from(["nested", "paper"]),
       form=st.sampled_from(["exact", "relaxed"]), noise=st.sampled_from([0.0, 1e-9, 1.0]))
def test_certificate_is_never_below_the_true_error(alpha, seed, variant, form, noise) -> None:
    pb = _problem(seed)
    kernel = _kernel_of(pb, alpha, variant)
    star = _exact_q(pb, alpha, variant, form)
    q = value_iteration(kernel, form=form, rtol=1e-12).q.copy()
    # the solver's answer, and the same perturbed: the certificate holds for any Q
    q += noise * np.random.default_rng(seed).standard_normal(q.shape) * max(1.0, np.abs(q).max())
    q[pb["terminal"]] = 0.0
    cert = certify(kernel, q, form)
    err = np.abs(q - star)
    assert err.max() <= cert.bound, (err.max(), cert)
    # the per-entry relative accuracy holds entry by entry, where an entry is resolved
    live = ~pb["terminal"][:, None] & np.ones(q.shape, dtype=bool)
    resolved = live & (np.abs(q) > cert.bound)
    assert np.all(err[resolved] <= cert.entry_relative * np.abs(q[resolved]) * (1 + 1e-12))
    assert cert.n_unresolved == int((live & ~resolved).sum())
    if noise == 0.0:
        # and the solver's own answer is accurate, not only bounded: a few rounding units
        assert cert.relative <= 1e-9


def test_the_plain_log_sum_exp_would_break_the_certificate(monkeypatch) -> None:
    # without the mean-centred operator and the rounding term, the certificate at tiny
    # alpha is not a bound: value iteration settles on a fixed point of the rounded
    # operator, whose residual is near 0 while its error is of order eps / alpha
    broken = 0
    for seed in range(20):
        pb = _problem(seed)
        star = _exact_q(pb, 1e-12, "nested", "exact")
        with monkeypatch.context() as m:
            m.setattr(_kernel, "STABLE_BELOW", 0.0)
            m.setattr(result_module, "rounding_bound", lambda *_: 0.0)
            kernel = _kernel_of(pb, 1e-12, "nested")
            try:
                q = value_iteration(kernel, rtol=1e-6).q
            except Exception:             # the rounded operator may not even settle
                broken += 1
                continue
            cert = certify(kernel, q, "exact")
        broken += int(np.abs(q - star).max() > cert.bound)
    assert broken >= 10
    # while with both, every one of those problems is certified soundly and tightly
    for seed in range(20):
        pb = _problem(seed)
        kernel = _kernel_of(pb, 1e-12, "nested")
        r = value_iteration(kernel, rtol=1e-12)
        assert np.abs(r.q - _exact_q(pb, 1e-12, "nested", "exact")).max() <= r.certificate.bound <= 1e-9 * max(
            1.0, np.abs(r.q).max())
