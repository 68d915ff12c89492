"""Verification report: ``report.json`` (every figure's data, verdict, witness, configuration) and ``report.html``.

:func:`build_report` turns the results of a scenario run into a JSON-ready dict;
:func:`write_report` writes ``report.json`` and ONE self-contained ``report.html`` (the
figures as embedded PNG images) atomically; :func:`load_report` reads the JSON back and
:func:`render_html` draws the HTML from it alone, so a report can be re-rendered from its
``report.json`` (``rapq-verify report DIR``).

Determinism
-----------
Every float is rounded to :data:`SIGNIFICANT_DIGITS` significant digits (non-finite
floats become the strings ``"inf"``, ``"-inf"``, ``"nan"``), keys are sorted and the
wall-clock measurements live only under the top-level ``"timings"`` key: the same
scenario and seeds give a byte-identical ``report.json`` outside ``"timings"``.

Kinds
-----
The verdict, the report's data and its figures are the scenario kind's
(:mod:`rapq_verify.kinds`): :func:`build_report` asks the kind of the result
(:attr:`~rapq_verify.kinds.ScenarioKind.report`) for its part and adds the common one;
:func:`draw_figures` draws the kind's figures (:attr:`~rapq_verify.kinds.ScenarioKind.figures`)
from the report's data alone, found by the report's ``kind``. Each kind's part is in its
plug-in (e.g. :mod:`rapq_verify.plugins._highway_report`). The verdict carries its
statistical qualification (:func:`wilson_interval`), and every witness is read from the
results, never recomputed.

Path independence
-----------------
The scenario is recorded by its name and the SHA-256 digest of its resolved content
(``scenario``), never by the path it was read from: the same run from another directory or
checkout writes the same ``report.json`` outside ``"timings"``.

Figures
-------
Drawn from the report dict only (:func:`draw_figures`), with matplotlib's object-oriented
API on the Agg canvas (no pyplot state), in the colours of :mod:`rapq_verify.palette`; each
has a title and one caption sentence. The helpers here (``_box``, ``_draw_road``,
``_draw_witnesses``, ``_timeline``, ``_stacked``, ...) are shared by the kinds' figures.
"""

from __future__ import annotations

import base64
import hashlib
import html
import io
import json
import math
import os
import platform
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from ._atomic import write_texts
from ._provenance import versions
from ._json import SIGNIFICANT_DIGITS, plain as _plain, canonical_json as report_json
from .errors import ConfigError
from .kinds import kind_named, kind_of
from . import palette
from .safety import SafetyState
from .scenario_files import ScenarioFile

__all__ = ["SCHEMA_VERSION", "SIGNIFICANT_DIGITS", "PACKAGES", "CONFIDENCE", "build_report", "write_report",
           "load_report", "render_html", "draw_figures", "report_json", "wilson_interval"]

SCHEMA_VERSION = 1
PACKAGES = ("rapq-verify", "numpy", "scipy", "cvxpy", "clarabel", "control", "python-fcl", "rerun-sdk", "matplotlib")

CONFIDENCE = 0.95
"""Confidence level of the report's Wilson intervals."""

JSON_NAME = "report.json"
HTML_NAME = "report.html"

_EVENT_STYLE = {"env": ("|", 6, "env: environment update"), "pl": ("^", 8, "pl: plan"),
                "rpl": ("X", 9, "rpl: replan (FCU infeasible)")}


# --------------------------------------------------------------------------------------- JSON data

def _name(scenario_file: Any, default: str) -> str:
    name = getattr(scenario_file, "name", None)
    if isinstance(scenario_file, Mapping):
        name = scenario_file.get("name")
    return name if isinstance(name, str) and name else default


def build_report(scenario_file: Any, results: object) -> dict:
    """The verification report of one scenario run, as JSON-ready, deterministic data.

    Parameters
    ----------
    scenario_file : object or None
        The loaded scenario configuration, recorded as data (dataclasses by field). With
        ``None`` the configurations carried by the results are the record (they are
        recorded in every case under ``config.resolved``).
    results : object
        A scenario's result (:func:`rapq_verify.kinds.run_scenario`); its kind
        (:func:`rapq_verify.kinds.kind_of`) builds the kind's part of the report.

    Returns
    -------
    dict
        ``schema_version``, ``kind`` (the kind's name), ``name``,
        ``verdict`` (``status``, ``property``, ``witness``; Example 1 also
        ``first_infeasible``), ``summary``, ``figures`` (the data of every figure),
        ``certificates`` (per plan: time, solver, status, residual, bound, relative),
        ``config`` (``scenario_file`` and ``resolved``), ``seeds``, ``packages``,
        ``python`` and, apart, ``timings`` (wall-clock seconds, the only non-reproducible part).

    Raises
    ------
    ConfigError
        ``results`` is not the result of a scenario run.
    """
    report = kind_of(results).report(scenario_file, results)
    report.update(schema_version=SCHEMA_VERSION, packages=versions(PACKAGES), python=platform.python_version())
    recorded = _scenario_record(scenario_file)
    report["config"] = {"scenario_file": recorded, "resolved": report["config"]}
    report["scenario"] = {"name": report["name"],
                          "digest": hashlib.sha256(report_json({"scenario": recorded}).encode()).hexdigest()}
    return json.loads(report_json(report))


