"""The one-way dependency rule ``reach <- hybrid <- rapq_verify``, checked on the source."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# package -> packages of ours it must never import
FORBIDDEN = {
    "reach": {"hybrid", "rapq_verify"},
    "hybrid": {"rapq_verify"},
    "rapq_verify": set(),
}
# reach may use numpy and scipy only (plus the standard library)
REACH_THIRD_PARTY = {"numpy", "scipy"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_dependency_direction(package: str) -> None:
    files = sorted((ROOT / package).rglob("*.py"))
    assert files, f"package {package} has no modules"
    for path in files:
        bad = _imports(path) & FORBIDDEN[package]
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_reach_uses_numpy_and_scipy_only() -> None:
    import sys

    stdlib = set(sys.stdlib_module_names) | {"__future__"}
    for path in sorted((ROOT / "reach").rglob("*.py")):
        third_party = _imports(path) - stdlib - {"reach"}
        assert third_party <= REACH_THIRD_PARTY, f"{path.relative_to(ROOT)} imports {sorted(third_party)}"


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_imported_package_is_ours(package: str) -> None:
    # PyPI has unrelated distributions called "reach" and "hybrid".
    module = __import__(package)
    assert module.__file__ is not None and Path(module.__file__).resolve().parent == ROOT / package
