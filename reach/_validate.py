"""Input checks shared by the reach modules; each failure raises :class:`ReachConfigError`."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from reach.errors import ReachConfigError

__all__ = [
    "PROB_ATOL",
    "check_finite",
    "check_positive",
    "check_nonnegative",
    "check_count",
    "check_interval",
    "check_probability",
    "check_probability_vector",
    "check_multiple",
    "cell_count",
]

PROB_ATOL = 1e-9
"""Tolerance on the sum of a probability vector."""


def check_finite(field: str, value: float) -> float:
    """Return ``float(value)``; raise if it is not a finite real number."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ReachConfigError(field, value, "a finite real number") from None
    if not math.isfinite(number):
        raise ReachConfigError(field, value, "a finite real number")
    return number


def check_positive(field: str, value: float) -> float:
    """Return ``value``; raise unless it is finite and > 0."""
    number = check_finite(field, value)
    if number <= 0.0:
        raise ReachConfigError(field, value, "> 0")
    return number


def check_nonnegative(field: str, value: float) -> float:
    """Return ``value``; raise unless it is finite and >= 0."""
    number = check_finite(field, value)
    if number < 0.0:
        raise ReachConfigError(field, value, ">= 0")
    return number


def check_count(field: str, value: int, minimum: int = 1) -> int:
    """Return ``value``; raise unless it is an integer >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ReachConfigError(field, value, f"an integer >= {minimum}")
    return int(value)


def check_interval(field: str, lo: float, hi: float) -> tuple[float, float]:
    """Return ``(lo, hi)``; raise unless both are finite and ``lo < hi``."""
    lo_f = check_finite(f"{field}[0]", lo)
    hi_f = check_finite(f"{field}[1]", hi)
    if not lo_f < hi_f:
        raise ReachConfigError(field, (lo, hi), "an interval (lo, hi) with lo < hi")
    return lo_f, hi_f


def check_probability(field: str, value: float) -> float:
    """Return ``value``; raise unless it lies in [0, 1]."""
    number = check_finite(field, value)
    if not 0.0 <= number <= 1.0:
        raise ReachConfigError(field, value, "a probability in [0, 1]")
    return number


def check_probability_vector(field: str, values: ArrayLike, size: int | None = None) -> NDArray[np.float64]:
    """Return ``values`` as a read-only float array; raise unless entries lie in [0, 1] and sum to 1.

    Parameters
    ----------
    field : str
        Name reported in the error.
    values : array_like
        One-dimensional probability vector.
    size : int, optional
        Required length.
    """
    try:
        array = np.array(values, dtype=float)
    except (TypeError, ValueError):
        raise ReachConfigError(field, values, "a one-dimensional array of probabilities") from None
    if array.ndim != 1 or array.size == 0:
        raise ReachConfigError(field, values, "a non-empty one-dimensional array of probabilities")
    if size is not None and array.size != size:
        raise ReachConfigError(field, values, f"{size} probabilities, found {array.size}")
    if not np.all(np.isfinite(array)) or np.any(array < 0.0) or np.any(array > 1.0):
        raise ReachConfigError(field, values, "entries in [0, 1]")
    total = float(array.sum())
    if abs(total - 1.0) > PROB_ATOL:
        raise ReachConfigError(field, values, f"entries summing to 1 (sum = {total:.12g})")
    array.setflags(write=False)
    return array


def check_multiple(field: str, length: float, cell: float) -> int:
    """Return ``length / cell`` as an integer; raise if it is not (within 1e-9 relative) one.

    Used to reject inconsistent cell sizes: a range that the cell size does not divide.
    """
    ratio = length / cell
    count = round(ratio)
    if count < 1 or abs(ratio - count) > 1e-9 * max(1.0, ratio):
        raise ReachConfigError(
            field, cell, f"a cell size that divides the range {length:g} into whole cells (ratio {ratio:.6g})"
        )
    return int(count)


def cell_count(extent: tuple[float, float], cell: float) -> int:
    """Number of cells of size ``cell`` in ``extent = (lo, hi)`` (validated by :func:`check_multiple`)."""
    return round((extent[1] - extent[0]) / cell)
