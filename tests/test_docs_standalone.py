"""The repository stands alone: no file points at notes outside it."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = ("NOTES.md", "NOTES §", "NOTES section", "docs/NOTES", "../shared")


def test_no_file_refers_to_notes_outside_the_repository() -> None:
    offenders = []
    for folder in ("reach", "hybrid", "rapq_verify", "docs", "tests", "notebooks", "bench"):
        for path in (ROOT / folder).rglob("*"):
            if path.suffix not in {".py", ".md", ".toml", ".ipynb"} or path == Path(__file__):
                continue
            text = path.read_text(encoding="utf-8", errors="replace")
            offenders += [f"{path.relative_to(ROOT)}: {word}" for word in FORBIDDEN if word in text]
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    offenders += [f"README.md: {word}" for word in FORBIDDEN if word in readme]
    assert not offenders, offenders
