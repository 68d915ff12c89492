"""Log-space value iteration for the risk-averse (and risk-neutral) Bellman operators."""

from __future__ import annotations

import time

import numpy as np

from ..errors import ConfigError, SolverError
from ._kernel import Form, Kernel
from .operators import Sweeper
from .result import QResult, finish

__all__ = ["value_iteration"]

#: Widening of the running bound on ||Q||_inf per sweep: covers the rounding of ``bound + step``.
_WIDEN = 1.0 + 4 * float(np.finfo(float).eps)


def value_iteration(kernel: Kernel, *, form: Form = "exact", rtol: float = 1e-10,
                    max_iterations: int = 100_000, seed: int | None = None, model: str = "exact",
                    q0: np.ndarray | None = None) -> QResult:
    """Iterate :math:`Q \\leftarrow TQ` until the certificate is below ``rtol``.

    Stops when :math:`\\gamma\\|Q_{k+1} - Q_k\\|_\\infty \\sum_j\\gamma^j \\le`
    ``rtol * ||Q_{k+1}||_inf`` (an upper bound on the error of :math:`Q_{k+1}`, from any
    start), then certifies the result with one more operator application: one more sweep of
    the result, whose residual the certificate reads (:func:`~.result.certificate_of`, the
    same as :func:`~.result.certify`). Converges at rate :math:`\\gamma` (``gamma = 0.3``:
    about 25 sweeps to ``1e-12``); with ``gamma = 1`` on a model whose runs end within ``H``
    steps, in ``H + 1`` sweeps. The sweeps run into buffers allocated once
    (:class:`~.operators.Sweeper`).

    Parameters
    ----------
    kernel : Kernel
        The operator's arrays (:func:`~.models.kernel_of`).
    form : {"exact", "relaxed"}
    rtol : float
        Target error bound relative to ``||Q||_inf``, in (0, 1).
    max_iterations : int
        Most sweeps.
    seed : int or None
        Seed of the preview samples, recorded in the result.
    model : {"exact", "sampled"}
        Recorded in the result.
    q0 : ndarray, shape (S, A), optional
        Where to start (default 0), e.g. the previous plan's Q moved by the columns travelled
        (:func:`~.replan.shifted_q`). It changes the number of sweeps, not what is certified.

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
    # an upper bound on ||Q_k||_inf, so that the exact norm is only computed when the stopping
    # test could pass with it: ||Q_k+1|| <= ||Q_k|| + step (widened by a few rounding units)
    bound = max(float(qt.max()), -float(qt.min()))
    for it in range(1, max_iterations + 1):  # noqa: B007 - `it` is read after the loop (the result's iterations)
        sweep(qt, nqt)
        np.subtract(nqt, qt, out=diff)
        step = max(float(diff.max()), -float(diff.min()))
        qt, nqt = nqt, qt
        bound = (bound + step) * _WIDEN
        if not step * factor > rtol * bound:          # the test may pass (or step is NaN): the exact norm decides
            bound = scale = max(float(qt.max()), -float(qt.min()))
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
