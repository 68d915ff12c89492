"""The curated top level of rapq_verify: what it exports, that it documents it, that it is light."""

from __future__ import annotations

import inspect
import subprocess
import sys

import pytest

import rapq_verify

from ..package_checks import undocumented_parameters

CALLABLES = [name for name in rapq_verify.__all__ if name != "__version__"]


def test_the_top_level_lists_the_curated_api() -> None:
    assert set(rapq_verify.__all__) >= {"__version__", "load_scenario", "run", "judge", "write_report",
                                        "write_recording", "run_campaign", "solve", "plan_path", "VerifyError",
                                        "ConfigError", "SolverError"}
    for name in rapq_verify.__all__:
        assert getattr(rapq_verify, name) is not None
    assert set(rapq_verify.__all__) <= set(dir(rapq_verify))
    with pytest.raises(AttributeError, match="no attribute 'nothing_here'"):
        _ = rapq_verify.nothing_here


@pytest.mark.parametrize("name", CALLABLES)
def test_public_names_document_their_parameters(name: str) -> None:
    obj = getattr(rapq_verify, name)
    missing = undocumented_parameters(obj, name)
    assert not missing, f"{name}: undocumented parameters {missing}"
    if inspect.isfunction(obj):
        assert "Parameters" in (inspect.getdoc(obj) or ""), f"{name}: no Parameters section"


def test_importing_the_package_loads_no_numerical_package() -> None:
    code = ("import sys, rapq_verify; heavy = [m for m in ('numpy', 'scipy', 'cvxpy', 'matplotlib', 'rerun', "
            "'fcl', 'control', 'reach', 'hybrid') if m in sys.modules]; print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"
