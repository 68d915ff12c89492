"""The campaign report, ``report.html``: one self-contained page drawn from ``report.json`` and ``timings.json``."""

from __future__ import annotations

import json
from typing import Any, Mapping

import numpy as np
from matplotlib.figure import Figure

from .. import palette
from ..report import _CSS, _esc, _kv, _png, _table
from ..kinds import kind_named
from .aggregate import rate_key, singular

__all__ = ["render_campaign_html", "draw_campaign_figures"]


def _f(value: Any) -> float:
    return float(value) if value is not None else float("nan")


_MODULE_LABEL = {"wall": "task (run, record, overhead)", "total": "whole run", "rau": "RAU", "plan": "planner",
                 "fcu": "FCU"}


def _quantile_strips(ax: Any, rows: list[tuple[str, Mapping[str, Any]]], colour: str, xlabel: str,
                     ylabel: str, clip_outliers: bool = False) -> None:
    """One row per ``(label, quantiles)``: thin 5-95 % line, thick 25-75 % bar, open median, x at min and max.

    With ``clip_outliers`` the axis ends a little beyond the largest 95 % quantile and a maximum
    beyond it is written at the axis' end with its value (a warm-up run does not squeeze the rest).
    """
    hi_q = max((_f(q["q95"]) for _label, q in rows if q.get("n")), default=1.0)
    right = hi_q * 1.35 if clip_outliers and hi_q > 0 else None
    for i, (_label, q) in enumerate(rows):
        if not q.get("n"):
            continue
        ax.plot([_f(q["q05"]), _f(q["q95"])], [i, i], color=colour, lw=1)
        ax.plot([_f(q["q25"]), _f(q["q75"])], [i, i], color=colour, lw=6, solid_capstyle="butt")
        ax.plot([_f(q["q50"])], [i], "o", color="white", mec=colour, clip_on=False, zorder=4)
        for x in (_f(q["min"]), _f(q["max"])):
            if right is not None and x > right:
                ax.annotate(f"max {x:.2g} →", (right, i), xytext=(-2, 6), textcoords="offset points", ha="right",
                            fontsize=8, color=colour)
            else:
                ax.plot([x], [i], "x", color=colour, ms=5, clip_on=False)
    ax.set_yticks(np.arange(len(rows)), [label for label, _ in rows])
    ax.set_ylim(len(rows) - 0.5, -0.5)
    if right is not None:
        ax.set_xlim(0.0, right)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(axis="x", alpha=0.3)


_STRIPS = " Lines: 5-95 % of the runs; bars: 25-75 %; circle: median; x: smallest and largest."


def _fig_rates(fig: Figure, report: Mapping[str, Any]) -> str:
    ax = fig.add_subplot()
    rows = report["variants"]
    y = np.arange(len(rows))
    key = rate_key(report)
    rate = np.array([_f(r[key]["rate"]) for r in rows])
    lo = np.array([r[key]["wilson_low"] for r in rows], dtype=float)
    hi = np.array([r[key]["wilson_high"] for r in rows], dtype=float)
    ax.errorbar(rate, y, xerr=[np.nan_to_num(rate - lo), np.nan_to_num(hi - rate)], fmt="o", color=palette.WITNESS,
                capsize=4, clip_on=False)
    ax.set_yticks(y, [str(r["label"]) for r in rows])
    ax.set_ylim(len(rows) - 0.5, -0.5)
    ax.set_xlim(0, max(0.05, float(np.nanmax(hi)) * 1.1))
    conf = report["campaign"]["confidence"]
    what = singular(key)
    ax.set_xlabel(f"{what} rate per run [-] ({conf:.0%} Wilson interval)")
    ax.set_ylabel("variant")
    ax.grid(axis="x", alpha=0.3)
    return (f"{what.capitalize()} rate of each variant ({kind_named(report['scenario_kind']).campaign.rate[1]}) with its {conf:.0%} "
            "Wilson score interval: the true rate lies in the interval with that confidence.")


def _fig_margin(fig: Figure, report: Mapping[str, Any]) -> str:
    ax = fig.add_subplot()
    metric, label, caption, contact = kind_named(report["scenario_kind"]).campaign.margin
    if contact:
        ax.axvline(0.0, color=palette.WITNESS, ls="--", lw=1)
        ax.annotate("contact", (0.0, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -12),
                    textcoords="offset points", color=palette.WITNESS, fontsize="small")
    _quantile_strips(ax, [(str(r["label"]), r["quantiles"][metric]) for r in report["variants"]],
                     palette.EGO, label, "variant")
    if contact:
        ax.set_xlim(left=min(ax.get_xlim()[0], -0.05))
        ax.margins(x=0.05)
    return caption + _STRIPS


