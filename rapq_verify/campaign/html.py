"""The campaign report, ``report.html``: one self-contained page drawn from ``report.json`` and ``timings.json``."""

from __future__ import annotations

import json
from typing import Any, Mapping

import numpy as np
from matplotlib.figure import Figure

from ..report import _CSS, _esc, _kv, _png, _table
from .aggregate import RATES, rate_key

__all__ = ["render_campaign_html", "draw_campaign_figures"]


def _f(value: Any) -> float:
    return float(value) if value is not None else float("nan")


def _quantile_strips(ax: Any, rows: list[tuple[str, Mapping[str, Any]]], colour: str, xlabel: str,
                     ylabel: str) -> None:
    """One row per ``(label, quantiles)``: thin 5-95 % line, thick 25-75 % bar, open median, x at min and max."""
    for i, (_label, q) in enumerate(rows):
        if not q.get("n"):
            continue
        ax.plot([_f(q["q05"]), _f(q["q95"])], [i, i], color=colour, lw=1)
        ax.plot([_f(q["q25"]), _f(q["q75"])], [i, i], color=colour, lw=6, solid_capstyle="butt")
        ax.plot([_f(q["q50"])], [i], "o", color="white", mec=colour)
        ax.plot([_f(q["min"]), _f(q["max"])], [i, i], "x", color=colour, ms=5)
    ax.set_yticks(np.arange(len(rows)), [label for label, _ in rows])
    ax.invert_yaxis()
    ax.set_xlabel(f"{xlabel} (5-25-50-75-95 % quantiles, x: min and max)")
    ax.set_ylabel(ylabel)


def _fig_rates(fig: Figure, report: Mapping[str, Any]) -> str:
    ax = fig.add_subplot()
    rows = report["variants"]
    y = np.arange(len(rows))
    key = rate_key(report)
    rate = np.array([_f(r[key]["rate"]) for r in rows])
    lo = np.array([r[key]["wilson_low"] for r in rows], dtype=float)
    hi = np.array([r[key]["wilson_high"] for r in rows], dtype=float)
    ax.errorbar(rate, y, xerr=[np.nan_to_num(rate - lo), np.nan_to_num(hi - rate)], fmt="o", color="tab:red",
                capsize=4)
    ax.set_yticks(y, [r["label"] for r in rows])
    ax.invert_yaxis()
    ax.set_xlim(0, max(0.05, float(np.nanmax(hi)) * 1.1))
    conf = report["campaign"]["confidence"]
    what = key[:-1]
    ax.set_xlabel(f"{what} rate per run [-] ({conf:.0%} Wilson interval)")
    ax.set_ylabel("variant")
    return f"{what.capitalize()} rate of each variant ({RATES[report['scenario_kind']][1]}) with its {conf:.0%} " \
           "Wilson score interval"


def _fig_margin(fig: Figure, report: Mapping[str, Any]) -> str:
    ax = fig.add_subplot()
    if report["scenario_kind"] == "overtaking":
        _quantile_strips(ax, [(r["label"], r["quantiles"]["max_p_collision"]) for r in report["variants"]],
                         "tab:blue", "the planner's largest summed collision probability per interval [-]", "variant")
        return "The planner's largest per-interval collision probability (Althoff et al. 2009), per variant"
    ax.axvline(0.0, color="tab:red", ls="--", lw=1)
    ax.annotate("contact", (0.0, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -12),
                textcoords="offset points", color="tab:red", fontsize="small")
    _quantile_strips(ax, [(r["label"], r["quantiles"]["min_clearance_m"]) for r in report["variants"]], "tab:blue",
                     "smallest clearance to any vehicle in a run [m]", "variant")
    return "Distribution of each run's smallest separating-axis clearance, per variant"


