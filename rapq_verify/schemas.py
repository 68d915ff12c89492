"""Schemas of everything rapq-verify reads back: run records, campaign.json, report.json, timings.json.

A file written by an earlier command may have been cut short, edited or crafted. Before
any of it is used it passes two checks:

* :func:`read_json`: the file is at most :data:`MAX_FILE_BYTES`, UTF-8 JSON without
  ``NaN`` or ``Infinity`` literals, nested at most :data:`MAX_DEPTH` levels, with arrays of
  at most :data:`MAX_ITEMS` items and strings of at most :data:`MAX_STRING` characters;
* a schema for its kind (types, shapes, ranges): :func:`record_problem` for a campaign's
  run record (a record that fails is rerun, as an unreadable one is),
  :func:`check_manifest`, :func:`check_run_report`, :func:`check_campaign_report` and
  :func:`check_timings`.

Every failure is a :class:`SchemaError` (a :class:`~rapq_verify.errors.ConfigError`)
whose one-line message names the file and the dotted key.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Callable, Mapping

from .errors import ConfigError, Text

__all__ = ["SchemaError", "read_json", "record_problem", "fields_problem", "highway_record_problem",
           "overtaking_record_problem", "check_grid_figures", "HIGHWAY_RECORD", "OVERTAKING_RECORD", "check_manifest", "check_run_report",
           "check_campaign_report", "check_timings", "MAX_DEPTH", "MAX_ITEMS", "MAX_STRING", "MAX_FILE_BYTES"]

MAX_DEPTH = 40
MAX_ITEMS = 2_000_000
MAX_STRING = 1_000_000
MAX_FILE_BYTES = 512 * 1024 ** 2
_STATUSES = ("verified", "violated", "failed")
_NONFINITE = ("inf", "-inf", "nan")      # how canonical JSON writes non-finite floats
_COUNT_MAX = 10 ** 9


class SchemaError(ConfigError):
    """A file read back does not have the shape rapq-verify wrote (``FILE: key = value: expected ...``)."""

    def __init__(self, file: str, field: str, value: object, expected: str) -> None:
        super().__init__(field, value, expected)
        self.file = file
        self.args = (f"{file}: {self.args[0]}",)


def _reject_constant(name: str) -> float:
    raise ValueError(f"the non-JSON literal {name}")


def read_json(path: str | os.PathLike, what: str) -> Any:
    """The JSON document of the file at ``path`` (``what`` says what it should be), bounded.

    Raises
    ------
    SchemaError
        The file is missing, unreadable, too large, not UTF-8 JSON, or too deep or wide.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise SchemaError(str(path), "file", Text(f"{size} bytes"), f"{what} of at most {MAX_FILE_BYTES} bytes")
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise SchemaError(str(path), "file", Text("(missing)"), what) from None
    except UnicodeDecodeError:
        raise SchemaError(str(path), "file", Text("not UTF-8"), f"{what} (UTF-8 JSON)") from None
    except OSError as err:
        raise SchemaError(str(path), "file", Text(err.strerror or type(err).__name__), f"a readable {what}") from None
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except RecursionError:
        raise SchemaError(str(path), "(document)", Text("nested too deeply to parse"), what) from None
    except ValueError as err:      # json.JSONDecodeError included
        raise SchemaError(str(path), "(document)", Text(" ".join(str(err).split())[:120]), f"{what} (JSON)") from None
    _bounded(str(path), data, "", 0)
    return data


def _bounded(file: str, node: Any, key: str, depth: int) -> None:
    """Depth, widths and string lengths of a parsed document (iterative below the top levels)."""
    stack = [(node, key, depth)]
    while stack:
        node, key, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise SchemaError(file, key or "(document)", Text("nested deeper"), f"at most {MAX_DEPTH} levels of nesting")
        if isinstance(node, dict):
            if len(node) > MAX_ITEMS:
                raise SchemaError(file, key or "(document)", Text(f"{len(node)} keys"), f"at most {MAX_ITEMS} keys")
            stack.extend((v, f"{key}.{k}" if key else str(k), depth + 1) for k, v in node.items())
        elif isinstance(node, list):
            if len(node) > MAX_ITEMS:
                raise SchemaError(file, key or "(document)", Text(f"{len(node)} items"), f"at most {MAX_ITEMS} items")
            stack.extend((v, f"{key}[{i}]", depth + 1) for i, v in enumerate(node))
        elif isinstance(node, str) and len(node) > MAX_STRING:
            raise SchemaError(file, key, Text(f"{len(node)} characters"), f"a string of at most {MAX_STRING} characters")


