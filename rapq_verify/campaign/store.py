"""A campaign's directory: its manifest and one result file per finished run.

Layout of ``OUT``::

    campaign.json        the manifest: the resolved campaign, its digest, the package versions
    .lock                held by the running coordinator
    runs/KEY.json        one record per finished run (written atomically as it arrives)
    report.json          aggregates (deterministic: no timings)       \\
    report.html          the campaign report                           | written together at the end,
    runs.csv             one row per run                               | all or none
    timings.json         wall-clock distributions and the backend     /

A run is finished exactly when its file exists: files are renamed into place complete
(:mod:`rapq_verify._atomic`), so a campaign killed at any instant, even by SIGKILL, leaves
finished runs and at most temporary files, which the next start removes. Restarting the
same campaign in the same directory loads the finished runs and executes only the rest;
another campaign (a different digest), another version of the package or of the
numerical packages, a directory that holds something else, or a second coordinator
running at the same time is refused rather than mixed in.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path
from typing import Any, Iterator, Mapping

from .. import __version__
from .._atomic import remove_temporaries, write_texts
from .._json import canonical_json
from ..errors import ConfigError
from ..schemas import SchemaError, check_manifest, read_json, record_problem
from .runs import RECORD_VERSION, package_versions
from .spec import CampaignSpec, RunTask

__all__ = ["RunStore", "MANIFEST", "RUNS_DIR", "LOCK"]

MANIFEST = "campaign.json"
RUNS_DIR = "runs"
MANIFEST_VERSION = 1
LOCK = ".lock"


class RunStore:
    """The result files of ``spec``'s runs in ``out``: :meth:`open` it (and :meth:`close`, or use ``with``).

    While open, the directory itself is locked (:func:`fcntl.flock` on its own descriptor,
    which no one can unlink or replace by a symbolic link; ``out/.lock`` is only a marker
    naming the holder, never opened for locking): a second coordinator on the same
    directory is refused instead of racing the first. A record is trusted only when it passes
    :func:`rapq_verify.schemas.record_problem`; one that does not is rerun.
    """

    def __init__(self, out: str | os.PathLike[str], spec: CampaignSpec) -> None:
        self.out = Path(out)
        self.runs_dir = self.out / RUNS_DIR
        self.spec = spec
        self.removed_temporaries = 0
        self.unreadable: list[str] = []
        self._lock_file: Any = None

    def manifest(self) -> dict[str, Any]:
        return {"manifest_version": MANIFEST_VERSION, "rapq_verify": __version__, "versions": package_versions(),
                "digest": self.spec.digest(), "n_runs": self.spec.n_runs,
                "campaign": self.spec.to_mapping(), "file": self.spec.source}

    def __enter__(self) -> "RunStore":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Release the directory's lock."""
        if self._lock_file is not None:
            self._lock_file.close()
            self._lock_file = None

    def open(self) -> dict[str, dict]:
        """Create or check the directory, lock it; return the finished runs' records by key.

        Raises
        ------
        ConfigError
            ``out`` is a file, not writable, a non-empty directory of something else, in
            use by another coordinator, or holds another campaign (another digest, package
            version or dependency versions).
        """
        if self.out.exists() and not self.out.is_dir():
            raise ConfigError("--out", str(self.out), "a directory (it is a file)")
        path = self.out / MANIFEST
        try:
            if not path.exists() and self.out.is_dir() and any(p.name != LOCK for p in self.out.iterdir()):
                raise ConfigError("--out", str(self.out), "a new or empty directory, or a campaign's directory "
                                                          f"(this one has files but no {MANIFEST})")
            self.out.mkdir(parents=True, exist_ok=True)
            self._lock()
            self._check_manifest(path)
            self._mark()
            self.runs_dir.mkdir(parents=True, exist_ok=True)
            self.removed_temporaries = remove_temporaries(self.out) + remove_temporaries(self.runs_dir)
            return self._finished()
        except OSError as err:
            self.close()
            raise ConfigError("--out", str(self.out), f"a writable directory ({err.strerror or err})") from None
        except BaseException:
            self.close()
            raise

    def _lock(self) -> None:
        fd = os.open(self.out, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise ConfigError("--out", str(self.out), "a directory no other campaign is running in "
                                                      "(another rapq-verify campaign holds its lock)") from None
        self._lock_file = _Fd(fd)

    def _mark(self) -> None:
        """The marker names the holder; written by rename, so a symbolic link there is replaced, never followed."""
        write_texts(self.out, {LOCK: f"{os.getpid()}\n"})

    def _check_manifest(self, path: Path) -> None:
        mine = self.manifest()
        if not path.exists() and not path.is_symlink():
            write_texts(self.out, {MANIFEST: canonical_json(mine)})
            return
        found = check_manifest(str(path), read_json(path, "a campaign manifest (campaign.json)"))
        for field, why in (("manifest_version", "another manifest format"), ("rapq_verify", "another package version"),
                           ("versions", "other versions of the numerical packages"),
                           ("digest", "another sweep, scenario or seeds")):
            if not isinstance(found, dict) or found.get(field) != mine[field]:
                value = found.get(field) if isinstance(found, dict) else type(found).__name__
                raise ConfigError(f"{path}: {field}", value,
                                  f"{mine[field]!r}: this directory holds another campaign's runs ({why}); "
                                  "use another --out, or remove it to start afresh")

    def _finished(self) -> dict[str, dict]:
        done: dict[str, dict] = {}
        self.unreadable = []
        for file in sorted(self.runs_dir.glob("*.json")):
            task = self.spec.task_of_key(file.stem)
            if task is None:
                continue          # not a run of this campaign (the digest check makes this a stray file)
            if file.is_symlink() or not file.is_file():
                self.unreadable.append(file.name)
                continue
            try:
                record = read_json(file, "a run record")
            except SchemaError:
                self.unreadable.append(file.name)
                continue
            if self.problem(record, task) is None:
                done[task.key] = record
            else:
                self.unreadable.append(file.name)
        return done

    def problem(self, record: Any, task: RunTask) -> str | None:
        """Why ``record`` is not a valid record of ``task`` (:func:`~rapq_verify.schemas.record_problem`), or None."""
        expected = {"record_version": RECORD_VERSION, **{k: getattr(task, k) for k in ("key", "index", "variant", "seed")}}
        return record_problem(record, self.spec.scenario.kind, expected)

    def pending(self, done: Mapping[str, dict]) -> Iterator[RunTask]:
        """The tasks without a finished record, in index order, made as they are consumed."""
        return (t for t in self.spec.iter_tasks() if t.key not in done)

    def n_pending(self, done: Mapping[str, dict]) -> int:
        """How many tasks :meth:`pending` yields."""
        return self.spec.n_runs - len(done)

    def put(self, record: Mapping[str, Any]) -> None:
        """Store one finished run's record (atomically).

        Raises
        ------
        ConfigError
            The record is not one of this campaign's runs, or was computed with other
            package versions than the coordinator's (e.g. a Dask worker's environment).
        """
        task = self.spec.task_of_key(record.get("key"))
        if task is None:
            raise ConfigError("record.key", record.get("key"),
                              "the record of one of this campaign's runs (no run of this campaign has this key)")
        why = self.problem(record, task)
        if why is not None:
            raise ConfigError("record.key", record.get("key"), f"the record of one of this campaign's runs ({why})")
        mine = package_versions()
        if record.get("versions") != mine:
            raise ConfigError("worker versions", record.get("versions"),
                              f"the coordinator's {mine} (install the same versions on every Dask worker)")
        write_texts(self.runs_dir, {f"{task.key}.json": canonical_json(record)})


class _Fd:
    """An open descriptor with ``close()`` (the directory's lock)."""

    def __init__(self, fd: int) -> None:
        self.fd = fd

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1
