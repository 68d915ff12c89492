"""rapq-verify: risk-averse preview-based Q planning, checked by reachability analysis.

The curated API (``import rapq_verify as rv``)::

    scenario = rv.load_scenario("highway")        # a shipped scenario or a TOML file
    result = rv.run(scenario)                     # its kind's loop: RAU, planner, tracked vehicle, FCU
    rv.judge(result)                              # verified / violated (with its witness) / failed
    rv.write_report("out/", scenario, result)     # report.json + report.html
    rv.write_recording("out/run.rrd", scenario, result)
    rv.run_campaign("highway-sweep", "out/sweep")  # variants x seeds on a pool or Dask
    rv.solve(mdp, alpha=0.2), rv.plan_path(mdp, result, start)   # the certified planner alone

Names are imported on first use, so ``import rapq_verify`` (and the command line's start)
loads none of the numerical packages.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

#: Public name -> the module that defines it.
_SOURCES = {
    "load_scenario": "rapq_verify.api", "run": "rapq_verify.api", "judge": "rapq_verify.api",
    "write_report": "rapq_verify.api", "write_recording": "rapq_verify.api", "run_campaign": "rapq_verify.api",
    "solve": "rapq_verify.planner", "plan_path": "rapq_verify.planner",
    "VerifyError": "rapq_verify.errors", "ConfigError": "rapq_verify.errors", "SolverError": "rapq_verify.errors",
    "RangeError": "rapq_verify.errors", "ScenarioFileError": "rapq_verify.scenario_files",
}

__all__ = ["__version__", *_SOURCES]


def __getattr__(name: str) -> Any:
    if name in _SOURCES:
        value = getattr(importlib.import_module(_SOURCES[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'rapq_verify' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