def _scenario_record(scenario_file: Any) -> Any:
    """The scenario as data, without where it was read from (a path differs between checkouts).

    A :class:`~rapq_verify.scenario_files.ScenarioFile`'s ``source`` (the path as typed, or
    the install path of a shipped scenario) is left out: the scenario is known by its
    name and by the digest of this record (its resolved content), so the same run from
    another directory or checkout writes the same bytes.
    """
    recorded = _plain(scenario_file)
    if isinstance(scenario_file, ScenarioFile) and isinstance(recorded, dict):
        recorded.pop("source", None)
    return recorded


def wilson_interval(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Wilson score interval of the binomial proportion ``k / n`` (``(0, 1)`` for ``n = 0``).

    The closed form (Wilson 1927, no continuity correction):
    :math:`(\\hat p + z^2/2n \\pm z\\sqrt{\\hat p(1-\\hat p)/n + z^2/4n^2}) / (1 + z^2/n)`
    with :math:`z` the two-sided normal quantile of ``confidence``.
    """
    if not (isinstance(n, (int, np.integer)) and isinstance(k, (int, np.integer)) and 0 <= k <= n):
        raise ConfigError("k, n", (k, n), "integers with 0 <= k <= n")
    if not 0.0 < confidence < 1.0:
        raise ConfigError("confidence", confidence, "a probability in (0, 1)")
    if n == 0:
        return (0.0, 1.0)
    z = float(_normal_quantile(0.5 + confidence / 2.0))
    p, z2 = k / n, z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2.0 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n)) / denom
    low = 0.0 if k == 0 else max(0.0, centre - half)
    high = 1.0 if k == n else min(1.0, centre + half)
    return (low, high)


def _normal_quantile(q: float) -> float:
    from scipy.special import ndtri           # scipy.special is light; scipy.stats is not
    return float(ndtri(q))


def _qualification(variants: Mapping[str, Any], confidence: float = CONFIDENCE) -> dict:
    """How far the runs of each variant bound its collision rate: runs, collisions, Wilson interval."""
    rows = {}
    for name, runs in variants.items():
        n, k = len(runs.runs), int(runs.collisions)
        low, high = wilson_interval(k, n, confidence)
        rows[name] = {"runs": n, "collisions": k, "wilson_low": low, "wilson_high": high}
    return {"confidence": confidence, "method": "Wilson score interval of the collision rate per run",
            "variants": rows}


# ------------------------------------------------------------------------------------- Example 1

def _verdict_entry(judgement: Any, qualification: dict) -> dict:
    """The report's ``verdict``: the judgement's entry, its one-line summary and its statistical qualification."""
    return {**judgement.report_entry(), "summary": judgement.summary, "qualification": qualification}


# ----------------------------------------------------------------------------------------- output

def load_report(out_dir: str | os.PathLike) -> dict:
    """Read ``out_dir/report.json`` written by :func:`write_report`.

    Raises
    ------
    ConfigError
        The file is missing, is not JSON, or has another schema version.
    """
    path = Path(out_dir) / JSON_NAME
    try:
        report = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(str(path), "missing", "a report.json written by rapq-verify run") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ConfigError(str(path), type(exc).__name__, f"a readable JSON report ({exc})") from None
    if isinstance(report, dict) and report.get("kind") == "campaign":
        raise ConfigError(f"{path}: kind", "campaign", "a run's report (a campaign's is re-drawn by "
                                                       "rapq_verify.campaign.rerender)")
    if not isinstance(report, dict) or report.get("schema_version") != SCHEMA_VERSION:
        found = report.get("schema_version") if isinstance(report, dict) else type(report).__name__
        raise ConfigError(f"{path}: schema_version", found, f"schema version {SCHEMA_VERSION}")
    return report


def write_report(out_dir: str | os.PathLike, report: Mapping[str, Any]) -> None:
    """Write ``report.json`` and the self-contained ``report.html`` into ``out_dir`` (created if needed).

    ``report.json`` is :func:`report_json` of ``report``; ``report.html`` is
    :func:`render_html` of that JSON read back, so it shows exactly what the JSON holds.

    Both texts are produced in memory, written to temporary files in ``out_dir`` and then
    renamed with :func:`os.replace`. On any exception (including ``KeyboardInterrupt``)
    the temporary files are removed, and a file already renamed by this call is removed
    too: no partial report remains.
    """
    texts = {JSON_NAME: report_json(report)}
    texts[HTML_NAME] = render_html(json.loads(texts[JSON_NAME]))
    write_texts(out_dir, texts)


def _png(fig: Figure) -> str:
    buf = io.BytesIO()
    FigureCanvasAgg(fig)
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _esc(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return "(" + ", ".join(_fmt(v) for v in value) + ")"
    return str(value)


LABELS: Mapping[str, str] = {
    # summary
    "alpha": "risk factor α", "runs": "runs", "collisions": "runs with a collision",
    "min_clearance_m": "smallest clearance to a vehicle [m]",
    "lateral_spread_m": "mean width of the [10 %, 90 %] lateral band [m]", "replans": "replans (rpl)",
    "plans": "plans (pl and rpl)", "plans_infeasible_when_made": "plans infeasible when made (FCU Δ = +)",
    "plans_clear_of_high_risk": "plans clear of high risk (shielded)",
    "plan_deviation_median_m": "median distance of the car from its plan [m]",
    "plan_deviation_max_m": "largest distance of the car from its plan [m]",
    "max_p_collision": "largest collision probability per interval [-]", "progress_m": "progress along the lane [m]",
    # witnesses
    "type": "witness", "variant": "variant", "seed": "seed", "time_s": "time t [s]", "x_m": "x [m]",
    "y_m": "y [m]", "s_m": "progress s [m]", "d_m": "lateral offset d [m]", "yaw_rad": "heading [rad]",
    "speed_mps": "speed [m/s]", "length_m": "length [m]", "width_m": "width [m]",
    "nearest_vehicle": "nearest vehicle (index)", "p_violation": "collision probability with R_h [-]",
    "p_threshold": "threshold p_th [-]", "n_overlaps": "footprint-box overlaps", "n_risk_boxes": "boxes in R_h",
    "plan_created_s": "plan made at t [s]", "checked": "what the FCU checked", "footprint_index": "footprint sample",
    "box_index": "box of R_h", "cell": "grid cell (row, column)", "p_collision": "collision probability [-]",
    "ego_xy_m": "planned ego position (x, y) [m]", "interval": "evaluation interval",
    "interval_start_s": "interval start [s]", "interval_end_s": "interval end [s]",
    "p_collision_sum": "summed collision probability [-]", "policy": "policy",
    # certificates
    "solver": "solver", "status": "status", "residual": "Bellman residual ‖TQ − Q‖∞",
    "bound": "bound on ‖Q − Q*‖∞", "relative": "bound / ‖Q‖∞", "form": "problem form",
    "entry_relative": "largest bound / |Q(s, a)| (resolved entries)", "n_unresolved": "entries |Q| ≤ bound",
    "rounding": "operator rounding δ",
    "lower_bound": "lower bound", "iterations": "iterations", "model": "transition model",
    "plan_end": "plan ends at", "fallback_reason": "fallback reason",
    # controller
    "source": "success probabilities", "lane_change_columns": "lane change over (columns)",
    "p_straight_success": "P(straight succeeds)", "p_straight_interval": "95 % interval (straight)",
    "p_turn_success": "P(lane change succeeds)", "p_turn_interval": "95 % interval (lane change)",
    "p_turn_short": "P(lane change ends early)", "runs_per_action": "closed-loop runs per action",
    "yaw_accel_noise": "yaw acceleration noise", "max_deviation_m": "largest deviation [m]",
    # events and timings
    "label": "transition", "lane": "target lane", "rau": "RAU", "plan": "planner", "fcu": "FCU",
    "total": "whole run", "planner_total": "planner's closed loop", "baselines": "baseline policies",
    "evaluate": "evaluation", "other": "rest of the run (simulation, bookkeeping)",
    "planner_other": "rest of the planner's loop (ego motion, checks)",
}
"""Human labels of the report's keys (the raw key is kept as the cell's ``title``)."""


def _label(key: str) -> str:
    return LABELS.get(key, key.replace("_", " "))


def _table(rows: Sequence[Mapping[str, Any]], columns: list[str]) -> str:
    head = "".join(f"<th title='{_esc(c)}'>{_esc(_label(c))}</th>" for c in columns)
    body = "".join("<tr>" + "".join(f"<td>{_esc(_fmt(r.get(c, '')))}</td>" for c in columns) + "</tr>"
                   for r in rows)
    return f"<div class='scroll'><table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>"


_FIRST = ("type", "variant", "policy", "seed", "time_s", "plan_created_s", "checked")


def _kv(data: Mapping[str, Any]) -> str:
    """A two-column table of ``data``'s plain values: what, which run and when first, then the rest."""
    ordered = sorted(data.items(), key=lambda kv: _FIRST.index(kv[0]) if kv[0] in _FIRST else len(_FIRST))
    rows = "".join(f"<tr><th title='{_esc(k)}'>{_esc(_label(k))}</th><td>{_esc(_fmt(v))}</td></tr>"
                   for k, v in ordered
                   if not isinstance(v, (dict, list))
                   or (isinstance(v, list) and len(v) <= 4 and not any(isinstance(x, (dict, list)) for x in v)))
    return f"<div class='scroll'><table class='kv'>{rows}</table></div>"


