"""Campaigns: verify the planner over many scenario variants and seeds, locally or on Dask.

``rapq-verify campaign FILE.toml --out DIR`` (or :func:`run_campaign`) expands the campaign
file (:mod:`.spec`) into runs, executes the pending ones on a backend (:mod:`.backends`:
``serial``, a local process ``pool`` over all cores by default, or ``dask`` with
``--scheduler tcp://HOST:PORT``), stores each finished run's record at once, atomically
(:mod:`.store`), and aggregates them (:mod:`.aggregate`) into ``report.json``,
``report.html``, ``runs.csv`` and ``timings.json``.

* **Deterministic**: a run's record depends only on its scenario and seed, and the
  aggregates are computed from the records in index order; the same campaign gives a
  byte-identical ``report.json`` serially, on the pool and on Dask (timings live in
  ``timings.json``).
* **Resumable**: rerunning an interrupted campaign (Ctrl-C, SIGTERM, SIGKILL, a lost
  machine) with the same ``--out`` loads the finished runs and executes only the rest.
* **Shared artefacts**: the planner's compiled convex programs are built once by the
  coordinator and shipped to every worker once (:mod:`.runs`).
"""

from __future__ import annotations

import csv
import io
import json
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from .._atomic import write_texts
from .._json import canonical_json
from ..errors import ConfigError, VerifyError
from ..kinds import kind_named
from .aggregate import SCHEMA_VERSION, aggregate, timing_summary, wilson_interval
from .backends import BACKENDS, Backend, connect, default_workers, run_dask, run_pool, run_serial
from ..schemas import SchemaError, check_campaign_report, check_manifest, check_timings, read_json, record_problem
from .runs import RECORD_VERSION, SharedArtefacts, execute, prepare_artefacts, task_result
from .spec import CampaignError, CampaignSpec, RunTask, Variant, load_campaign, parse_campaign, spec_from_mapping
from .store import MANIFEST, RUNS_DIR, RunStore

__all__ = ["CampaignSpec", "CampaignError", "Variant", "RunTask", "load_campaign", "parse_campaign", "run_campaign",
           "CampaignOutcome", "aggregate", "wilson_interval", "execute", "SharedArtefacts", "BACKENDS",
           "default_workers", "runs_table", "rerender", "OUTPUTS", "WorkerError", "Replay", "replay"]

OUTPUTS = ("report.json", "report.html", "runs.csv", "timings.json")
#: How long to wait for a Dask scheduler to answer.
CONNECT_TIMEOUT_S = 30.0


@dataclass(frozen=True, slots=True)
class CampaignOutcome:
    """What :func:`run_campaign` did.

    Attributes
    ----------
    report, timings : dict
        The contents of ``report.json`` and ``timings.json``.
    executed, skipped : int
        Runs executed by this call, and finished runs loaded from an earlier one.
    out : Path
    """

    report: dict
    timings: dict
    executed: int
    skipped: int
    out: Path

    @property
    def code(self) -> int:
        """The exit code: 0 verified, 1 violated, 2 failed."""
        return int(self.report["verdict"]["code"])


def run_campaign(spec: CampaignSpec, out: str | Path, *, backend: Backend = "pool", workers: int | None = None,
                 scheduler: str | None = None, share_artefacts: bool = True,
                 on_start: Callable[[int, int], None] = lambda pending, skipped: None,
                 on_record: Callable[[Mapping[str, Any]], None] = lambda record: None,
                 connect_timeout_s: float | None = None) -> CampaignOutcome:
    """Run (or resume) ``spec`` in the directory ``out``; see the module docstring.

    Parameters
    ----------
    backend : {"serial", "pool", "dask"}
    workers : int or None
        Processes of the pool (default :func:`default_workers` of the pending runs: serial for
        a campaign too small to repay a pool's start, up to all cores); ignored otherwise.
    scheduler : str or None
        The Dask scheduler's address (``tcp://HOST:PORT``), required for ``"dask"``.
    share_artefacts : bool
        Build the shared artefacts once here and ship them (default); ``False`` lets
        every worker build its own (for comparison).
    on_start(pending, skipped), on_record(record)
        Called once before the runs and after each run is stored.
    connect_timeout_s : float or None
        How long the Dask scheduler may take to answer, handshake included (default
        :data:`CONNECT_TIMEOUT_S`).

    Raises
    ------
    ConfigError
        A bad backend, worker count or scheduler; ``out`` holding another campaign.
    WorkerError
        The backend lost a run (a worker died); the runs finished before it are stored.
    KeyboardInterrupt
        Interrupted: every run finished before it is stored; nothing else is written.
    """
    if backend not in BACKENDS:
        raise ConfigError("backend", backend, f"one of {list(BACKENDS)}")
    if backend == "dask" and not scheduler:
        raise ConfigError("scheduler", scheduler, "a Dask scheduler address tcp://HOST:PORT for backend 'dask'")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ConfigError("workers", workers, "an integer number of processes >= 1")
    timeout_s = CONNECT_TIMEOUT_S if connect_timeout_s is None else connect_timeout_s
    # before anything is written; backend "dask" has a scheduler (checked above)
    client = connect(scheduler, timeout_s) if backend == "dask" and scheduler else None
    try:
        with RunStore(out, spec) as store:
            return _run(spec, store, backend, workers, client, scheduler, share_artefacts, on_start, on_record)
    finally:
        if client is not None:
            client.close()


