"""Log-space value iteration for the risk-averse (and risk-neutral) Bellman operators."""

from __future__ import annotations

import time

import numpy as np

from ..errors import ConfigError, SolverError
from ._kernel import Form, Kernel
from .operators import Sweeper
from .result import QResult, finish

__all__ = ["value_iteration"]


def value_iteration(kernel: Kernel, *, form: Form = "exact", rtol: float = 1e-10,
                    max_iterations: int = 100_000, seed: int | None = None, model: str = "exact",
                    q0: np.ndarray | None = None) -> QResult:
    """Iterate :math:`Q \\leftarrow TQ` until the certificate is below ``rtol``.

    Stops when :math:`\\gamma\\|Q_{k+1} - Q_k\\|_\\infty \\sum_j\\gamma^j \\le`
    ``rtol * ||Q_{k+1}||_inf`` (an upper bound on the error of :math:`Q_{k+1}`), then
    certifies the result with one more, separate, operator application. Converges at
    rate :math:`\\gamma` (``gamma = 0.3``: about 25 sweeps to ``1e-12``); with
    ``gamma = 1`` on a model whose runs end within ``H`` steps, in ``H + 1`` sweeps.

    Raises
    ------
    SolverError
        When ``max_iterations`` sweeps do not reach ``rtol``.
    """
    if not (isinstance(rtol, float) and 0 < rtol < 1):
        raise ConfigError("rtol", rtol, "a relative tolerance in (0, 1)")
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, int) or max_iterations < 1:
        raise ConfigError("max_iterations", max_iterations, "a positive integer")
    t0 = time.perf_counter()
    n_s, n_a = kernel.shape
    if q0 is None:
        qt = np.zeros((n_a, n_s))
    else:
        q0 = np.asarray(q0, dtype=float)
        if q0.shape != (n_s, n_a):
            raise ConfigError("q0", q0.shape, f"a warm start of shape {(n_s, n_a)}")
        qt = np.array(q0.T)
    nqt, diff = np.empty_like(qt), np.empty_like(qt)
    sweep = Sweeper(kernel, form)
    factor = kernel.gamma * kernel.horizon_factor()
    for it in range(1, max_iterations + 1):
        sweep(qt, nqt)
        np.subtract(nqt, qt, out=diff)
        step = max(float(diff.max()), -float(diff.min()))
        qt, nqt = nqt, qt
        scale = max(float(qt.max()), -float(qt.min()))
        if step * factor <= rtol * scale or step == 0.0:
            break
    else:
        raise SolverError(f"did not reach rtol = {rtol:g} in {max_iterations} sweeps "
                          f"(last step {step:.3g}, gamma = {kernel.gamma})",
                          solver="value-iteration", status="max_iterations")
    timings = {"build": 0.0, "solve": time.perf_counter() - t0}
    # the certificate's operator application is one more sweep of the result (fused: no second pass)
    tq = sweep(qt, nqt).T if np.all(np.isfinite(qt)) else None
    return finish(kernel, qt.T, form=form, solver="value-iteration", status="converged", iterations=it,
                  timings_s=timings, seed=seed, model=model, rtol=None, tq=tq)