def _fig_bands(fig: Figure, report: Mapping[str, Any]) -> str:
    rows = [(i, r) for i, r in enumerate(report["variants"]) if r.get("lateral_band") is not None]
    axes = fig.subplots(len(rows), 1, sharex=True, sharey=True, squeeze=False)[:, 0]
    medians = [(np.array(r["lateral_band"]["time_s"], dtype=float), np.array(r["lateral_band"]["y_q50_m"],
                                                                            dtype=float)) for _i, r in rows]
    for ax, (i, r) in zip(axes, rows, strict=True):
        colour = palette.variant_colour(i)
        band = r["lateral_band"]
        t = np.array(band["time_s"], dtype=float)
        for tm, ym in medians:                       # the other variants' medians, for comparison
            ax.plot(tm, ym, color="0.75", lw=0.8, zorder=1)
        ax.fill_between(t, np.array(band["y_q10_m"], dtype=float), np.array(band["y_q90_m"], dtype=float),
                        color=colour, alpha=0.35, lw=0, zorder=2)
        ax.plot(t, np.array(band["y_q50_m"], dtype=float), color=colour, lw=1.8, zorder=3)
        ax.set_title(f"{r['label']}: spread {float(band['lateral_spread_m']):.2f} m", fontsize=9, loc="left")
        ax.set_ylabel("y [m]")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time t [s]")
    return ("Median (line) and [10 %, 90 %] band (shaded) of the ego's lateral position over each variant's "
            "runs, one panel per variant; grey: the other variants' medians.")


def _fig_timings(fig: Figure, timings: Mapping[str, Any]) -> str:
    modules = [m for m in ("wall", "total", "rau", "plan", "fcu") if m in timings["run_s"]]
    _quantile_strips(fig.add_subplot(), [(_MODULE_LABEL[m], timings["run_s"][m]) for m in modules],
                     palette.MODULE["evaluate"], "seconds per run", "part of the run", clip_outliers=True)
    return ("Wall-clock time per run: the whole task, the run, and its RAU, planner and FCU parts (the modules do "
            "not add up to the run: it also simulates the vehicles); a maximum far beyond the rest (a worker's "
            "first run, which builds its caches) is written at the axis' end. Not reproducible; from "
            "timings.json." + _STRIPS)


def draw_campaign_figures(report: Mapping[str, Any], timings: Mapping[str, Any]) -> list[tuple[str, Figure, str]]:
    """``(key, figure, caption)`` of every figure of the campaign report."""
    n = max(1, len(report["variants"]))
    n_bands = sum(r.get("lateral_band") is not None for r in report["variants"])
    out = []
    for key, draw, height, source in (("rates", _fig_rates, 1.2 + 0.4 * n, report),
                                      ("margin", _fig_margin, 1.2 + 0.4 * n, report),
                                      ("bands", _fig_bands, 0.8 + 1.6 * n_bands, report),
                                      ("timings", _fig_timings, 2.6, timings)):
        if key == "bands" and all(r.get("lateral_band") is None for r in report["variants"]):
            continue
        fig = Figure(figsize=(10, max(2.6, height)), layout="constrained")
        caption = draw(fig, source)
        out.append((key, fig, caption))
    return out


def render_campaign_html(report: Mapping[str, Any], timings: Mapping[str, Any]) -> str:
    """The campaign report as one HTML document with embedded figures."""
    c = report["campaign"]
    verdict = report["verdict"]
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
             "<meta name='viewport' content='width=device-width, initial-scale=1'>"
             f"<title>rapq-verify campaign: {_esc(c['name'])}</title><style>{_CSS}</style></head><body>",
             f"<h1>Campaign report: {_esc(c['name'])}</h1>",
             f"<p>{_esc(c['description'])}</p>",
             f"<p>{_esc(report['n_runs'])} runs: {_esc(len(report['variants']))} variants &times; "
             f"{_esc(c['seeds'])} seeds (from {_esc(c['first_seed'])}) of scenario "
             f"<b>{_esc(c['scenario']['name'])}</b> &middot; "
             f"campaign file {_esc(timings.get('campaign_file', c.get('file')))} &middot; digest "
             f"{_esc(report['digest'])}</p>",
             f"<div class='verdict {_esc(verdict['status'])}'>Verdict: <b>{_esc(verdict['status'].upper())}</b> "
             f"&mdash; {_esc(verdict['summary'])}<br>property: {_esc(report['property'])}</div>",
             "<h2>Variants</h2>"]
    rows: list[Mapping[str, Any]] = []
    key = rate_key(report)
    for r in [{"label": "all runs", **report["overall"]}] + list(report["variants"]):
        col, q = r[key], r["quantiles"]
        row = {"variant": r["label"], "runs": r["n_runs"], "verified": r["counts"]["verified"],
               "violated": r["counts"]["violated"], "failed": r["counts"]["failed"],
               key: f"{col['k']}/{col['n']}",
               "Wilson interval": f"[{col['wilson_low']:.3g}, {col['wilson_high']:.3g}]"}
        for label, metric in kind_named(report["scenario_kind"]).campaign.columns:
            head, _, field = metric.partition(".")
            row[label] = ((r.get(head) or {}).get(field, "") if head == "lateral_band"
                          else q[metric].get("q50", ""))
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
    parts.append(f"<details><summary>per-run seconds</summary><pre>"
                 f"{_esc(json.dumps(timings['run_s'], indent=1, ensure_ascii=False))}"
                 "</pre></details>")
    parts.append("<h2>Campaign, resolved</h2>")
    parts.append(f"<details><summary>sweep, seeds and base scenario</summary><pre>"
                 f"{_esc(json.dumps(c, indent=1, sort_keys=True, ensure_ascii=False))}</pre></details>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