# --- value checks -------------------------------------------------------------------------

def _is_int(v: Any, lo: int = 0, hi: int = _COUNT_MAX) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi


def _is_number(v: Any, nonfinite: bool = True) -> bool:
    if isinstance(v, bool):
        return False
    if isinstance(v, (int, float)):
        return math.isfinite(v)
    return nonfinite and v in _NONFINITE


def _opt(check: Callable[[Any], bool]) -> Callable[[Any], bool]:
    return lambda v: v is None or check(v)


def _numbers(v: Any) -> bool:
    return isinstance(v, list) and all(_is_number(x) for x in v)


def _str_counts(v: Any) -> bool:
    return isinstance(v, dict) and all(isinstance(k, str) and _is_int(n) for k, n in v.items())


_COUNT = _is_int
_NUMBER = _is_number
_BASE = {"record_version": lambda v: _is_int(v, 1, 1000), "index": _COUNT, "key": lambda v: isinstance(v, str),
         "variant": _COUNT, "seed": lambda v: _is_int(v, 0, 2 ** 63 - 1),
         "versions": lambda v: isinstance(v, dict) and all(isinstance(x, (str, type(None))) for x in v.values()),
         "status": lambda v: v in _STATUSES, "summary": lambda v: isinstance(v, str),
         "witness": lambda v: v is None or isinstance(v, dict), "programs_built": _COUNT,
         "timings_s": lambda v: isinstance(v, dict) and all(isinstance(k, str) and _is_number(x, False) and x >= 0
                                                             for k, x in v.items())}
HIGHWAY_RECORD = {"collided": lambda v: isinstance(v, bool), "first_collision_s": _opt(_NUMBER),
            "first_off_road_s": _opt(_NUMBER), "min_clearance_m": _NUMBER, "n_plans": _COUNT, "n_replans": _COUNT,
            "n_fcu_checks": _COUNT, "n_infeasible": _COUNT, "first_infeasible_s": _opt(_NUMBER),
            "max_certificate_relative": _opt(_NUMBER), "solvers": _str_counts, "fallbacks": _COUNT,
            "progress_m": _NUMBER, "final_speed_mps": _NUMBER, "n_infeasible_at_creation": _COUNT,
            "n_clear_of_high_risk": _COUNT, "plan_s": _numbers,
            "lane_change_columns": lambda v: isinstance(v, list) and all(_is_int(x) for x in v),
            "tracking_deviation_m": _numbers, "time_s": _numbers, "y_m": _numbers}
OVERTAKING_RECORD = {"n_plans": _COUNT, "n_replans": _COUNT, "first_lane_change_s": _opt(_NUMBER),
               "max_certificate_relative": _opt(_NUMBER), "solvers": _str_counts, "fallbacks": _COUNT,
               "reach_matrices_built": _COUNT,
               **{f"max_p_collision{s}": _NUMBER for s in ("", "_always_overtake", "_never_overtake")},
               **{f"progress{s}_m": _NUMBER for s in ("", "_always_overtake", "_never_overtake")}}


def record_problem(record: Any, kind: str, expected: Mapping[str, Any]) -> str | None:
    """Why ``record`` is not a valid run record of a ``kind`` scenario whose identity is ``expected``
    (``record_version``, ``key``, ``index``, ``variant``, ``seed``), or None when it is one.

    A finished run's record carries every field of its kind with its type and range
    (the kind's :attr:`~rapq_verify.kinds.CampaignPart.check_record`); a failed run's
    carries the identity, its summary and the error.
    """
    from .kinds import kind_named

    if not isinstance(record, dict):
        return f"not a JSON object ({type(record).__name__})"
    for name, value in expected.items():
        if record.get(name, _ABSENT) != value:
            return f"{name} = {record.get(name, '(missing)')!r}, expected {value!r}"
    problem = fields_problem(record, _BASE)
    failed_before_running = record.get("status") == "failed" and "n_plans" not in record
    if problem is None and not failed_before_running:
        problem = kind_named(kind).campaign.check_record(record)
    return problem


