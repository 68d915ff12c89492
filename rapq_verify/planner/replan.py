"""Replanning on the same grid: the previous plan's Q, moved by the columns travelled, as a warm start.

Successive local MDPs of a run share their grid and controller, hence their transitions
(:func:`rapq_verify.mdp.grid_transitions` is cached per them) and everything the planner
derives from the transitions alone (:func:`rapq_verify.planner.models.sweep_layout`): a
replan computes only its new costs. Its value iteration may start from the previous Q
instead of 0 (:func:`shifted_q`); the stopping rule bounds the error of the last iterate
whatever the start (the operator is a :math:`\\gamma`-contraction), and the certificate is
computed from scratch on the result, so a warm start changes the number of sweeps, not
what is certified.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from ..mdp import GridSpec
from .result import QResult

__all__ = ["shifted_q"]


def shifted_q(previous: QResult | np.ndarray, grid: GridSpec, columns: int) -> np.ndarray:
    """The previous plan's Q seen from a grid moved ``columns`` columns forward.

    The grid is ego-centred: column ``c`` of the new grid is column ``c + columns`` of the
    old one. Columns the old grid did not reach take the values of its last column (the
    cost-to-go of the preview's end, the closest estimate there is); with ``columns >=
    grid.cols`` nothing of the old plan is left and the result is 0.

    Parameters
    ----------
    previous : QResult or ndarray, shape (rows * cols, A)
        The previous plan (its ``q``) on a grid of the same shape.
    grid : GridSpec
        The grid (rows, columns) both Q live on.
    columns : int
        Columns travelled since the previous plan, ``>= 0``.

    Returns
    -------
    ndarray, shape (rows * cols, A)
        A warm start for :func:`~rapq_verify.planner.value_iteration` (``q0``) or
        :func:`~rapq_verify.planner.solve` (``warm_start``).
    """
    q = np.asarray(previous.q if isinstance(previous, QResult) else previous, dtype=float)
    if not isinstance(grid, GridSpec):
        raise ConfigError("grid", type(grid).__name__, "a GridSpec")
    if q.ndim != 2 or q.shape[0] != grid.n_states:
        raise ConfigError("previous.q", q.shape, f"a Q of shape ({grid.n_states}, A) on the {grid.rows} x {grid.cols} grid")
    if isinstance(columns, bool) or not isinstance(columns, (int, np.integer)) or columns < 0:
        raise ConfigError("columns", columns, "a number of columns travelled >= 0")
    old = q.reshape(grid.rows, grid.cols, -1)
    if columns >= grid.cols:
        return np.zeros_like(q)
    new = np.empty_like(old)
    new[:, :grid.cols - columns] = old[:, columns:]
    new[:, grid.cols - columns:] = old[:, -1:]
    return new.reshape(q.shape)