_CSS = """
*{box-sizing:border-box}
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;max-width:1180px;margin:2em auto;padding:0 1em;
color:#222;line-height:1.4;overflow-wrap:anywhere}
h1{margin-bottom:.2em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
.verdict{padding:.8em 1.2em;border-radius:6px;font-size:1.2em;margin:1em 0}.verdict p{font-size:.8em;margin:.4em 0 0}
.verified{background:#e3f4e1;border:2px solid #009E73}.violated,.failed{background:#fbe3e3;border:2px solid #D55E00}
.scroll{max-width:100%;overflow-x:auto}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em}th,td{border:1px solid #ccc;padding:.2em .6em;
text-align:left;vertical-align:top;overflow-wrap:normal}thead th{background:#f0f0f0}table.kv th{background:#f7f7f7}
figure{margin:1.4em 0}figure img{max-width:100%;height:auto;border:1px solid #ddd}
figcaption{font-size:.9em;color:#444;max-width:70em}figcaption .axes{color:#777}
dl.glossary{display:grid;grid-template-columns:max-content 1fr;gap:.2em 1em;font-size:.92em}
dl.glossary dt{font-weight:bold}dl.glossary dd{margin:0}
pre{background:#f7f7f7;padding:.8em;overflow-x:auto;font-size:.8em;white-space:pre-wrap}details{margin:.6em 0}
code{background:#f3f3f3;padding:0 .2em}
"""

