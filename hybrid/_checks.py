"""Input checks shared by the hybrid modules; each failure raises :class:`HybridConfigError`."""

from __future__ import annotations

import math

import numpy as np

from hybrid.errors import HybridConfigError

__all__ = ["positive", "non_negative", "finite", "steps_of", "array_of"]


def finite(field: str, value: float) -> float:
    """Return ``value`` as a float, or raise if it is not a finite real number (a bool or a text is not)."""
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise HybridConfigError(field, value, "a finite real number")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise HybridConfigError(field, value, "a finite real number") from None
    if not math.isfinite(number):
        raise HybridConfigError(field, value, "a finite real number")
    return number


def positive(field: str, value: float) -> float:
    """Return ``value`` as a float, or raise if it is not finite and > 0."""
    number = finite(field, value)
    if number <= 0.0:
        raise HybridConfigError(field, value, "a finite number > 0")
    return number


def non_negative(field: str, value: float) -> float:
    """Return ``value`` as a float, or raise if it is not finite and >= 0."""
    number = finite(field, value)
    if number < 0.0:
        raise HybridConfigError(field, value, "a finite number >= 0")
    return number


def steps_of(field: str, duration_s: float, dt_s: float, *, rel_tol: float = 1e-9) -> int:
    """Return ``duration_s / dt_s`` as an int >= 1, or raise if it is not a whole multiple."""
    ratio = positive(field, duration_s) / dt_s
    if not math.isfinite(ratio):
        raise HybridConfigError(field, duration_s, f"a whole multiple (>= 1) of {dt_s!r} s")
    steps = round(ratio)
    if steps < 1 or abs(ratio - steps) > rel_tol * max(1.0, ratio):
        raise HybridConfigError(field, duration_s, f"a whole multiple (>= 1) of {dt_s!r} s")
    return int(steps)


def array_of(field: str, value: object, shape: tuple[int | None, ...]) -> np.ndarray:
    """Return ``value`` as a finite float array of ``shape`` (``None``: any length), or raise."""
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise HybridConfigError(field, value, f"a real array of shape {_shape_text(shape)}") from None
    if array.ndim != len(shape) or any(w is not None and w != n for w, n in zip(shape, array.shape, strict=True)):
        raise HybridConfigError(field, f"array of shape {array.shape}", f"shape {_shape_text(shape)}")
    if not np.all(np.isfinite(array)):
        raise HybridConfigError(field, value, "finite entries only")
    array.setflags(write=False)
    return array


def _shape_text(shape: tuple[int | None, ...]) -> str:
    return "(" + ", ".join("n" if w is None else str(w) for w in shape) + ("," if len(shape) == 1 else "") + ")"
