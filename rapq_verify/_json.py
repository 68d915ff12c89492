"""Canonical JSON of results: the one encoding behind every deterministic file we write.

:func:`plain` turns results (dataclasses, enums, numpy scalars and arrays, paths) into
JSON-ready data with every float rounded to :data:`SIGNIFICANT_DIGITS` significant digits
(non-finite floats as the strings ``"inf"``, ``"-inf"``, ``"nan"``);
:func:`canonical_json` writes it with sorted keys and no whitespace. Equal results give
equal bytes, whichever process computed them. Kept free of heavy imports (no matplotlib)
so that workers can use it.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import os
from typing import Any, Mapping

import numpy as np

__all__ = ["SIGNIFICANT_DIGITS", "round_significant", "plain", "canonical_json"]

SIGNIFICANT_DIGITS = 8


def round_significant(x: float) -> float | str:
    """``x`` to :data:`SIGNIFICANT_DIGITS` significant digits; non-finite values as strings."""
    x = float(x)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if x == 0.0:
        return 0.0
    return float(f"{x:.{SIGNIFICANT_DIGITS}g}")


def plain(obj: Any) -> Any:
    """JSON-ready data of ``obj``: dataclasses by field, enums by value, arrays as lists, floats rounded.

    An object that is none of these is recorded by its qualified type name (never its ``repr``).
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, enum.Enum):
        return plain(obj.value)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return round_significant(float(obj))
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {_key(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, (set, frozenset)):
        return sorted((plain(v) for v in obj), key=lambda v: json.dumps(v, sort_keys=True))
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return {"type": f"{type(obj).__module__}.{type(obj).__qualname__}"}


def _key(key: Any) -> str:
    if isinstance(key, enum.Enum):
        key = key.value
    return key if isinstance(key, str) else json.dumps(plain(key), sort_keys=True)


def canonical_json(report: Mapping[str, Any]) -> str:
    """The canonical text of ``report`` (e.g. ``report.json``): floats rounded, keys sorted, compact, strict JSON."""
    return json.dumps(plain(report), sort_keys=True, separators=(",", ":"), allow_nan=False,
                      ensure_ascii=False) + "\n"