_GLOSSARY: tuple[tuple[str, str], ...] = (
    ("RAU", "risk assessment unit: predicts the other road users with Markov chains (Althoff et al. 2009) and "
            "gives every grid cell a safety state and the high-risk set R_h."),
    ("R_h", "the high-risk set: space-time boxes where another road user is predicted with probability above "
            "the RAU's high-risk threshold τ_p."),
    ("planner", "the risk-averse preview-based Q planner: solves the local MDP of the road ahead (value "
                "iteration on the entropic-risk Bellman equation) and returns a plan, with a certificate bounding "
                "its distance to the exact fixed point."),
    ("α", "the planner's risk factor: α = 0 is risk neutral (expected cost), α > 0 risk averse."),
    ("FCU", "feasibility check unit: checks the tracked plan (and its reach tube) against R_h over its horizon; "
            "Δ = + (infeasible) when the largest overlap probability exceeds p_th, Δ = − otherwise."),
    ("Δ", "the FCU's flag: + triggers a replan (rpl); it is not a collision, the car follows the new plan."),
    ("env / pl / rpl", "the hybrid automaton's transitions: environment update (a new prediction), plan, "
                       "replan after an infeasible FCU check."),
    ("safety states", "un unsafe (off the road, a vehicle's body), sa safe, hr high risk, lr low risk, "
                      "tg target (goal cells), cp current position of the ego."),
    ("space-time grid", "the local MDP's columns are reached one after another at the ego's speed: column c is a "
                        "stretch of road and the time c·Δt ahead at which the ego gets there."),
    ("plan ends at", "why the planned path stops: goal (a tg cell), unsafe (an un cell), exit (leaves the grid "
                     "ahead), terminal (another absorbing state) or horizon (the step limit)."),
    ("certificate", "an upper bound on ‖Q − Q*‖∞ from the Bellman residual, computed independently of the solver."),
    ("witness", "where and when the property fails (a collision, a road departure) or an FCU check is infeasible: "
                "drawn on the figures with the ego's footprint, the other vehicles at that time and the time."),
    ("Wilson interval", "the 95 % Wilson score interval of the collision rate per run from k collisions in n runs: "
                        "0 of 10 runs bounds the rate only below about 0.28."),
)


def _glossary(kind: str) -> str:
    skip = kind_named(kind).html.get("glossary_skip", frozenset())
    items = "".join(f"<dt>{_esc(t)}</dt><dd>{_esc(d)}</dd>" for t, d in _GLOSSARY if t not in skip)
    return f"<h2>Glossary</h2><dl class='glossary'>{items}</dl>"


def _qualification_html(verdict: Mapping[str, Any]) -> str:
    q = verdict.get("qualification") or {}
    rows = q.get("variants")
    if not isinstance(rows, Mapping):
        return f"<p>{_esc(q.get('method', ''))}.</p>" if q.get("method") else ""
    conf = q.get("confidence", CONFIDENCE)
    conf_text = f"{conf:.0%}" if isinstance(conf, (int, float)) else str(conf)
    parts = []
    for name, r in rows.items():
        parts.append(f"risk {_esc(name)}: {_esc(r.get('collisions'))} of {_esc(r.get('runs'))} runs collided, "
                     f"collision rate in [{_esc(_fmt(r.get('wilson_low')))}, {_esc(_fmt(r.get('wilson_high')))}]")
    return (f"<p>Statistical qualification ({_esc(conf_text)} Wilson score interval of the collision rate per "
            f"run): {'; '.join(parts)}. These runs bound the rate no tighter than this; for a tighter claim run "
            "a campaign over many seeds (<code>rapq-verify campaign</code>).</p>")