def fields_problem(record: Mapping[str, Any], fields: Mapping[str, Callable[[Any], bool]]) -> str | None:
    """Why ``record`` lacks one of ``fields`` or has it of the wrong type or range, or None.

    Parameters
    ----------
    record : Mapping
        A campaign's run record read back.
    fields : Mapping of str to callable
        Each field's check (``check(value) -> bool``).
    """
    for name, check in fields.items():
        if name not in record:
            return f"{name} is missing"
        try:
            ok = check(record[name])
        except (TypeError, ValueError):
            ok = False
        if not ok:
            return f"{name} = {_short(record[name])} has the wrong type or range"
    return None


def highway_record_problem(record: Mapping[str, Any]) -> str | None:
    """Why a finished highway run's record is not one (fields, and arrays one per plan and per time).

    Parameters
    ----------
    record : Mapping
        A campaign's run record read back.
    """
    problem = fields_problem(record, HIGHWAY_RECORD)
    if problem is not None:
        return problem
    if len(record["plan_s"]) != record["n_plans"] or len(record["lane_change_columns"]) != record["n_plans"]:
        return "plan_s and lane_change_columns do not have one entry per plan (n_plans)"
    if len(record["y_m"]) != len(record["time_s"]) or len(record["tracking_deviation_m"]) != len(record["time_s"]):
        return "y_m and tracking_deviation_m do not have one entry per time (time_s)"
    if record["n_infeasible"] > record["n_fcu_checks"]:
        return "n_infeasible exceeds n_fcu_checks"
    return None


def overtaking_record_problem(record: Mapping[str, Any]) -> str | None:
    """Why a finished overtaking run's record is not one (its fields' types and ranges).

    Parameters
    ----------
    record : Mapping
        A campaign's run record read back.
    """
    return fields_problem(record, OVERTAKING_RECORD)


class _Absent:
    def __repr__(self) -> str:
        return "(missing)"


_ABSENT = _Absent()


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


# --- documents ----------------------------------------------------------------------------

class _Doc:
    """Checks of one document, every failure naming ``file`` and the dotted key."""

    def __init__(self, file: str, data: Any) -> None:
        self.file, self.data = file, data

    def fail(self, key: str, value: Any, expected: str) -> None:
        raise SchemaError(self.file, key or "(document)", Text(_short(value)), expected)

    def get(self, key: str) -> Any:
        node = self.data
        for step in key.split("."):
            if not isinstance(node, dict) or step not in node:
                self.fail(key, _ABSENT, "a value (the key is required)")
            node = node[step]
        return node

    def need(self, key: str, check: Callable[[Any], bool], expected: str) -> Any:
        value = self.get(key)
        try:
            ok = check(value)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            self.fail(key, value, expected)
        return value


def _object(v: Any) -> bool:
    return isinstance(v, dict)


def _text(v: Any) -> bool:
    return isinstance(v, str)


def check_manifest(file: str, data: Any) -> dict:
    """``campaign.json`` (the manifest :class:`~rapq_verify.campaign.store.RunStore` writes)."""
    doc = _Doc(file, data)
    if not isinstance(data, dict):
        doc.fail("", Text(type(data).__name__), "a JSON object (a campaign manifest)")
    doc.need("manifest_version", lambda v: _is_int(v, 1, 1000), "an integer manifest version")
    doc.need("rapq_verify", _text, "the package version (a string)")
    doc.need("versions", lambda v: isinstance(v, dict) and all(isinstance(x, (str, type(None))) for x in v.values()),
             "an object of package versions")
    doc.need("digest", lambda v: isinstance(v, str) and len(v) == 16, "a 16-character digest")
    doc.need("n_runs", lambda v: _is_int(v, 1), "a number of runs >= 1")
    doc.need("file", _text, "the campaign file (a string)")
    _campaign_mapping(doc, "campaign")
    return data


