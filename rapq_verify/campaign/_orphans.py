"""Imported only by the pool's forkserver (its preload list): the forkserver dies with the coordinator.

A SIGKILLed coordinator cannot stop its pool; with the kernel's parent-death signal the
forkserver is killed with it, and each worker, which sets the same signal towards the
forkserver (:func:`~rapq_verify.campaign.backends.die_with_parent`), follows. Never import
this module in the coordinator: it would tie the coordinator to its own parent.
"""

from __future__ import annotations

import os

from .backends import die_with_parent

die_with_parent(os.getppid())
