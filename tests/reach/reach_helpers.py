"""Helpers shared by the reach tests (a uniquely named module, unlike ``conftest``)."""

from __future__ import annotations

import numpy as np

from reach import PredictionSettings, StatePartition


def refined(ds_m: float, dv_mps: float) -> PredictionSettings:
    """Default settings on a finer (s, v) partition."""
    return PredictionSettings(partition=StatePartition(ds_m=ds_m, dv_mps=dv_mps))


def coarse_positions(p_cells: np.ndarray, partition: StatePartition, bin_m: float = 10.0) -> np.ndarray:
    """Position marginal of (..., n_cells + 1) aggregated to bins of ``bin_m`` metres."""
    pos = partition.position_marginal(p_cells)
    factor = round(bin_m / partition.ds_m)
    return pos.reshape(*pos.shape[:-1], -1, factor).sum(axis=-1)
