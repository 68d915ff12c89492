"""A campaign's aggregates: verdict counts, collision rates with Wilson intervals, quantile bands.

Pure functions of the run records (sorted by index), so the aggregate JSON is the same
whichever backend ran the runs and in whatever order they finished. Wall-clock times
are aggregated separately (:func:`timing_summary`) into ``timings.json``.

* **Collision rate** of a group of runs (Example 1; ``"collisions"``): ``k / n`` with ``k``
  the runs whose ego footprint met an actual vehicle's, and its Wilson score interval at
  the campaign's ``confidence`` (:func:`scipy.stats.binomtest`, ``method="wilson"``); runs
  that failed with an error are not trials and are counted apart. Example 2
  (``"violations"``): ``k`` counts the runs whose planner exceeded ``tau_p``.
* **Quantiles** (5, 25, 50, 75, 95 %) of each run's scalar outcomes (:data:`METRICS`):
  Example 1's smallest clearance, plans, replans, FCU infeasibilities, first
  infeasibility time, progress, largest relative certificate; Example 2's largest
  per-interval collision probability and progress of the planner and both baselines.
* **Lateral band**: the 10 / 50 / 90 % quantiles of the ego's lateral position across a
  variant's runs at every recorded time (thinned to at most :data:`BAND_POINTS` times).
* **Verdict**: *violated* when a run violated its property (Example 1: collided), else *failed* when a run failed (a solver
  or run-time error, or a plan without a finite certificate), else *verified*; exit
  codes 0 / 1 / 2 as for ``rapq-verify run``.
"""

from __future__ import annotations

import math
from pathlib import PurePath
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from ..kinds import kind_named
from .spec import CampaignSpec

__all__ = ["aggregate", "timing_summary", "wilson_interval", "rate_key", "singular", "QUANTILES", "BAND_POINTS", "SCHEMA_VERSION"]


def singular(key: str) -> str:
    """The singular of a rate key (``"collisions"`` -> ``"collision"``, ``"crashes"`` -> ``"crash"``)."""
    if key.endswith(("shes", "ches", "xes", "sses")):
        return key[:-2]
    return key[:-1] if key.endswith("s") else key


def rate_key(report: Mapping[str, Any]) -> str:
    """Where a campaign report's rates are: its scenario kind's rate key (``"collisions"``, ``"violations"``)."""
    return kind_named(report["scenario_kind"]).campaign.rate[0]

SCHEMA_VERSION = 1
QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)
BAND_POINTS = 121
STATUSES = ("verified", "violated", "failed")
_CODES = {"verified": 0, "violated": 1, "failed": 2}


def wilson_interval(k: int, n: int, confidence: float) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n`` (``(0, 1)`` for ``n = 0``)."""
    from scipy.stats import binomtest           # scipy.stats takes 0.3 s to import: only when aggregating

    if n == 0:
        return (0.0, 1.0)
    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return (float(ci.low), float(ci.high))


def _number(value: Any) -> float:
    """A record's number back from canonical JSON (``"inf"`` etc. are strings there)."""
    return float(value)


def _quantiles(values: Sequence[float | None]) -> dict[str, Any]:
    finite = [v for v in values if v is not None]
    out: dict[str, Any] = {"n": len(finite)}
    if finite:
        arr = np.array([_number(v) for v in finite])
        qs = np.quantile(arr, QUANTILES) if np.all(np.isfinite(arr)) else \
            np.array([np.quantile(arr, q, method="inverted_cdf") for q in QUANTILES])
        out.update({f"q{round(q * 100):02d}": float(v) for q, v in zip(QUANTILES, qs, strict=True)})
        out["min"], out["max"] = float(arr.min()), float(arr.max())
    return out


def _band(records: Sequence[Mapping[str, Any]]) -> dict[str, Any] | None:
    series = [r for r in records if r.get("y_m") is not None]
    if not series or len({len(r["y_m"]) for r in series}) != 1:
        return None
    t = np.array([_number(v) for v in series[0]["time_s"]])
    y = np.array([[_number(v) for v in r["y_m"]] for r in series])
    every = max(1, math.ceil(t.size / BAND_POINTS))
    keep = np.arange(0, t.size, every)
    q10, q50, q90 = np.quantile(y[:, keep], [0.1, 0.5, 0.9], axis=0)
    spread = float(np.mean(np.quantile(y, 0.9, axis=0) - np.quantile(y, 0.1, axis=0)))
    return {"n": len(series), "time_s": t[keep], "y_q10_m": q10, "y_q50_m": q50, "y_q90_m": q90,
            "lateral_spread_m": spread}