class WorkerError(VerifyError, RuntimeError):
    """A backend lost a run (a worker process died, a Dask worker was lost, ...): rerun to resume."""


def _run(spec: CampaignSpec, store: RunStore, backend: Backend, workers: int | None, client: Any, scheduler: str | None,
         share_artefacts: bool, on_start: Callable[[int, int], None],
         on_record: Callable[[Mapping[str, Any]], None]) -> CampaignOutcome:
    done = store.open()
    pending = store.pending(done)             # made lazily: a million runs are never all in memory
    n_pending = store.n_pending(done)
    skipped = len(done)
    if workers is None:
        workers = default_workers(n_pending)
    if backend == "pool" and workers == 1:
        backend = "serial"                     # a pool of one only adds its start-up
    on_start(n_pending, skipped)
    t0 = time.perf_counter()
    token = uuid.uuid4().hex
    artefacts = prepare_artefacts(spec.variants, token) if share_artefacts and n_pending else None
    if backend == "serial" or not n_pending:
        stream = run_serial(pending, artefacts)
    elif backend == "pool":
        stream = run_pool(pending, artefacts, workers)
    else:
        stream = run_dask(tuple(pending), artefacts, client, token)
    executed = 0
    try:
        for record in stream:
            store.put(record)
            done[record["key"]] = record
            executed += 1
            on_record(record)
    except VerifyError:
        raise
    except Exception as err:
        raise WorkerError(f"the {backend} backend failed ({type(err).__name__}: {' '.join(str(err).split())}); "
                          f"{len(done)} of {spec.n_runs} runs are stored in {store.runs_dir}: rerun the same "
                          "command to resume") from err
    wall = time.perf_counter() - t0
    records = sorted(done.values(), key=lambda r: r["index"])
    report = json.loads(canonical_json(aggregate(spec, records)))
    timings = timing_summary(
        records, backend=backend, workers=workers if backend == "pool" else 1 if backend == "serial" else 0,
        wall_s=wall, executed=executed, skipped=skipped,
        n_programs_shared=artefacts.n_programs if artefacts is not None else 0)
    timings.update(campaign_file=spec.source, out=str(store.out), unreadable_records_rerun=store.unreadable,
                   temporaries_removed=store.removed_temporaries)
    if backend == "dask":
        timings["scheduler"] = scheduler
    timings = json.loads(canonical_json(timings))   # drawn from what timings.json holds, as a re-render is
    from .html import render_campaign_html     # matplotlib loads only for the report

    texts = {"report.json": canonical_json(report), "timings.json": canonical_json(timings),
             "runs.csv": runs_table(spec, records), "report.html": render_campaign_html(report, timings)}
    write_texts(store.out, texts)              # all four or none: a failed rewrite keeps the previous ones
    return CampaignOutcome(report, timings, executed, skipped, store.out)


