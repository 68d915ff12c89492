"""Finite Markov chains on scipy.sparse: column-stochastic matrices, propagation, pruning.

Probability vectors are columns: the chain maps ``p(t_k)`` to ``p(t_{k+1}) = Phi p(t_k)``
with ``Phi`` column-stochastic (``sum_j Phi_ji = 1`` for every source state ``i``).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike, NDArray

from reach._validate import PROB_ATOL, check_nonnegative, check_count, check_probability_vector
from reach.errors import ReachConfigError

__all__ = [
    "STOCHASTIC_ATOL",
    "as_column_stochastic",
    "MarkovChain",
    "Propagation",
]

STOCHASTIC_ATOL = 1e-9
"""Tolerance on the column sums of a transition matrix."""


def as_column_stochastic(field: str, matrix: ArrayLike | sp.spmatrix | sp.sparray) -> sp.csc_array:
    """Return ``matrix`` as a CSC array after checking it is square and column-stochastic.

    Parameters
    ----------
    field : str
        Name reported in the error.
    matrix : array_like or sparse
        Square matrix with entries in [0, 1] whose columns sum to 1 (within
        :data:`STOCHASTIC_ATOL`).

    Raises
    ------
    ReachConfigError
        If the matrix is not square, has entries outside [0, 1] or a column sum other than 1.
    """
    csc = sp.csc_array(matrix, dtype=float)
    if csc.ndim != 2 or csc.shape[0] != csc.shape[1]:
        raise ReachConfigError(field, csc.shape, "a square matrix")
    data = csc.data
    if data.size and (not np.all(np.isfinite(data)) or data.min() < 0.0 or data.max() > 1.0 + STOCHASTIC_ATOL):
        raise ReachConfigError(field, "entries", "entries in [0, 1]")
    sums = np.asarray(csc.sum(axis=0)).ravel()
    worst = int(np.argmax(np.abs(sums - 1.0))) if sums.size else 0
    if sums.size and abs(sums[worst] - 1.0) > STOCHASTIC_ATOL:
        raise ReachConfigError(field, f"column {worst} sums to {sums[worst]:.12g}", "column sums equal to 1")
    return csc


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class Propagation:
    """Result of :meth:`MarkovChain.propagate`.

    Attributes
    ----------
    p_time : ndarray, shape (n_steps + 1, n_states)
        ``p(t_k)`` for ``k = 0 .. n_steps`` (after pruning).
    p_interval : ndarray, shape (n_steps, n_states) or None
        ``p([t_k, t_{k+1}]) = Phi([0, T]) p(t_k)``, when the chain has an interval matrix.
    pruned_mass : ndarray, shape (n_steps,)
        Probability removed by pruning at each step; ``p_time[k].sum() +
        pruned_mass[:k].sum() == 1`` for every ``k``.
    prune_below : float
        Threshold that was used: entries ``< prune_below`` were set to zero.
    """

    p_time: NDArray[np.float64]
    p_interval: NDArray[np.float64] | None
    pruned_mass: NDArray[np.float64]
    prune_below: float

    @property
    def total_pruned_mass(self) -> float:
        """Probability removed over the whole horizon."""
        return float(self.pruned_mass.sum())


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class MarkovChain:
    """A time-homogeneous Markov chain with optional time-interval matrix.

    .. math::

        p(t_{k+1}) = \\Phi(T)\\, p(t_k), \\qquad p([t_k, t_{k+1}]) = \\Phi([0, T])\\, p(t_k)

    Parameters
    ----------
    transition : sparse or array_like, shape (n, n)
        Column-stochastic one-step matrix ``Phi(T)``.
    interval : sparse or array_like, shape (n, n), optional
        Column-stochastic time-interval matrix ``Phi([0, T])``: column ``i`` is the
        distribution of the state at a uniformly chosen instant of ``[0, T]`` when it
        starts in ``i``.
    """

    transition: sp.csc_array
    interval: sp.csc_array | None = None
    _stacked: sp.csr_array = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        transition = as_column_stochastic("transition", self.transition)
        object.__setattr__(self, "transition", transition)
        blocks = [transition]
        if self.interval is not None:
            interval = as_column_stochastic("interval", self.interval)
            if interval.shape != transition.shape:
                raise ReachConfigError("interval", interval.shape, f"shape {transition.shape} like transition")
            object.__setattr__(self, "interval", interval)
            blocks.append(interval)
        # one CSR mat-vec per step yields [Phi(T) p; Phi([0, T]) p]
        object.__setattr__(self, "_stacked", sp.csr_array(sp.vstack(blocks, format="csr")))

    @property
    def n_states(self) -> int:
        """Number of states."""
        return int(self.transition.shape[0])

    def propagate(self, p0: ArrayLike, n_steps: int, prune_below: float = 0.0) -> Propagation:
        """Propagate ``p0`` over ``n_steps`` steps by sparse matrix-vector products.

        Parameters
        ----------
        p0 : array_like, shape (n_states,)
            Initial probability vector (entries in [0, 1], sum 1).
        n_steps : int
            Number of steps (>= 1).
        prune_below : float
            After every step, entries below this value are set to zero and their sum is
            recorded in :attr:`Propagation.pruned_mass` (0 disables pruning).

        Returns
        -------
        Propagation
        """
        p = np.array(check_probability_vector("p0", p0, self.n_states), dtype=float)
        n_steps = check_count("n_steps", n_steps)
        prune_below = check_nonnegative("prune_below", prune_below)
        p_time = np.empty((n_steps + 1, self.n_states))
        p_interval = None if self.interval is None else np.empty((n_steps, self.n_states))
        pruned = np.zeros(n_steps)
        p_time[0] = p
        n = self.n_states
        for k in range(n_steps):
            both = self._stacked @ p
            if p_interval is not None:
                p_interval[k] = both[n:]
            p = both[:n]
            if prune_below > 0.0:
                small = p < prune_below
                pruned[k] = float(p[small].sum())
                p[small] = 0.0
            p_time[k + 1] = p
        for array in (p_time, p_interval, pruned):
            if array is not None:
                array.setflags(write=False)
        return Propagation(p_time=p_time, p_interval=p_interval, pruned_mass=pruned, prune_below=prune_below)

    def stationary_distribution(self) -> NDArray[np.float64]:
        """Return a stationary distribution ``pi = Phi pi``, ``sum(pi) = 1``.

        Solved as the linear system ``(Phi - I) pi = 0`` with the last equation replaced
        by the normalisation; unique for an irreducible chain.

        Raises
        ------
        ReachConfigError
            If the system is singular (no unique stationary distribution).
        """
        n = self.n_states
        a = (self.transition - sp.eye_array(n, format="csc")).tolil()
        a[n - 1, :] = np.ones(n)
        b = np.zeros(n)
        b[-1] = 1.0
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", spla.MatrixRankWarning)
            pi = spla.spsolve(sp.csc_array(a), b)
        pi = np.atleast_1d(pi)
        if not np.all(np.isfinite(pi)) or np.any(pi < -PROB_ATOL):
            raise ReachConfigError("transition", "singular system", "an irreducible chain")
        return np.clip(pi, 0.0, 1.0)

    def absorption_probabilities(self, absorbing: ArrayLike) -> NDArray[np.float64]:
        """Probabilities of ending in each absorbing state, from every transient state.

        With ``Q`` the transient-to-transient block and ``R`` the transient-to-absorbing
        block (column convention), the absorption matrix is

        .. math:: B = R (I - Q)^{-1}, \\qquad B_{ai} = P(\\text{absorbed in } a \\mid X_0 = i).

        Parameters
        ----------
        absorbing : array_like of int
            Indices of absorbing states (``Phi_aa = 1``).

        Returns
        -------
        ndarray, shape (len(absorbing), n_states)
            Column ``i`` holds the absorption distribution from state ``i`` (a unit vector
            for absorbing states).
        """
        idx = np.asarray(absorbing, dtype=int).ravel()
        n = self.n_states
        if idx.size == 0 or idx.min() < 0 or idx.max() >= n or np.unique(idx).size != idx.size:
            raise ReachConfigError("absorbing", absorbing, f"distinct state indices in [0, {n})")
        diag = self.transition.diagonal()[idx]
        if np.any(np.abs(diag - 1.0) > STOCHASTIC_ATOL):
            raise ReachConfigError("absorbing", absorbing, "states with Phi_aa = 1")
        transient = np.setdiff1d(np.arange(n), idx)
        result = np.zeros((idx.size, n))
        result[np.arange(idx.size), idx] = 1.0
        if transient.size:
            phi = self.transition.tocsr()
            q = phi[transient][:, transient]
            r = phi[idx][:, transient]
            lhs = sp.csc_array(sp.eye_array(transient.size) - q).T
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", spla.MatrixRankWarning)
                sol = spla.spsolve(lhs.tocsc(), r.toarray().T)
            sol = np.asarray(sol).reshape(transient.size, idx.size)
            if not np.all(np.isfinite(sol)):
                raise ReachConfigError("absorbing", absorbing, "absorbing states reachable from every state")
            result[:, transient] = sol.T
        return result
