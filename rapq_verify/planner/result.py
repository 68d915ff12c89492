"""Result and certificate types shared by every Q solver."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

import numpy as np

from ..errors import SolverError
from ._kernel import Form, Kernel, Variant
from .operators import bellman, greedy

__all__ = ["Certificate", "QResult", "certify", "certificate_of", "rounding_bound"]


@dataclass(frozen=True, slots=True)
class Certificate:
    """A posteriori accuracy certificate of a candidate Q, sound in floating point.

    Since :math:`T` is monotone with :math:`T(Q+c) \\le TQ + \\gamma c`, for any ``Q``

    .. math::

        \\|Q - Q^*\\|_\\infty \\le \\|TQ - Q\\|_\\infty \\sum_{j=0}^{H}\\gamma^j
        \\le \\frac{\\|TQ - Q\\|_\\infty}{1 - \\gamma},

    with ``H`` the longest run of the model (``1/(1-gamma)`` when runs are unbounded).
    :math:`TQ` is only known as the floating-point :math:`\\tilde TQ`, so the bound uses
    :math:`\\|TQ - Q\\| \\le \\|\\tilde TQ - Q\\| + \\delta` with :math:`\\delta`
    (:func:`rounding_bound`) an upper bound on the operator's rounding error. Without it
    the certificate is not a bound for tiny ``alpha``, where ``log-sum-exp / alpha``
    rounds by ``eps / alpha`` (docs/planner.md, "Certificates in floating point").

    Attributes
    ----------
    residual : float
        :math:`\\|\\tilde TQ - Q\\|_\\infty` over non-terminal states.
    bound : float
        Upper bound on :math:`\\|Q - Q^*\\|_\\infty`: ``(residual + rounding) * sum_j gamma^j``.
    relative : float
        ``bound / ||Q||_inf`` (``bound`` when ``Q = 0``).
    form : str
        The operator the certificate refers to (``"exact"`` or ``"relaxed"``).
    lower_bound : bool
        ``Q <= TQ`` holds everywhere, rounding included, so ``Q <= Q*`` (Proposition 3).
    rounding : float
        :math:`\\delta`, the bound on the rounding error of one operator application.
    entry_relative : float
        The largest relative error bound of a single entry, ``bound / |Q(s, a)|`` over the
        non-terminal entries with ``|Q(s, a)| > bound`` (0 when there are none): the
        sup-norm ``bound`` holds for every entry, so entries much smaller than
        ``||Q||_inf`` are known far less accurately, relatively, than ``relative`` suggests.
    n_unresolved : int
        Non-terminal entries with ``|Q(s, a)| <= bound``: zero to within the certificate,
        with no relative accuracy at all (e.g. a move that leaves the grid at no cost).
    """

    residual: float
    bound: float
    relative: float
    form: Form
    lower_bound: bool
    rounding: float = 0.0
    entry_relative: float = 0.0
    n_unresolved: int = 0


#: Unit roundoff of a double.
_U = float(np.finfo(float).eps) / 2
#: The smallest subnormal double: the absolute error an operation may add when its result underflows.
_ETA = float(np.finfo(float).smallest_subnormal)


def rounding_bound(kernel: Kernel, q: np.ndarray, tq: np.ndarray) -> float:
    """An upper bound on :math:`\\|\\tilde TQ - TQ\\|_\\infty`, the rounding of one application
    of the operator (:func:`~rapq_verify.planner.operators.bellman`) to ``q``, with ``tq``
    its computed value.

    A ``K``-term weighted sum, mean, ``expm1``/``log1p`` or log-sum-exp of terms bounded by
    :math:`C = \\max|\\ell| + \\gamma\\max|Q|` rounds by at most ``c (K + 3) (u C + eta)`` for a
    small constant ``c`` (``u`` the unit roundoff, ``eta`` the smallest subnormal: the error of an
    operation whose result underflows); 16 is taken for ``c``, with ``max |TQ|`` added for the
    final operations. The log-sum-exp form used for ``alpha >= STABLE_BELOW``
    rounds its ``log p_k + alpha gamma V`` terms absolutely, hence the extra
    :math:`(K + 3) u (1 + \\max|\\log p|)/\\alpha` and the deviation of :math:`\\sum_k p_k`
    from 1 (the operator is defined on the normalised :math:`p`).
    """
    c = kernel.rounding_constants
    if c is None:
        return 0.0
    n, c_max, mass_dev, log_p = c
    v_max = float(np.abs(q).max(initial=0.0))
    t_max = float(np.abs(tq).max(initial=0.0))
    # the last term: underflow, an absolute error of up to _ETA per operation (iterates that decay
    # towards 0 through the subnormals, from a warm start, would otherwise be certified with delta = 0)
    delta = 16 * n * _U * (c_max + kernel.gamma * v_max + t_max) + 16 * n * _ETA
    if kernel.alpha == 0:
        delta += mass_dev * (c_max + kernel.gamma * v_max)
    elif not kernel.stable:
        delta += (4 * n * _U * (1.0 + log_p) + mass_dev) / kernel.alpha
    return delta


def certify(kernel: Kernel, q: np.ndarray, form: Form) -> Certificate:
    """Certificate of ``q`` for the operator of ``kernel`` and ``form`` (one operator application)."""
    q = np.asarray(q, dtype=float)
    if q.shape != kernel.shape or not np.all(np.isfinite(q)):
        n_live = int((~kernel.terminal).sum()) * kernel.shape[1]
        return Certificate(np.inf, np.inf, np.inf, form, False, np.inf, np.inf, n_live)
    return certificate_of(kernel, q, bellman(kernel, q, form), form)


def certificate_of(kernel: Kernel, q: np.ndarray, tq: np.ndarray, form: Form) -> Certificate:
    """The certificate of a finite ``q`` of shape (S, A) given ``tq``, the operator applied to it.

    :func:`certify` computes ``tq`` itself; value iteration passes the sweep it has just
    made of its result, the same operator on the same ``q``, bit for bit
    (``tests/rapq_verify/test_planner_replan.py`` checks the two agree exactly).
    """
    live = ~kernel.terminal
    diff = (tq - q)[live]
    residual = float(np.abs(diff).max()) if diff.size else 0.0
    delta = rounding_bound(kernel, q, tq)
    bound = (residual + delta) * kernel.horizon_factor()
    scale = float(np.abs(q).max())
    relative = bound / scale if scale > 0 else bound
    entries = np.abs(q[live])
    resolved = entries[entries > bound]
    entry_relative = float(bound / resolved.min()) if resolved.size else 0.0
    lower = bool(diff.size == 0 or diff.min() >= delta)
    return Certificate(residual=residual, bound=bound, relative=relative, form=form, lower_bound=lower,
                       rounding=delta, entry_relative=entry_relative, n_unresolved=int(entries.size - resolved.size))


@dataclass(frozen=True, slots=True)
class QResult:
    """The solution of one risk-averse planning problem, whichever solver produced it.

    Attributes
    ----------
    q : ndarray, shape (S, A)
        Q-function (costs; terminal rows are 0).
    policy : ndarray of int, shape (S,)
        Certified greedy policy (:func:`~rapq_verify.planner.operators.greedy` with twice the
        certificate's bound as tolerance), index into :class:`~rapq_verify.safety.Action` order.
    values : ndarray, shape (S,)
        :math:`V(s) = \\min_a Q(s, a)`.
    certificate : Certificate
        Computed from ``q`` by :func:`certify`, independently of the solver.
    solver : str
        E.g. ``"value-iteration"``, ``"convex/CLARABEL"``, ``"lp/CLARABEL"``.
    status : str
        The solver's status (``"converged"``, ``"optimal"``).
    alpha, gamma : float
    variant : {"nested", "paper"}
    form : {"exact", "relaxed"}
    iterations : int
        Sweeps (value iteration) or interior-point iterations.
    timings_s : Mapping[str, float]
        Wall-clock seconds per phase (``"build"``, ``"solve"``, ``"certificate"``).
    seed : int or None
        Seed of the preview samples when the model was sampled.
    model : {"exact", "sampled"}
    fallback_reason : str or None
        Set when this result replaces a failed solver's (``solve(..., fallback=True)``):
        that solver's error, with its name and status.
    """

    q: np.ndarray = field(repr=False)
    policy: np.ndarray = field(repr=False)
    values: np.ndarray = field(repr=False)
    certificate: Certificate
    solver: str
    status: str
    alpha: float
    gamma: float
    variant: Variant
    form: Form
    iterations: int
    timings_s: Mapping[str, float] = field(default_factory=dict, repr=False)
    seed: int | None = None
    model: str = "exact"
    fallback_reason: str | None = None

    def __post_init__(self) -> None:
        for name in ("q", "policy", "values"):
            arr = np.array(getattr(self, name), copy=True)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "timings_s", MappingProxyType(dict(self.timings_s)))


def finish(kernel: Kernel, q: np.ndarray, *, form: Form, solver: str, status: str, iterations: int,
           timings_s: dict[str, float], seed: int | None, model: str, rtol: float | None,
           tq: np.ndarray | None = None) -> QResult:
    """Certify ``q`` and wrap it; raise :class:`SolverError` when the certificate exceeds ``rtol``.

    ``tq``: the operator applied to ``q``, when the solver has it (value iteration's last
    sweep); the certificate is then computed from it instead of a second application.
    """
    t0 = time.perf_counter()
    cert = certify(kernel, q, form) if tq is None else certificate_of(kernel, q, tq, form)
    timings_s = dict(timings_s, certificate=time.perf_counter() - t0)
    if rtol is not None and not cert.relative <= rtol:
        raise SolverError(
            f"returned a Q whose certificate bounds its error by {cert.bound:.3g} "
            f"({cert.relative:.3g} relative to ||Q||_inf), above the tolerance {rtol:.3g}; "
            "the answer is rejected", solver=solver, status="certificate")
    q = np.array(q, dtype=float)
    q[kernel.terminal] = 0.0
    return QResult(q=q, policy=greedy(q, 2 * cert.bound if np.isfinite(cert.bound) else 0.0), values=q.min(axis=1), certificate=cert, solver=solver,
                   status=status, alpha=kernel.alpha, gamma=kernel.gamma, variant=kernel.variant,
                   form=form, iterations=iterations, timings_s=timings_s, seed=seed, model=model)