def _witness_html(report: Mapping[str, Any]) -> str:
    verdict = report["verdict"]
    witness = verdict.get("witness")
    witnesses = [w for w in report["figures"].get("witnesses", []) if isinstance(w, Mapping)]
    out = []
    if witness is not None:
        out.append("<h2>Witness of the violation</h2>" + _kv(witness))
        for key in ("ego", "p_collision"):
            if isinstance(witness.get(key), dict):
                out.append(f"<p>{_esc(_label(key))}:</p>" + _kv(witness[key]))
        if witness.get("vehicles"):
            out.append("<p>Other vehicles at that time:</p>" + _table(witness["vehicles"], ["index", "x_m", "y_m"]))
        same = [w for w in witnesses if w.get("type") == "first infeasible FCU check"
                and w.get("variant") == witness.get("variant") and w.get("seed") == witness.get("seed")]
        if same:
            out.append(f"<h3>First infeasible FCU check of the same run (risk {_esc(witness.get('variant'))}, "
                       f"seed {_esc(witness.get('seed'))})</h3>" + _fcu_html(same[0]))
        elif witness.get("variant") is not None and kind_named(report["kind"]).html.get("witness_drawn"):
            out.append("<p>The FCU found no check of this run infeasible.</p>")
    first = verdict.get("first_infeasible")
    if first is not None and not (witness is not None and first.get("variant") == witness.get("variant")
                                  and first.get("seed") == witness.get("seed")):
        out.append(f"<h2>Earliest infeasible FCU check over all runs (risk {_esc(first.get('variant'))}, seed "
                   f"{_esc(first.get('seed'))})</h2><p>An infeasible check (Δ = +) is not a violation: the plan's "
                   "tracked footprint meets R_h with a probability above p_th, so the hybrid automaton replans "
                   "(rpl) and the car follows the new plan. A probability near 1 at t = 0 means the first plan runs "
                   "into a predicted vehicle later in its horizon (the conflict time below).</p>" + _kv(first))
        if isinstance(first.get("witness"), dict):
            out.append("<p>Where the plan meets R_h:</p>" + _kv(first["witness"]))
    if witnesses:
        rows = [{"variant": w.get("variant"), "seed": w.get("seed"), "type": w.get("type"), "time_s": w.get("time_s"),
                 "x_m": (w.get("ego") or {}).get("x_m"), "y_m": (w.get("ego") or {}).get("y_m"),
                 "speed_mps": (w.get("ego") or {}).get("speed_mps"),
                 "p_violation": w.get("p_violation", "")} for w in witnesses]
        out.append(f"<details><summary>All {len(rows)} witnesses (drawn on the figures)</summary>"
                   + _table(rows, ["variant", "seed", "type", "time_s", "x_m", "y_m", "speed_mps", "p_violation"])
                   + "</details>")
    return "".join(out)


def _fcu_html(w: Mapping[str, Any]) -> str:
    text = _kv({k: v for k, v in w.items() if k not in ("variant", "seed", "ego", "vehicles", "conflict")})
    conflict = w.get("conflict")
    if isinstance(conflict, Mapping):
        text += "<p>Where the plan meets R_h:</p>" + _kv(conflict)
    return text


def _summary_html(summary: Mapping[str, Mapping[str, Any]]) -> str:
    """The summary, one row per quantity (human label) and one column per variant or policy."""
    names = list(summary)
    keys = []
    for row in summary.values():
        keys += [k for k in row if k not in keys]
    head = "<th></th>" + "".join(f"<th>{_esc(n)}</th>" for n in names)
    body = "".join(f"<tr><th title='{_esc(k)}'>{_esc(_label(k))}</th>"
                   + "".join(f"<td>{_esc(_fmt(summary[n].get(k, '')))}</td>" for n in names) + "</tr>"
                   for k in keys)
    return f"<div class='scroll'><table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>"


