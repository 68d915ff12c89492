"""Imported only by the pool's forkserver (its preload list): what a worker's first run would fill, filled once.

The forkserver forks every worker from itself, so what it has imported and cached each
worker inherits. A run's first LQR gain imports python-control, which pulls in matplotlib:
about 2 s on an idle machine, far more under load, paid by every worker before its first
record when left to the run (``bench/campaign.py``). Here it is paid once per pool, before the
first worker starts. Nothing here knows a scenario kind (the campaign dispatches through the
registry only): the gains each run needs are cached by the worker's first run, in milliseconds.
"""

from __future__ import annotations

import control  # noqa: F401  the lazy import of hybrid.lqr.lqr_gain, done once here

import hybrid  # noqa: F401  the vehicle models and their caches
