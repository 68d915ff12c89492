"""All-or-nothing writes: files appear complete under their names, or not at all.

Each text is written to a temporary file in the target directory, flushed to disk, and
renamed onto its name with :func:`os.replace` (atomic on POSIX). A file the group replaces
is first hard-linked to a backup name, so on any exception, ``KeyboardInterrupt``
included, every file this call had already renamed is put back as it was (the previous
version, or no file): a group of files (a report's JSON and HTML, a campaign's four
outputs) is never left half written, and a failed write never loses the previous
outputs. A process killed outright (SIGKILL) can leave only temporary files, named
``.NAME.*.tmp``, which :func:`remove_temporaries` clears.

An :class:`OSError` raised while writing (a full disk, a read-only file system) always
names the file it was writing, so the command line's one-line error names the path.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Mapping

__all__ = ["write_texts", "install_file", "remove_temporaries", "TEMPORARY_GLOB", "free_bytes", "named"]

#: The names of this module's temporary files (and of the ``.rrd`` sink's).
TEMPORARY_GLOB = ".*.tmp"


def named(err: OSError, path: str | os.PathLike) -> OSError:
    """``err`` with ``path`` as its file name when it has none (``write()`` on a full disk names nothing)."""
    if err.filename is not None:
        return err
    renamed = type(err)(err.errno, err.strerror or str(err), os.fspath(path)) if err.errno is not None \
        else OSError(None, str(err) or type(err).__name__, os.fspath(path))
    return renamed


def write_texts(directory: str | os.PathLike, texts: Mapping[str, str]) -> None:
    """Write ``texts`` (file name -> UTF-8 text) into ``directory`` (created if needed), all or none.

    On failure the directory holds exactly what it held before (see the module docstring).
    """
    out = Path(directory)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise named(err, out) from None
    temps: dict[str, str] = {}
    backups: dict[str, Path | None] = {}
    renamed: list[str] = []
    current = out
    try:
        for name, text in texts.items():
            current = out / name
            fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=out)
            temps[name] = tmp
            os.chmod(tmp, 0o644)
            with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
        for name in texts:
            current = out / name
            backups[name] = _backup(out / name)
        for name, tmp in temps.items():
            current = out / name
            os.replace(tmp, out / name)
            renamed.append(name)
        _sync_directory(out)
    except BaseException as err:
        for name in renamed:                    # put back what was there
            backup = backups.get(name)
            if backup is not None:
                os.replace(backup, out / name)
            else:
                (out / name).unlink(missing_ok=True)
        for tmp in temps.values():
            Path(tmp).unlink(missing_ok=True)
        for backup in backups.values():
            if backup is not None:
                backup.unlink(missing_ok=True)
        if isinstance(err, OSError):
            raise named(err, current) from None
        raise
    for backup in backups.values():
        if backup is not None:
            backup.unlink(missing_ok=True)


def install_file(target: str | os.PathLike, tmp: str | os.PathLike) -> None:
    """Install the finished temporary file ``tmp`` as ``target`` (same directory), atomically."""
    target, tmp = Path(target), Path(tmp)
    try:
        os.replace(tmp, target)
        _sync_directory(target.parent)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise named(err, target) from None


def _backup(path: Path) -> Path | None:
    """A hard link to the existing file ``path`` under a temporary name (None when there is none)."""
    if not path.is_file() or path.is_symlink():
        return None
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".bak.tmp", dir=path.parent)
    os.close(fd)
    backup = Path(name)
    backup.unlink()
    try:
        os.link(path, backup)
    except OSError:                   # a file system without hard links: a copy
        shutil.copy2(path, backup)
    return backup


def _sync_directory(directory: Path) -> None:
    """Flush a directory's entries (the renames) to disk; a no-op where directories cannot be opened."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def remove_temporaries(directory: str | os.PathLike) -> int:
    """Remove the temporary files a killed writer left in ``directory`` (``.NAME.*.tmp``); return how many."""
    out = Path(directory)
    if not out.is_dir():
        return 0
    stale = [p for p in out.glob(TEMPORARY_GLOB) if p.is_file() and not p.is_symlink()]
    for path in stale:
        path.unlink(missing_ok=True)
    return len(stale)


def free_bytes(directory: str | os.PathLike) -> int | None:
    """Free bytes on the file system of ``directory`` (or its nearest existing parent); None when unknown."""
    path = Path(directory)
    while not path.exists() and path != path.parent:
        path = path.parent
    try:
        stat = os.statvfs(path)
    except OSError:
        return None
    return stat.f_bavail * stat.f_frsize
