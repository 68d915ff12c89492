"""All-or-nothing writes: files appear complete under their names, or not at all.

Each text is written to a temporary file in the target directory, flushed to disk, and
renamed onto its name with :func:`os.replace` (atomic on POSIX). On any exception,
``KeyboardInterrupt`` included, the temporary files are removed, and so is every file this
call had already renamed: a group of files (a report's JSON and HTML) is never left half
written. A process killed outright (SIGKILL) can leave only a temporary file, named
``.NAME.*.tmp``, which :func:`remove_temporaries` clears.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Mapping

__all__ = ["write_texts", "remove_temporaries"]


def write_texts(directory: str | os.PathLike, texts: Mapping[str, str]) -> None:
    """Write ``texts`` (file name -> UTF-8 text) into ``directory`` (created if needed), all or none."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    temps: dict[str, str] = {}
    renamed: list[Path] = []
    try:
        for name, text in texts.items():
            fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=out)
            temps[name] = tmp
            os.chmod(tmp, 0o644)
            with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
        for name, tmp in temps.items():
            os.replace(tmp, out / name)
            renamed.append(out / name)
    except BaseException:
        for tmp in temps.values():
            Path(tmp).unlink(missing_ok=True)
        for path in renamed:
            path.unlink(missing_ok=True)
        raise


def remove_temporaries(directory: str | os.PathLike) -> int:
    """Remove the temporary files a killed :func:`write_texts` left in ``directory``; return how many."""
    out = Path(directory)
    if not out.is_dir():
        return 0
    stale = [p for p in out.glob(".*.tmp") if p.is_file()]
    for path in stale:
        path.unlink(missing_ok=True)
    return len(stale)
