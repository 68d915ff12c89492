"""Shared by the benchmark scripts: their import-path fix and their timer.

Importing this module takes the ``bench/`` folder off ``sys.path``, so that no script
here can shadow a package of the same name (the scripts are named ``*_bench.py`` where
they would: ``bench/reach_bench.py``, ``bench/hybrid_bench.py``). Import it before any
project package.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path
from typing import Callable

_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]

__all__ = ["median_s"]


def median_s(fn: Callable[[], object], repeats: int, *, warm_up: bool = True) -> float:
    """Median wall-clock seconds of ``repeats`` calls of ``fn`` (after one untimed call by default)."""
    if warm_up:
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)