def rerender(out: str | Path) -> Path:
    """Re-draw ``out/report.html`` from ``out/report.json`` and ``out/timings.json`` (``rapq-verify report DIR``).

    Raises
    ------
    ConfigError
        Either file is missing or unreadable, or ``report.json`` is not a campaign's.
    """
    out = Path(out)
    for name in ("report.json", "timings.json"):
        if not (out / name).exists():
            raise ConfigError(str(out / name), "missing", "the file a finished campaign writes")
    report = check_campaign_report(str(out / "report.json"), read_json(out / "report.json", "a campaign's report.json"))
    if report.get("schema_version") != SCHEMA_VERSION:
        raise ConfigError(str(out / "report.json"), "schema_version", f"a campaign report of schema {SCHEMA_VERSION}")
    timings = check_timings(str(out / "timings.json"), read_json(out / "timings.json", "a campaign's timings.json"))
    data = {"report.json": report, "timings.json": timings}
    from .html import render_campaign_html

    write_texts(out, {"report.html": render_campaign_html(report, data["timings.json"])})
    return out / "report.html"


@dataclass(frozen=True, slots=True)
class Replay:
    """One run of a finished (or interrupted) campaign, run again (``rapq-verify replay``).

    ``scenario`` is the run's scenario (its variant's, with the run's seed and one run),
    ``result`` the fresh result, ``stored`` the campaign's record of the run (``None`` when
    the campaign has not run it yet).
    """

    task: RunTask
    label: str
    scenario: Any
    result: Any
    stored: Mapping[str, Any] | None


def replay(out: str | Path, run: str) -> Replay:
    """Run again the run ``run`` (its key ``00042-1a2b3c4d5e6f``, or its index ``42``) of the campaign in ``out``.

    The campaign is rebuilt from ``out/campaign.json`` (the resolved campaign: base
    scenario, sweep, seeds) and the run's key is recomputed from it, so the replayed run
    is the stored one's scenario and seed exactly.

    Raises
    ------
    ConfigError
        ``out`` holds no readable campaign, or ``run`` names none of its runs.
    """
    out = Path(out)
    path = out / MANIFEST
    if not path.exists():
        raise ConfigError(str(out), "campaign", f"a campaign directory (the --out of 'rapq-verify campaign'; "
                                                f"{path} is missing)")
    manifest = check_manifest(str(path), read_json(path, "a campaign manifest (campaign.json)"))
    spec = spec_from_mapping(manifest["campaign"], str(path))
    text = str(run).strip()
    task = spec.task(int(text)) if text.isdigit() and len(text) < 19 else spec.task_of_key(text)
    if task is None:
        first = spec.task(0)
        raise ConfigError("run", text, f"the key or index of a run of {path} (0..{spec.n_runs - 1}, "
                                       f"e.g. {first.key if first else '00000-...'}; runs.csv lists them)")
    stored_path = out / RUNS_DIR / f"{task.key}.json"
    try:
        stored = read_json(stored_path, "a run record")
    except SchemaError:
        stored = None
    expected = {"record_version": RECORD_VERSION, **{k: getattr(task, k) for k in ("key", "index", "variant", "seed")}}
    if record_problem(stored, spec.scenario.kind, expected) is not None:
        stored = None
    result, _built = task_result(task)
    label = spec.variants[task.variant].label
    scenario = task.scenario_file().with_overrides(seed=task.seed, runs=1)
    return Replay(task, label, scenario, result, stored)


_HEAD = ("index", "key", "variant", "label", "seed")

def runs_table(spec: CampaignSpec, records: Sequence[Mapping[str, Any]]) -> str:
    """``runs.csv``: one row per run, its sweep values as columns ``sweep:KEY``, then its outcomes."""
    variants = {v.index: v for v in spec.variants}
    sweep_keys = [key for key, _ in spec.sweep]
    outcomes = kind_named(spec.scenario.kind).campaign.outcomes
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(list(_HEAD) + [f"sweep:{k}" for k in sweep_keys] + list(outcomes))
    for r in records:
        variant = variants[r["variant"]]
        values = dict(variant.overrides)
        row = {**r, "label": variant.label, "wall_s": (r.get("timings_s") or {}).get("wall")}
        sweep = [json.dumps(values[k]) if isinstance(values[k], (list, dict)) else values[k] for k in sweep_keys]
        writer.writerow([_cell(row.get(c)) for c in _HEAD] + [_cell(v) for v in sweep]
                        + [_cell(row.get(c)) for c in outcomes])
    return buf.getvalue()


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return value