def _campaign_mapping(doc: _Doc, at: str, source: str = "source") -> None:
    doc.need(at, _object, "the resolved campaign (an object)")
    for key in ("name", "description", source):
        doc.need(f"{at}.{key}", _text, "a string")
    doc.need(f"{at}.first_seed", lambda v: _is_int(v, 0, 2 ** 63 - 1), "an integer seed >= 0")
    doc.need(f"{at}.seeds", lambda v: _is_int(v, 1), "an integer number of seeds >= 1")
    doc.need(f"{at}.confidence", lambda v: _is_number(v, False) and 0 < v < 1, "a confidence level in (0, 1)")
    doc.need(f"{at}.sweep", lambda v: isinstance(v, dict) and all(isinstance(x, list) and x for x in v.values()),
             "an object of key: [values]")
    doc.need(f"{at}.scenario", _object, "the base scenario (an object)")
    doc.need(f"{at}.variants", lambda v: isinstance(v, list) and len(v) > 0 and all(
        isinstance(x, dict) and _is_int(x.get("index")) and isinstance(x.get("label"), str)
        and isinstance(x.get("overrides"), dict) for x in v), "a non-empty array of {index, label, overrides}")


def _run_kinds() -> list[str]:
    from .kinds import kinds

    return list(kinds())


def check_run_report(file: str, data: Any) -> dict:
    """A run's ``report.json`` (:func:`rapq_verify.report.build_report`) before it is re-rendered.

    The road figure's grid is bounded as a scenario file's is, and its safety map must
    have the grid's shape, so a crafted ``grid.cols = 1e9`` is refused, not drawn.
    """
    doc = _Doc(file, data)
    if not isinstance(data, dict):
        doc.fail("", Text(type(data).__name__), "a JSON object (a run's report)")
    from .kinds import kind_named

    kind = doc.need("kind", lambda v: v in _run_kinds(), f"one of {_run_kinds()}")
    doc.need("name", _text, "the scenario's name (a string)")
    doc.need("python", _text, "a string")
    doc.need("packages", lambda v: isinstance(v, dict) and all(isinstance(x, (str, type(None))) for x in v.values()),
             "an object of package versions")
    doc.need("verdict", _object, "an object")
    doc.need("verdict.status", lambda v: v in _STATUSES, f"one of {list(_STATUSES)}")
    doc.need("verdict.property", _text, "a string")
    doc.need("verdict.witness", lambda v: v is None or isinstance(v, dict), "an object or null")
    for key in ("summary", "timings", "figures", "config", "seeds"):
        doc.need(key, _object, "an object")
    doc.need("certificates", lambda v: isinstance(v, list) and all(isinstance(x, dict) for x in v),
             "an array of objects")
    doc.need("seeds", lambda v: all(isinstance(s, list) and all(_is_int(x, 0, 2 ** 63 - 1) for x in s)
                                    for s in v.values()), "an object of arrays of seeds")
    kind_named(kind).check_report(doc)
    return data


#: The largest grid a run's report may draw (rows x cols, as a scenario file's ranges allow).
MAX_GRID_CELLS = 1_000_000