def render_html(report: Mapping[str, Any]) -> str:
    """The self-contained HTML report drawn from the report dict alone.

    Parameters
    ----------
    report : dict
        As returned by :func:`build_report` or :func:`load_report`.

    Returns
    -------
    str
        One HTML document: the verdict with its statistical qualification and its witness
        at the top, a glossary, the summary, every figure of :func:`draw_figures` as an
        embedded PNG image (``data:`` URI) with its title, one caption sentence and its
        axes, the certificates table, the events, the timings, seeds, package versions and
        the resolved configuration. No external resource; every string of the report is
        HTML-escaped.
    """
    kind, verdict = report["kind"], report["verdict"]
    status = str(verdict["status"])
    scenario = report.get("scenario") or {}
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
             "<meta name='viewport' content='width=device-width, initial-scale=1'>"
             f"<title>rapq-verify report: {_esc(report['name'])}</title><style>{_CSS}</style></head><body>",
             f"<h1>Verification report: {_esc(report['name'])}</h1>",
             f"<p>Scenario kind <b>{_esc(kind)}</b> &middot; scenario digest "
             f"<code>{_esc(str(scenario.get('digest', ''))[:16])}</code> &middot; rapq-verify "
             f"{_esc(report['packages'].get('rapq-verify'))} &middot; schema {_esc(report['schema_version'])}</p>",
             f"<div class='verdict {_esc(status)}'>Verdict: <b>{_esc(status.upper())}</b> &mdash; "
             f"{_esc(verdict.get('summary', ''))}<p>Property: {_esc(verdict['property'])}</p>"
             f"{_qualification_html(verdict)}</div>"]
    parts.append(_witness_html(report))
    parts.append(_glossary(kind))
    parts.append("<h2>Summary</h2>" + _summary_html(report["summary"]))
    parts.append("<h2>Figures</h2>")
    for key, title, fig, caption, axes in draw_figures(report):
        parts.append(f"<figure id='fig-{_esc(key)}'><img alt='{_esc(title)}. {_esc(caption)}' "
                     f"src='data:image/png;base64,{_png(fig)}'><figcaption><b>{_esc(title)}.</b> {_esc(caption)} "
                     f"<span class='axes'>({_esc(axes)})</span></figcaption></figure>")
    if report.get("controllers"):
        parts.append("<h2>Low-level controller in the local MDP</h2><p>What a left or right action is: a "
                     "lane change over the given number of columns, derived from the tracked, saturated vehicle; "
                     "success probabilities measured by closed-loop runs (estimates with their 95 % Wilson "
                     "intervals) or set as constants. One row per distinct model, with the number of plans "
                     "that used it.</p>")
        columns = [c for c in ("variant", "source", "lane_change_columns", "speed_mps", "p_straight_success",
                               "p_straight_interval", "p_turn_success", "p_turn_interval", "p_turn_short",
                               "runs_per_action", "yaw_accel_noise", "max_deviation_m", "plans")
                   if any(row.get(c) is not None for row in report["controllers"])]
        parts.append(_table(report["controllers"], columns))
    parts.append("<h2>Planner certificates</h2>")
    certs = report["certificates"]
    if certs:
        parts.append("<p>Per plan: the solver, its status and the a-posteriori Bellman-residual certificate "
                     "(residual ‖TQ − Q‖∞, bound on ‖Q − Q*‖∞ including the operator's rounding δ, bound "
                     "relative to ‖Q‖∞, and per entry: the largest bound / |Q(s, a)| over the entries the bound "
                     "resolves, and how many it does not, |Q| ≤ bound).</p>")
        columns = [c for c in ("variant", "seed", "time_s", "solver", "status", "residual", "bound", "relative",
                               "entry_relative", "n_unresolved", "form", "lower_bound", "iterations", "model", "plan_end", "fallback_reason")
                   if any(row.get(c) is not None for row in certs)]
        parts.append(f"<details><summary>{len(certs)} certificates</summary>{_table(certs, columns)}</details>")
    else:
        parts.append("<p>No plan was made in these results.</p>")
    parts.append("<h2>Events</h2>")
    parts.append(_events_html(report))
    parts.append("<h2>Computation time</h2><p>Wall-clock seconds; not reproducible, kept apart from the "
                 "rest of report.json under &quot;timings&quot;.</p>")
    parts.append(f"<details><summary>timings</summary><pre>"
                 f"{_esc(json.dumps(_timings_brief(report), indent=1, ensure_ascii=False))}</pre></details>")
    parts.append("<h2>Configuration, seeds, versions</h2>")
    parts.append("<p>Seeds: " + _esc(json.dumps(report["seeds"], sort_keys=True, ensure_ascii=False)) + "</p>")
    matrix_status = {m.get("participant"): m for m in (report.get("timings") or {}).get("reach_matrices") or []
                     if isinstance(m, Mapping)}
    matrices = [{**m, **{k: v for k, v in matrix_status.get(m.get("participant"), {}).items() if k != "participant"}}
                for m in report.get("reach_matrices") or [] if isinstance(m, Mapping)]
    if matrices:
        parts.append("<p>The Markov chains' transition matrices, per participant: built, loaded from the cache "
                     "(verified against both digests) or rebuilt, with the SHA-256 of their inputs and content.</p>")
        parts.append(_table(matrices, ["participant", "status", "input_digest", "content_digest", "rejected"]))
    parts.append(_kv({**report["packages"], "python": report["python"]}))
    parts.append("<details><summary>fully resolved configuration</summary><pre>"
                 f"{_esc(json.dumps(report['config'], sort_keys=True, indent=1, ensure_ascii=False))}</pre></details>")
    parts.append("</body></html>\n")
    return "".join(parts)