def group_stats(records: Sequence[Mapping[str, Any]], confidence: float, kind: str) -> dict[str, Any]:
    """Counts, the rate (the kind's: collisions, violations) with its Wilson interval, quantiles and the
    lateral band (:class:`rapq_verify.kinds.CampaignPart`)."""
    part = kind_named(kind).campaign
    counts = {s: sum(r["status"] == s for r in records) for s in STATUSES}
    trials = [r for r in records if r["status"] != "failed" or "n_plans" in r]      # an error is no trial
    k = sum(part.counted(r) for r in trials)
    n = len(trials)
    lo, hi = wilson_interval(k, n, confidence)
    solvers: dict[str, int] = {}
    for r in records:
        for name, count in (r.get("solvers") or {}).items():
            solvers[name] = solvers.get(name, 0) + count
    return {
        "n_runs": len(records), "counts": counts,
        part.rate[0]: {"k": k, "n": n, "rate": k / n if n else None, "wilson_low": lo, "wilson_high": hi,
                         "confidence": confidence},
        "quantiles": {m: _quantiles([r.get(m) for r in trials]) for m in part.metrics},
        "lateral_band": _band(trials),
        "solvers": solvers, "fallbacks": sum(int(r.get("fallbacks") or 0) for r in records),
    }


def _verdict(records: Sequence[Mapping[str, Any]], stats: Mapping[str, Any], labels: Mapping[int, str],
             kind: str) -> dict:
    key, did = kind_named(kind).campaign.rate
    c = stats[key]
    interval = (f"{singular(key)} rate {c['k']}/{c['n']}, {c['confidence']:.0%} Wilson interval "
                f"[{c['wilson_low']:.3g}, {c['wilson_high']:.3g}]")
    violated = [r for r in records if r["status"] == "violated"]
    failed = [r for r in records if r["status"] == "failed"]
    if violated:
        first = violated[0]
        status = "violated"
        summary = (f"violated: {len(violated)} of {len(records)} runs {did} ({interval}); first: run {first['index']} "
                   f"(variant {labels[first['variant']]}, seed {first['seed']}): {first['summary']}")
    elif failed:
        first = failed[0]
        status = "failed"
        summary = (f"failed: {len(failed)} of {len(records)} runs failed; first: run {first['index']} "
                   f"(variant {labels[first['variant']]}, seed {first['seed']}): {first['summary']}")
    else:
        status = "verified"
        summary = f"verified: no run of {len(records)} {did} ({interval}), every plan certified"
    return {"status": status, "code": _CODES[status], "summary": summary}


def aggregate(spec: CampaignSpec, records: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """The campaign report's data (``report.json``) from every run's record."""
    ordered = sorted(records, key=lambda r: r["index"])
    if [r["index"] for r in ordered] != list(range(spec.n_runs)):
        raise ValueError(f"aggregate needs all {spec.n_runs} runs, got {len(ordered)}")
    labels = {v.index: v.label for v in spec.variants}
    kind = spec.scenario.kind
    overall = group_stats(ordered, spec.confidence, kind)
    variants = []
    for v in spec.variants:
        mine = [r for r in ordered if r["variant"] == v.index]
        variants.append({"index": v.index, "label": v.label, "overrides": dict(v.overrides),
                         "alpha": v.scenario.alpha, **group_stats(mine, spec.confidence, kind)})
    runs = [{"index": r["index"], "key": r["key"], "variant": r["variant"], "seed": r["seed"], "status": r["status"],
             "summary": r["summary"]} for r in ordered if r["status"] != "verified"]
    return {
        "schema_version": SCHEMA_VERSION, "kind": "campaign", "scenario_kind": kind,
        "campaign": _campaign(spec), "digest": spec.digest(), "n_runs": spec.n_runs,
        "verdict": _verdict(ordered, overall, labels, kind),
        "overall": overall, "variants": variants, "not_verified": runs,
        "property": kind_named(kind).campaign.property,
    }


def _campaign(spec: CampaignSpec) -> dict[str, Any]:
    """The resolved campaign, with its file by name only: the path as typed (``./c.toml``, an
    absolute path, an install location) must not change ``report.json``; ``timings.json``
    keeps the full path."""
    out = spec.to_mapping()
    out["file"] = PurePath(out.pop("source")).name
    return out


def timing_summary(records: Iterable[Mapping[str, Any]], *, backend: str, workers: int, wall_s: float,
                   executed: int, skipped: int, n_programs_shared: int) -> dict[str, Any]:
    """``timings.json``: per-run wall-clock distributions (all runs) and this invocation's throughput."""
    records = list(records)
    modules = sorted({m for r in records for m in (r.get("timings_s") or {})})
    per_module = {m: _quantiles([r["timings_s"].get(m) for r in records if m in (r.get("timings_s") or {})])
                  for m in modules}
    built = sum(int(r.get("programs_built") or 0) for r in records)
    return {"backend": backend, "workers": workers, "wall_s": wall_s, "runs_executed": executed,
            "runs_skipped": skipped, "runs_per_s": executed / wall_s if wall_s > 0 and executed else None,
            "run_s": per_module, "programs_shared": n_programs_shared, "programs_built_in_runs": built}
