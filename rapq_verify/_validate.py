"""Validation helpers shared by the typed models: each raises a ConfigError naming the field."""

from __future__ import annotations

import math

import numpy as np

from .errors import ConfigError

_REAL = (int, float, np.integer, np.floating)


def real(field: str, value: object, *, allow_inf: bool = False) -> float:
    """``value`` as a float: a real number, finite unless ``allow_inf``; never NaN or a bool."""
    if isinstance(value, bool) or not isinstance(value, _REAL):
        raise ConfigError(field, value, "a real number")
    value = float(value)
    if math.isnan(value) or (not allow_inf and math.isinf(value)):
        raise ConfigError(field, value, "a finite number (not NaN or infinite)" if not allow_inf else "a number, not NaN")
    return value


def positive(field: str, value: object) -> float:
    """A finite number > 0."""
    value = real(field, value)
    if value <= 0:
        raise ConfigError(field, value, "a positive finite number")
    return value


def std_dev(field: str, value: object) -> float:
    """A finite standard deviation >= 0."""
    value = real(field, value)
    if value < 0:
        raise ConfigError(field, value, "a standard deviation >= 0")
    return value


def positive_int(field: str, value: object) -> int:
    """An integer >= 1 (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) <= 0:
        raise ConfigError(field, value, "a positive integer")
    return int(value)


def probability(field: str, value: object) -> float:
    """A number in [0, 1]."""
    if isinstance(value, bool) or not isinstance(value, _REAL) or not 0.0 <= float(value) <= 1.0:
        raise ConfigError(field, value, "a probability in [0, 1]")
    return float(value)