def _fig_bands(fig: Figure, report: Mapping[str, Any]) -> str:
    ax = fig.add_subplot()
    colours = [f"C{i % 10}" for i in range(len(report["variants"]))]
    for colour, r in zip(colours, report["variants"]):
        band = r.get("lateral_band")
        if band is None:
            continue
        t = np.array(band["time_s"], dtype=float)
        ax.fill_between(t, np.array(band["y_q10_m"], dtype=float), np.array(band["y_q90_m"], dtype=float),
                        color=colour, alpha=0.2)
        ax.plot(t, np.array(band["y_q50_m"], dtype=float), color=colour,
                label=f"{r['label']} (spread {float(band['lateral_spread_m']):.2f} m)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("ego lateral position y [m]")
    ax.legend(fontsize="small")
    return "Median and [10 %, 90 %] band of the ego's lateral position across each variant's runs"


def _fig_timings(fig: Figure, timings: Mapping[str, Any]) -> str:
    modules = [m for m in ("wall", "total", "rau", "plan", "fcu") if m in timings["run_s"]]
    _quantile_strips(fig.add_subplot(), [(m, timings["run_s"][m]) for m in modules], "tab:green",
                     "seconds per run", "part of the run")
    return "Wall-clock time per run and per module (not reproducible; from timings.json)"


def draw_campaign_figures(report: Mapping[str, Any], timings: Mapping[str, Any]) -> list[tuple[str, Figure, str]]:
    """``(key, figure, caption)`` of every figure of the campaign report."""
    n = max(1, len(report["variants"]))
    out = []
    for key, draw, height, source in (("rates", _fig_rates, 1.2 + 0.4 * n, report),
                                      ("margin", _fig_margin, 1.2 + 0.4 * n, report),
                                      ("bands", _fig_bands, 4.0, report), ("timings", _fig_timings, 2.6, timings)):
        if key == "bands" and all(r.get("lateral_band") is None for r in report["variants"]):
            continue
        fig = Figure(figsize=(9, max(2.6, height)), layout="constrained")
        caption = draw(fig, source)
        out.append((key, fig, caption))
    return out


def render_campaign_html(report: Mapping[str, Any], timings: Mapping[str, Any]) -> str:
    """The campaign report as one HTML document with embedded figures."""
    c = report["campaign"]
    verdict = report["verdict"]
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
             f"<title>rapq-verify campaign: {_esc(c['name'])}</title><style>{_CSS}</style></head><body>",
             f"<h1>Campaign report: {_esc(c['name'])}</h1>",
             f"<p>{_esc(c['description'])}</p>",
             f"<p>{report['n_runs']} runs: {len(report['variants'])} variants &times; {c['seeds']} seeds "
             f"(from {c['first_seed']}) of scenario <b>{_esc(c['scenario']['name'])}</b> &middot; "
             f"campaign file {_esc(timings.get('campaign_file', c.get('file')))} &middot; digest "
             f"{_esc(report['digest'])}</p>",
             f"<div class='verdict {_esc(verdict['status'])}'>Verdict: <b>{_esc(verdict['status'].upper())}</b> "
             f"&mdash; {_esc(verdict['summary'])}<br>property: {_esc(report['property'])}</div>",
             "<h2>Variants</h2>"]
    rows = []
    key = rate_key(report)
    for r in [{"label": "all runs", **report["overall"]}] + list(report["variants"]):
        col, q = r[key], r["quantiles"]
        row = {"variant": r["label"], "runs": r["n_runs"], "verified": r["counts"]["verified"],
               "violated": r["counts"]["violated"], "failed": r["counts"]["failed"],
               key: f"{col['k']}/{col['n']}",
               "Wilson interval": f"[{col['wilson_low']:.3g}, {col['wilson_high']:.3g}]"}
        if report["scenario_kind"] == "overtaking":
            row.update({"median largest p": q["max_p_collision"].get("q50", ""),
                        "median progress [m]": q["progress_m"].get("q50", ""),
                        "always-overtake largest p": q["max_p_collision_always_overtake"].get("q50", "")})
        else:
            row.update({"median clearance [m]": q["min_clearance_m"].get("q50", ""),
                        "median replans": q["n_replans"].get("q50", ""),
                        "lateral spread [m]": (r.get("lateral_band") or {}).get("lateral_spread_m", "")})
        row["fallbacks"] = r["fallbacks"]
        rows.append(row)
    parts.append(_table(rows, list(rows[0])))
    parts.append("<h2>Figures</h2>")
    for key, fig, caption in draw_campaign_figures(report, timings):
        parts.append(f"<figure id='fig-{_esc(key)}'><img alt='{_esc(caption)}' src='data:image/png;base64,"
                     f"{_png(fig)}'><figcaption>{_esc(caption)}</figcaption></figure>")
    parts.append("<h2>Runs not verified</h2>")
    if report["not_verified"]:
        parts.append(_table(report["not_verified"], ["index", "variant", "seed", "status", "summary", "key"]))
        parts.append("<p>Each run's full record is <code>runs/KEY.json</code>.</p>")
    else:
        parts.append("<p>None.</p>")
    parts.append("<h2>Computation time</h2>" + _kv({k: v for k, v in timings.items() if k != "run_s"}))
    parts.append(f"<details><summary>per-run seconds</summary><pre>{_esc(json.dumps(timings['run_s'], indent=1))}"
                 "</pre></details>")
    parts.append("<h2>Campaign, resolved</h2>")
    parts.append(f"<details><summary>sweep, seeds and base scenario</summary><pre>"
                 f"{_esc(json.dumps(c, indent=1, sort_keys=True))}</pre></details>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