def check_grid_figures(doc: Any) -> None:
    """The figures of a report drawn on a road grid (``figures.road.grid`` and its safety map), bounded.

    Parameters
    ----------
    doc : object
        The document's checker (``need(key, check, expected)``, ``fail(key, value, expected)``).
    """
    rows = doc.need("figures.road.grid.rows", lambda v: _is_int(v, 1, 1000), "an integer in [1, 1000]")
    cols = doc.need("figures.road.grid.cols", lambda v: _is_int(v, 1, 10_000), "an integer in [1, 10000]")
    if rows * cols > MAX_GRID_CELLS:
        doc.fail("figures.road.grid", Text(f"{rows} x {cols}"), f"at most {MAX_GRID_CELLS} cells")
    for key in ("cell_length_m", "cell_width_m"):
        doc.need(f"figures.road.grid.{key}", lambda v: _is_number(v, False) and 0.1 <= v <= 100.0,
                 "a cell size in [0.1, 100] m")
    for key in ("x_min_m", "y_min_m"):
        doc.need(f"figures.road.grid.{key}", lambda v: _is_number(v, False) and abs(v) <= 1e4,
                 "a position in [-1e4, 1e4] m")
    doc.need("figures.road.safety", lambda v: isinstance(v, list) and len(v) == rows and all(
        isinstance(row, list) and len(row) == cols and all(isinstance(c, str) for c in row) for row in v),
        f"a {rows} x {cols} array of safety states (figures.road.grid)")
    for key in ("collision_probability", "events", "paths"):
        doc.need(f"figures.{key}", _object, "an object")


def check_campaign_report(file: str, data: Any) -> dict:
    """A campaign's ``report.json`` (:func:`rapq_verify.campaign.aggregate.aggregate`) before re-rendering."""
    doc = _Doc(file, data)
    if not isinstance(data, dict):
        doc.fail("", Text(type(data).__name__), "a JSON object (a campaign's report)")
    doc.need("kind", lambda v: v == "campaign", "'campaign'")
    doc.need("scenario_kind", lambda v: v in _run_kinds(), f"one of {_run_kinds()}")
    doc.need("digest", _text, "a string")
    n_runs = doc.need("n_runs", lambda v: _is_int(v, 1), "a number of runs >= 1")
    _campaign_mapping(doc, "campaign", "file")
    seeds, first = doc.get("campaign.seeds"), doc.get("campaign.first_seed")
    variants = doc.need("variants", lambda v: isinstance(v, list) and len(v) > 0 and all(isinstance(x, dict) for x in v),
                        "a non-empty array of objects")
    doc.need("n_runs", lambda v: v == seeds * len(variants), f"campaign.seeds x variants = {seeds * len(variants)}")
    doc.need("overall", _object, "an object")
    doc.need("overall.n_runs", lambda v: v == n_runs, f"n_runs = {n_runs}")
    doc.need("overall.counts", lambda v: isinstance(v, dict) and set(v) == set(_STATUSES)
             and all(_is_int(x) for x in v.values()) and sum(v.values()) == n_runs,
             f"counts of {list(_STATUSES)} adding up to n_runs = {n_runs}")
    doc.need("verdict", _object, "an object")
    doc.need("verdict.code", lambda v: v in (0, 1, 2), "0, 1 or 2")
    doc.need("verdict.summary", _text, "a string")
    doc.need("not_verified", lambda v: isinstance(v, list), "an array")
    for i, row in enumerate(variants):
        if not (isinstance(row.get("label"), str) and isinstance(row.get("counts"), dict)
                and all(_is_int(x, 0, seeds) for x in row["counts"].values())):
            doc.fail(f"variants[{i}]", row, f"a variant with a label and counts of at most campaign.seeds = {seeds}")
    if not _is_int(first, 0, 2 ** 63 - 1 - seeds):
        doc.fail("campaign.first_seed", first, "a first seed such that every seed fits in 63 bits")
    return data


def check_timings(file: str, data: Any) -> dict:
    """A campaign's ``timings.json`` (:func:`rapq_verify.campaign.aggregate.timing_summary`)."""
    doc = _Doc(file, data)
    if not isinstance(data, dict):
        doc.fail("", Text(type(data).__name__), "a JSON object (a campaign's timings)")
    doc.need("backend", lambda v: v in ("serial", "pool", "dask"), "'serial', 'pool' or 'dask'")
    doc.need("wall_s", lambda v: _is_number(v, False) and v >= 0, "a duration >= 0 s")
    for key in ("runs_executed", "runs_skipped", "workers"):
        doc.need(key, _is_int, "an integer >= 0")
    doc.need("run_s", lambda v: isinstance(v, dict) and all(
        isinstance(q, dict) and all(_is_number(x, False) for x in q.values()) for q in v.values()),
        "an object of quantile objects (numbers)")
    return data
