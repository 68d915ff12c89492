"""Package meta-tests: the public API documents every parameter of its functions and dataclasses."""

from __future__ import annotations

import dataclasses
import inspect

import pytest

import hybrid

CALLABLES = [name for name in hybrid.__all__ if callable(getattr(hybrid, name))]


@pytest.mark.parametrize("name", CALLABLES)
def test_public_callables_document_their_parameters(name: str) -> None:
    obj = getattr(hybrid, name)
    doc = inspect.getdoc(obj) or ""
    assert doc.strip(), f"{name} has no docstring"
    if inspect.isfunction(obj):
        parameters = list(inspect.signature(obj).parameters)
    elif dataclasses.is_dataclass(obj):
        parameters = [f.name for f in dataclasses.fields(obj) if f.init]
    else:
        parameters = []
    missing = [p for p in parameters if p not in doc]
    assert not missing, f"{name}: undocumented parameters {missing}"
