"""The public API of reach: documented, typed errors, immutable models (meta-tests)."""

from __future__ import annotations

import dataclasses
import inspect
import re

import pytest

import reach
from reach import ReachConfigError, ReachError

PUBLIC = sorted(name for name in reach.__all__ if not name.startswith("Reach"))


def documented_names(doc: str) -> set[str]:
    """Names listed in numpydoc ``Parameters`` / ``Attributes`` sections (``name : type`` lines)."""
    names: set[str] = set()
    for line in doc.splitlines():
        match = re.match(r"^\s*([A-Za-z_][\w, ]*?)\s*:\s", line)
        if match:
            names.update(n.strip() for n in match.group(1).split(","))
    return names


@pytest.mark.parametrize("name", PUBLIC)
def test_every_public_object_documents_its_parameters(name: str) -> None:
    obj = getattr(reach, name)
    doc = inspect.getdoc(obj) or ""
    assert doc.strip(), f"{name} has no docstring"
    if inspect.isclass(obj) and dataclasses.is_dataclass(obj):
        params = [f.name for f in dataclasses.fields(obj) if f.init]
    elif inspect.isfunction(obj):
        params = [p for p in inspect.signature(obj).parameters if p not in ("self", "cls")]
        if len(params) <= 1 and len(doc.splitlines()) <= 3:
            return  # one-line helpers describe their argument in the sentence
    else:
        return
    missing = [p for p in params if p not in documented_names(doc) and f"``{p}``" not in doc]
    assert not missing, f"{name}: undocumented parameters {missing}"


def test_errors_are_typed() -> None:
    assert issubclass(ReachConfigError, ReachError) and issubclass(ReachConfigError, ValueError)
    err = ReachConfigError("dt_s", -1.0, "> 0")
    assert (err.field, err.value, err.expected) == ("dt_s", -1.0, "> 0")
    assert str(err) == "dt_s = -1.0: expected > 0"


@pytest.mark.parametrize("name", [n for n in PUBLIC if inspect.isclass(getattr(reach, n)) and dataclasses.is_dataclass(getattr(reach, n))])
def test_models_and_results_are_frozen(name: str) -> None:
    params = getattr(reach, name).__dataclass_params__
    assert params.frozen, f"{name} is mutable"


def test_package_example_runs() -> None:
    import doctest

    result = doctest.testmod(reach, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted >= 10 and result.failed == 0
