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

__all__ = ["Certificate", "QResult", "certify"]


@dataclass(frozen=True, slots=True)
class Certificate:
    """A posteriori accuracy certificate of a candidate Q.

    Since :math:`T` is monotone with :math:`T(Q+c) = TQ + \\gamma c`, for any ``Q``

    .. math::

        \\|Q - Q^*\\|_\\infty \\le \\|TQ - Q\\|_\\infty \\sum_{j=0}^{H}\\gamma^j
        \\le \\frac{\\|TQ - Q\\|_\\infty}{1 - \\gamma},

    with ``H`` the longest run of the model (``1/(1-gamma)`` when runs are unbounded).

    Attributes
    ----------
    residual : float
        :math:`\\|TQ - Q\\|_\\infty` over non-terminal states.
    bound : float
        Upper bound on :math:`\\|Q - Q^*\\|_\\infty`.
    relative : float
        ``bound / ||Q||_inf`` (``bound`` when ``Q = 0``).
    form : str
        The operator the certificate refers to (``"exact"`` or ``"relaxed"``).
    lower_bound : bool
        ``Q <= TQ`` holds everywhere, so ``Q <= Q*`` (Proposition 3).
    """

    residual: float
    bound: float
    relative: float
    form: Form
    lower_bound: bool


def certify(kernel: Kernel, q: np.ndarray, form: Form) -> Certificate:
    """Certificate of ``q`` for the operator of ``kernel`` and ``form`` (one operator application)."""
    q = np.asarray(q, dtype=float)
    if q.shape != kernel.shape or not np.all(np.isfinite(q)):
        return Certificate(np.inf, np.inf, np.inf, form, False)
    tq = bellman(kernel, q, form)
    diff = (tq - q)[~kernel.terminal]
    residual = float(np.abs(diff).max()) if diff.size else 0.0
    bound = residual * kernel.horizon_factor()
    scale = float(np.abs(q).max())
    relative = bound / scale if scale > 0 else bound
    lower = bool(diff.size == 0 or diff.min() >= -1e-12 * max(scale, 1.0))
    return Certificate(residual=residual, bound=bound, relative=relative, form=form, lower_bound=lower)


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
           timings_s: dict[str, float], seed: int | None, model: str, rtol: float | None) -> QResult:
    """Certify ``q`` and wrap it; raise :class:`SolverError` when the certificate exceeds ``rtol``."""
    t0 = time.perf_counter()
    cert = certify(kernel, q, form)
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
