"""A campaign's directory: its manifest and one result file per finished run.

Layout of ``OUT``::

    campaign.json        the manifest: the resolved campaign, its digest, the package version
    runs/KEY.json        one record per finished run (written atomically as it arrives)
    report.json          aggregates (deterministic: no timings)       \\
    report.html          the campaign report                           | written together at the end,
    runs.csv             one row per run                               | all or none
    timings.json         wall-clock distributions and the backend     /

A run is finished exactly when its file exists: files are renamed into place complete
(:mod:`rapq_verify._atomic`), so a campaign killed at any instant, even by SIGKILL, leaves
finished runs and at most temporary files, which the next start removes. Restarting the
same campaign in the same directory loads the finished runs and executes only the rest;
another campaign (a different digest) or another version of the package is refused
rather than mixed in.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Mapping

from .. import __version__
from .._atomic import remove_temporaries, write_texts
from .._json import canonical_json
from ..errors import ConfigError
from .runs import RECORD_VERSION
from .spec import CampaignSpec, RunTask

__all__ = ["RunStore", "MANIFEST", "RUNS_DIR"]

MANIFEST = "campaign.json"
RUNS_DIR = "runs"
MANIFEST_VERSION = 1


class RunStore:
    """The result files of ``spec``'s runs in ``out``; :meth:`open` before use."""

    def __init__(self, out: str | os.PathLike[str], spec: CampaignSpec) -> None:
        self.out = Path(out)
        self.runs_dir = self.out / RUNS_DIR
        self.spec = spec
        self.tasks: tuple[RunTask, ...] = spec.tasks()
        self._keys = {t.key for t in self.tasks}
        self.removed_temporaries = 0
        self.unreadable: list[str] = []

    def manifest(self) -> dict[str, Any]:
        return {"manifest_version": MANIFEST_VERSION, "rapq_verify": __version__, "digest": self.spec.digest(),
                "n_runs": self.spec.n_runs, "campaign": self.spec.to_mapping()}

    def open(self) -> dict[str, dict]:
        """Create or check the directory; return the finished runs' records by key.

        Raises
        ------
        ConfigError
            ``out`` is a file, or holds another campaign (or one of another package version).
        """
        if self.out.exists() and not self.out.is_dir():
            raise ConfigError("--out", str(self.out), "a directory (it is a file)")
        path = self.out / MANIFEST
        if path.exists():
            try:
                found = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
                raise ConfigError(str(path), type(err).__name__, f"a readable campaign manifest ({err})") from None
            mine = self.manifest()
            for field in ("manifest_version", "rapq_verify", "digest"):
                if not isinstance(found, dict) or found.get(field) != mine[field]:
                    value = found.get(field) if isinstance(found, dict) else type(found).__name__
                    raise ConfigError(f"{path}: {field}", value,
                                      f"{mine[field]!r}: this directory holds another campaign's runs "
                                      f"({'another package version' if field == 'rapq_verify' else 'another sweep, scenario or seeds'}); "
                                      "use another --out, or remove it to start afresh")
        else:
            write_texts(self.out, {MANIFEST: canonical_json(self.manifest())})
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        self.removed_temporaries = remove_temporaries(self.runs_dir)
        done: dict[str, dict] = {}
        self.unreadable = []
        for file in sorted(self.runs_dir.glob("*.json")):
            key = file.stem
            if key not in self._keys:
                continue          # not a run of this campaign (the digest check makes this a stray file)
            try:
                record = json.loads(file.read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, json.JSONDecodeError):
                self.unreadable.append(file.name)
                continue
            if isinstance(record, dict) and record.get("key") == key and record.get("record_version") == RECORD_VERSION:
                done[key] = record
            else:
                self.unreadable.append(file.name)
        return done

    def pending(self, done: Mapping[str, dict]) -> tuple[RunTask, ...]:
        """The tasks without a finished record, in index order."""
        return tuple(t for t in self.tasks if t.key not in done)

    def put(self, record: Mapping[str, Any]) -> None:
        """Store one finished run's record (atomically)."""
        key = record.get("key")
        if key not in self._keys:
            raise ConfigError("record.key", key, "the key of one of this campaign's runs")
        write_texts(self.runs_dir, {f"{key}.json": canonical_json(record)})
