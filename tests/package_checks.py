"""Shared meta-test: a public name documents every parameter it takes."""

from __future__ import annotations

import dataclasses
import inspect


def undocumented_parameters(obj: object, name: str) -> list[str]:
    """The parameters of ``obj`` (a function's, or a dataclass's init fields) its docstring
    does not name; raises AssertionError when it has no docstring at all."""
    doc = inspect.getdoc(obj) or ""
    assert doc.strip(), f"{name} has no docstring"
    if inspect.isfunction(obj):
        parameters = list(inspect.signature(obj).parameters)
    elif dataclasses.is_dataclass(obj):
        parameters = [f.name for f in dataclasses.fields(obj) if f.init]
    else:
        parameters = []
    return [p for p in parameters if p not in doc]
