"""Plain implementations of the FCU's FCL query and the RAU's occupancy, the oracles of their fast paths.

Used by the tests and by ``bench/pipeline.py`` (as the baseline measured in the same run).
"""

from __future__ import annotations

import fcl
import numpy as np
from scipy.special import ndtr

from rapq_verify.fcu import _SLAB_S, Footprints, RiskSet, _candidate_pairs
from rapq_verify.mdp import GridSpec
from rapq_verify.rau import PredictedVehicle, strip_grid


def fresh_fcl_pairs(fp: Footprints, risk: RiskSet) -> set[tuple[int, int]]:
    """Oracle: fresh FCL objects for every footprint and box, one broad phase over all of them, no pre-filter."""
    def objects(sizes, centres, yaws):
        out = []
        for size, centre, yaw in zip(sizes, centres, yaws, strict=True):
            c, s = np.cos(yaw), np.sin(yaw)
            rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            geom = fcl.Box(*size)
            out.append((geom, fcl.CollisionObject(geom, fcl.Transform(rot, centre))))
        return out
    boxes = objects(np.column_stack([risk.x_max_m - risk.x_min_m, risk.y_max_m - risk.y_min_m,
                                     np.maximum(risk.t_end_s - risk.t_start_s, 2 * _SLAB_S)]),
                    np.column_stack([(risk.x_max_m + risk.x_min_m) / 2, (risk.y_max_m + risk.y_min_m) / 2,
                                     (risk.t_end_s + risk.t_start_s) / 2]), np.zeros(len(risk)))
    feet = objects(np.column_stack([fp.length_m, fp.width_m, np.full(len(fp), 2 * _SLAB_S)]),
                   np.column_stack([fp.x_m, fp.y_m, fp.t_s]), fp.yaw_rad)
    index = {id(g): ("b", i) for i, (g, _o) in enumerate(boxes)} | {id(g): ("f", i) for i, (g, _o) in enumerate(feet)}
    managers = []
    for objs in (feet, boxes):
        m = fcl.DynamicAABBTreeCollisionManager()
        m.registerObjects([o for _g, o in objs])
        m.setup()
        managers.append(m)
    data = fcl.CollisionData(request=fcl.CollisionRequest(num_max_contacts=8 * len(fp) * len(risk) + 8,
                                                          enable_contact=True))
    managers[0].collide(managers[1], data, fcl.defaultCollisionCallback)
    found = set()
    for contact in data.result.contacts:
        (k1, i1), (_k2, i2) = index[id(contact.o1)], index[id(contact.o2)]
        found.add((i1, i2) if k1 == "f" else (i2, i1))
    return found


def dense_occupancy(grid: GridSpec, times: np.ndarray, dt: float, vehicles: tuple[PredictedVehicle, ...],
                    strips: int) -> tuple[np.ndarray, np.ndarray | None]:
    """Oracle: every vehicle's factor 1 - p_y p_x over the whole (T, rows, cols) block, four ndtr per interval."""
    def interval(lo, hi, mean, std):
        a, b = (lo - mean) / std, (hi - mean) / std
        return np.where(a > 0, ndtr(-a) - ndtr(-b), ndtr(b) - ndtr(a))
    x_lo = grid.x_min_m + np.arange(grid.cols) * grid.cell_length_m
    out = []
    for g in [grid] + ([strip_grid(grid, strips)] if strips > 1 else []):
        y_lo = g.y_min_m + np.arange(g.rows) * g.cell_width_m
        free = np.ones((times.size, g.rows, g.cols))
        for v in vehicles:
            sweep = 0.5 * abs(v.speed_mps) * dt
            px = interval(x_lo[None, :] - v.length_m / 2 - sweep,
                          x_lo[None, :] + g.cell_length_m + v.length_m / 2 + sweep,
                          (v.x_m + v.speed_mps * times)[:, None],
                          (v.sigma_x_m + v.sigma_speed_mps * np.abs(times))[:, None])
            py = interval(y_lo - v.width_m / 2, y_lo + g.cell_width_m + v.width_m / 2, np.full(g.rows, v.y_m),
                          np.full(g.rows, v.sigma_y_m))
            free = free * (1.0 - py[None, :, None] * px[:, None, :])
        out.append(np.clip(1.0 - free, 0.0, 1.0))
    return out[0], (out[1] if strips > 1 else None)


def sat_check(fp: Footprints, risk: RiskSet, p_threshold: float) -> tuple[bool, np.ndarray]:
    """The FCU's check by the exact separating-axis test alone (numpy, no FCL): the same time and bounding-box
    broad phase (:func:`rapq_verify.fcu._candidate_pairs`), the four axes on each pair, the pairs sorted
    by time. Returns the verdict and the ``(footprint, box)`` pairs. The baseline of ``bench/pipeline.py``'s
    FCU ratio; it agrees with FCL except within 1e-6 m of touching."""
    f, b = _candidate_pairs(fp, risk)
    cs, sn = np.cos(fp.yaw_rad[f]), np.sin(fp.yaw_rad[f])
    c, s = np.abs(cs), np.abs(sn)
    hl, hw = fp.length_m[f] / 2, fp.width_m[f] / 2
    dx = (risk.x_min_m[b] + risk.x_max_m[b]) / 2 - fp.x_m[f]
    dy = (risk.y_min_m[b] + risk.y_max_m[b]) / 2 - fp.y_m[f]
    bx, by = (risk.x_max_m[b] - risk.x_min_m[b]) / 2, (risk.y_max_m[b] - risk.y_min_m[b]) / 2
    hit = ((np.abs(dx) <= bx + hl * c + hw * s) & (np.abs(dy) <= by + hl * s + hw * c)
           & (np.abs(dx * cs + dy * sn) <= hl + bx * c + by * s) & (np.abs(-dx * sn + dy * cs) <= hw + bx * s + by * c))
    f, b = f[hit], b[hit]
    order = np.lexsort((b, f, fp.t_s[f]))
    pairs = np.column_stack([f[order], b[order]])
    return not bool(np.any(risk.p_collision[pairs[:, 1]] > p_threshold)), pairs


def plain_zone_weights(mdp) -> np.ndarray:
    """Oracle of :func:`rapq_verify.planner.models.zone_weights`: the charged swept entries picked from the
    full (S, A, K, J) arrays by a boolean mask, per call (the implementation before its layout was cached)."""
    tr = mdp.transitions
    charged = mdp.swept_charged
    factor = float(mdp.gamma) ** np.arange(int(tr.steps.max()), dtype=float)[np.maximum(tr.sweep_delay, 0)]
    n_entries, n_zones = tr.prob.size, 6
    slot = np.arange(n_entries).reshape(tr.prob.shape)[..., None] * n_zones + mdp.swept_safety
    weight = np.bincount(slot[charged], weights=factor[charged], minlength=n_entries * n_zones)
    return weight.reshape(tr.prob.shape + (n_zones,))


def plain_cost_moments(mdp, scales):
    """Oracle of :func:`rapq_verify.planner.models.swept_cost_moments`: the 4-d matmul of the zone weights."""
    weight = plain_zone_weights(mdp)
    return [weight @ mdp.rewards.log_mgf_table(float(t)) for t in scales], weight @ mdp.rewards.mean_table()


class PlainSweeper:
    """Oracle of :class:`rapq_verify.planner.operators.Sweeper`: a fresh :func:`bellman_t` per sweep."""

    def __init__(self, kernel, form="exact") -> None:
        self.kernel, self.form = kernel, form

    def __call__(self, qt, out):
        from rapq_verify.planner.operators import bellman_t
        out[...] = bellman_t(self.kernel, qt, self.form)
        return out
