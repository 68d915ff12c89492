"""Installed versions of packages, recorded with results so that they can be reproduced."""

from __future__ import annotations

import functools
import importlib.metadata

__all__ = ["versions"]


@functools.cache
def _versions(names: tuple[str, ...]) -> tuple[tuple[str, str | None], ...]:
    out: list[tuple[str, str | None]] = []
    for name in names:
        try:
            out.append((name, importlib.metadata.version(name)))
        except importlib.metadata.PackageNotFoundError:
            out.append((name, None))
    return tuple(out)


def versions(names: tuple[str, ...]) -> dict[str, str | None]:
    """``{name: version}`` of the installed distributions ``names`` (``None``: not installed)."""
    return dict(_versions(tuple(names)))