def _timings_brief(report: Mapping[str, Any]) -> Any:
    brief = kind_named(report["kind"]).html.get("timings")
    t = report.get("timings", {})
    return t if brief is None else brief(report)


def _events_html(report: Mapping[str, Any]) -> str:
    """The events of a report: the kind's table (``html["events"]``), else per variant and seed."""
    events = kind_named(report["kind"]).html.get("events")
    if events is not None:
        return events(report)
    out = []
    for name, runs in report["figures"]["events"].items():
        rows = [{"seed": r["seed"], **e} for r in runs for e in r["events"] if e["label"] != "env"]
        out.append(f"<details><summary>{_esc(name)}: {len(rows)} plans and replans</summary>"
                   + _table(rows, ["seed", "time_s", "label", "cause"]) + "</details>")
    return "".join(out)


# ---------------------------------------------------------------------------------------- figures

def draw_figures(report: Mapping[str, Any]) -> list[tuple[str, str, Figure, str, str]]:
    """Every figure of the report, drawn from its dict on matplotlib's Agg canvas (no pyplot state).

    Returns
    -------
    list of (key, title, Figure, caption, axes)
        ``caption`` is one sentence saying what the figure shows and how to read it;
        ``axes`` names the axis labels (with units) of every panel, ``"axes: x / y; ..."``.
    """
    makers = kind_named(report["kind"]).figures()
    out = []
    for key, maker in makers:
        fig = Figure(figsize=(11, 4.2), layout="constrained")
        made = maker(fig, report)
        if made is None:                  # nothing to draw (e.g. Example 2 without experiments)
            continue
        title, caption = made
        fig.suptitle(title, fontsize=13)
        axes = "; ".join(f"{ax.get_xlabel()} / {ax.get_ylabel()}" for ax in fig.axes
                         if ax.get_xlabel() and ax.get_ylabel())
        out.append((key, title, fig, caption, f"axes: {axes}"))
    return out


def _arr(values: Any) -> np.ndarray:
    return np.array([np.nan if v is None or isinstance(v, str) else v for v in values], dtype=float)


def _variant_label(name: str, alpha: float) -> str:
    return f"risk {name} (α = {alpha:g})"


def _colour(report: Mapping[str, Any], name: str) -> str:
    names = list(report["figures"]["paths"])
    return palette.variant_colour(names.index(name) if name in names else 0, name)


def _box(ax: Any, x: float, y: float, length: float, width: float, yaw: float = 0.0, **kw: Any) -> None:
    """A vehicle's footprint: a ``length`` x ``width`` rectangle centred at ``(x, y)``, turned by ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = length / 2.0, width / 2.0
    corners = np.array([[-dx, -dy], [dx, -dy], [dx, dy], [-dx, dy]]) @ np.array([[c, s], [-s, c]]) + [x, y]
    ax.add_patch(Polygon(corners, closed=True, **kw))


def _witness_list(report: Mapping[str, Any], variant: str | None = None) -> list[Mapping[str, Any]]:
    return [w for w in report["figures"].get("witnesses", [])
            if isinstance(w, Mapping) and (variant is None or w.get("variant") == variant)]


def _is_main(report: Mapping[str, Any], w: Mapping[str, Any]) -> bool:
    """``w`` is the verdict's witness, or the first infeasible FCU check of the verdict's run."""
    main = report["verdict"].get("witness") or report["verdict"].get("first_infeasible") or {}
    return w.get("variant") == main.get("variant") and w.get("seed") == main.get("seed")


def _draw_witnesses(ax: Any, report: Mapping[str, Any], variant: str | None, label_all: bool = False) -> None:
    """Every witness of ``variant`` (all for ``None``): the ego's footprint at its time, the other vehicles
    at that time (dotted), and the time; the verdict's run is labelled."""
    seen: set[str] = set()
    for w in _witness_list(report, variant):
        ego = w.get("ego") or {}
        collision = w.get("type") in ("collision", "road departure")
        colour = palette.WITNESS if collision else palette.FCU_WITNESS
        kind = "collision" if w.get("type") == "collision" else str(w.get("type"))
        legend = (f"{kind}: ego footprint and vehicles at that time" if collision else
                  f"{kind}: ego footprint when checked")
        _box(ax, ego["x_m"], ego["y_m"], ego["length_m"], ego["width_m"], ego.get("yaw_rad", 0.0),
             fc=colour if collision else "none", ec=colour, lw=1.6, alpha=0.75, zorder=8,
             label=legend if legend not in seen else None)
        seen.add(legend)
        main = _is_main(report, w)
        conflict = w.get("conflict")
        # the verdict's run: its traffic too, at the collision, or where the checked plan meets R_h
        traffic = (conflict.get("vehicles") if isinstance(conflict, Mapping) else w.get("vehicles")) or []
        for v in traffic if main else []:
            if v.get("length_m") is not None:
                _box(ax, v["x_m"], v["y_m"], v["length_m"], v["width_m"], fc="none", ec=colour, lw=1.0, ls=":",
                     zorder=7)
        if isinstance(conflict, Mapping) and conflict.get("ego_xy_m"):
            cx, cy = conflict["ego_xy_m"]
            _box(ax, cx, cy, ego["length_m"], ego["width_m"], fc="none", ec=colour, lw=1.0, ls="--", zorder=8)
            ax.plot([cx], [cy], marker="*", ms=11, color=colour, mec="white", zorder=9, ls="none",
                    label="FCU: the planned ego where the plan meets R_h" if "conflict" not in seen else None)
            seen.add("conflict")
        if label_all or main:
            when = f"t = {w['time_s']:.2f} s"
            if isinstance(conflict, Mapping):
                when += f" (meets R_h at {conflict['time_s']:.2f} s)"
            ax.annotate(f"{kind}, {w.get('variant')} seed {w.get('seed')}, {when}", (ego["x_m"], ego["y_m"]),
                        xytext=(6, 10 if collision else -14), textcoords="offset points", fontsize=8,
                        color=colour, zorder=10, annotation_clip=True, clip_on=True,
                        bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.8))


