"""Package meta-tests: the public API documents every parameter of its functions and dataclasses."""

from __future__ import annotations

import pytest

import hybrid

from ..package_checks import undocumented_parameters

CALLABLES = [name for name in hybrid.__all__ if callable(getattr(hybrid, name))]


@pytest.mark.parametrize("name", CALLABLES)
def test_public_callables_document_their_parameters(name: str) -> None:
    missing = undocumented_parameters(getattr(hybrid, name), name)
    assert not missing, f"{name}: undocumented parameters {missing}"