def _draw_road(ax: Any, road: Mapping[str, Any], alpha_cells: float = 1.0) -> None:
    g = road["grid"]
    codes = {s.value: i for i, s in enumerate(SafetyState)}
    z = np.array([[codes[s] for s in row] for row in road["safety"]])
    cmap = ListedColormap([palette.SAFETY[s.value] for s in SafetyState])
    norm = BoundaryNorm(np.arange(len(codes) + 1) - 0.5, len(codes))
    x0, y0 = g["x_min_m"], g["y_min_m"]
    x1, y1 = x0 + g["cols"] * g["cell_length_m"], y0 + g["rows"] * g["cell_width_m"]
    ax.imshow(z, origin="lower", extent=(x0, x1, y0, y1), cmap=cmap, norm=norm, aspect="auto",
              interpolation="nearest", alpha=alpha_cells)
    for c in range(g["cols"] + 1):
        ax.axvline(x0 + c * g["cell_length_m"], color="0.75", lw=0.3)
    for r in range(g["rows"] + 1):
        ax.axhline(y0 + r * g["cell_width_m"], color="0.75", lw=0.3)
    for v in road["vehicles"]:
        _box(ax, v["x_m"], v["y_m"], v["length_m"], v["width_m"], fill=False, ec="black", lw=1.5)
    e = road["ego"]
    _box(ax, e["x_m"], e["y_m"], e["length_m"], e["width_m"], fc=palette.EGO, ec="black", lw=1.0, alpha=0.85)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)


def _timeline(ax: Any, rows: list[tuple[str, list[Mapping[str, Any]]]]) -> None:
    for label, (marker, size, text) in _EVENT_STYLE.items():
        first = True
        for y, (_, events) in enumerate(rows):
            t = [e["time_s"] for e in events if e["label"] == label]
            if t:
                ax.plot(t, [y] * len(t), ls="none", marker=marker, color=palette.EVENT[label], ms=size,
                        label=text if first else None)
                first = False
    ax.set_yticks(range(len(rows)), [name for name, _ in rows], fontsize=8)
    ax.set_ylim(-0.7, len(rows) - 0.3)
    ax.invert_yaxis()
    ax.grid(axis="x", alpha=0.3)
    ax.set_xlabel("time t [s]")


def _stacked(ax: Any, groups: Mapping[str, Mapping[str, float]], segments: tuple[str, ...], xlabel: str) -> None:
    """One horizontal bar per group, its segments stacked so that the bar's length is the group's ``total``."""
    names = list(groups)
    for i, name in enumerate(names):
        left = 0.0
        for seg in segments:
            v = max(0.0, float(groups[name].get(seg, 0.0)))
            ax.barh(i, v, left=left, color=palette.MODULE.get(seg, "0.6"), ec="white", lw=0.5,
                    label=_label(seg) if i == 0 else None)
            if v > 0.08 * max(float(g.get("total", 0.0)) for g in groups.values()):
                ax.text(left + v / 2, i, f"{v * 1e3:.0f} ms", ha="center", va="center", fontsize=8)
            left += v
        ax.text(left, i, f"  whole run {float(groups[name].get('total', left)) * 1e3:.0f} ms", va="center",
                fontsize=8)
    ax.set_yticks(range(len(names)), names)
    ax.invert_yaxis()
    ax.set_xlabel(xlabel)
    ax.set_ylabel("module")
    ax.margins(x=0.2)
    ax.grid(axis="x", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))


