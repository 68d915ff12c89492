"""The curated top level of rapq-verify: load a scenario, run it, judge it, write what a reviewer reads.

Every function here is re-exported by :mod:`rapq_verify` (``import rapq_verify as rv``):

>>> import rapq_verify as rv
>>> scenario = rv.load_scenario("overtaking").with_overrides(runs=2)   # doctest: +SKIP
>>> result = rv.run(scenario)                                          # doctest: +SKIP
>>> rv.judge(result).status                                            # doctest: +SKIP
'verified'
>>> rv.write_report("out/", scenario, result)                          # doctest: +SKIP

The deeper modules (``rapq_verify.pipeline``, ``rapq_verify.overtaking``, ``rapq_verify.planner``,
...) stay available for work below the scenario level; ``reach`` and ``hybrid`` are packages of
their own with their own documented APIs.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable

from .errors import ConfigError

__all__ = ["load_scenario", "run", "judge", "write_report", "write_recording", "run_campaign"]


def load_scenario(scenario: str | os.PathLike[str]) -> Any:
    """Read a scenario: a shipped name (``"highway"``, ``"overtaking"``) or a TOML file.

    Parameters
    ----------
    scenario : str or os.PathLike
        The name of a shipped scenario, or the path of a scenario file
        (``rapq-verify init NAME.toml`` writes a commented one).

    Returns
    -------
    rapq_verify.scenario_files.ScenarioFile
        Validated and immutable; ``with_overrides(runs=..., alpha=..., seed=...)`` and
        ``with_settings({"dotted.key": value})`` give variants of it.

    Raises
    ------
    rapq_verify.scenario_files.ScenarioFileError
        One line naming the file, the key and what was expected.
    """
    from .scenario_files import load

    return load(scenario)


def run(scenario: Any, on_step: Callable[[str], None] | None = None) -> Any:
    """Run a scenario through its kind's loop (RAU -> planner -> tracked vehicle -> FCU -> replan).

    Parameters
    ----------
    scenario : rapq_verify.scenario_files.ScenarioFile
        From :func:`load_scenario`.
    on_step : callable, optional
        Called with a label before each step of the run (progress reporting).

    Returns
    -------
    object
        The typed result of the scenario's kind (:mod:`rapq_verify.kinds`), e.g.
        :class:`~rapq_verify.plugins.highway.HighwayResult`; it carries everything the
        verdict, the report and the recording read.
    """
    from .kinds import run_scenario

    return run_scenario(scenario, on_step or (lambda label: None))


def judge(result: Any) -> Any:
    """The verdict of a result: ``verified``, ``violated`` (with its witness) or ``failed``.

    Parameters
    ----------
    result : object
        The typed result of a scenario's kind, from :func:`run`.

    Returns
    -------
    rapq_verify.verdict.Judgement
        ``status``, the one-line ``summary``, the ``property`` checked and the ``witness``;
        ``exit_code`` is the command line's (0 verified, 1 violated).
    """
    from .verdict import judge as judge_result

    return judge_result(result)


def write_report(out_dir: str | os.PathLike[str], scenario: Any, result: Any) -> Path:
    """Write ``report.json`` and the self-contained ``report.html`` of a result, atomically.

    Parameters
    ----------
    out_dir : str or os.PathLike
        Directory of the report (created if needed).
    scenario : rapq_verify.scenario_files.ScenarioFile or None
        The scenario the result comes from (recorded by name and content digest).
    result : object
        The typed result of a scenario's kind, from :func:`run`.

    Returns
    -------
    pathlib.Path
        The ``report.html`` written.
    """
    from . import report

    report.write_report(out_dir, report.build_report(scenario, result))
    return Path(out_dir) / "report.html"


def write_recording(path: str | os.PathLike[str], scenario: Any, result: Any) -> Path:
    """Write a Rerun recording (``.rrd``) of a result, verified before it replaces ``path``.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.rrd`` file; its directory must exist.
    scenario : rapq_verify.scenario_files.ScenarioFile or None
        The scenario the result comes from.
    result : object
        The typed result of a scenario's kind, from :func:`run`.

    Returns
    -------
    pathlib.Path
        ``path``; open it with ``rerun PATH``.
    """
    from .recording import write_recording as write

    write(path, scenario, result)
    return Path(path)


def run_campaign(campaign: Any, out_dir: str | os.PathLike[str], *, backend: str = "pool",
                 workers: int | None = None, scheduler: str | None = None) -> Any:
    """Run (or resume) a campaign of scenario variants and seeds, and write its report.

    Parameters
    ----------
    campaign : str, os.PathLike or rapq_verify.campaign.spec.CampaignSpec
        A shipped campaign name (``"highway-sweep"``), a campaign TOML file or a loaded spec.
    out_dir : str or os.PathLike
        The campaign directory (records, ``campaign.json``, ``report.html``); a second call
        resumes, running only what is missing.
    backend : {"pool", "dask", "serial"}
        Where the runs go.
    workers : int, optional
        Processes of the pool (default: chosen from the machine and the pending runs).
    scheduler : str, optional
        The Dask scheduler's address (``tcp://host:port``) for ``backend="dask"``.

    Returns
    -------
    rapq_verify.campaign.CampaignOutcome
        Counts of runs done and skipped, the aggregate and the report's path.
    """
    from .campaign import run_campaign as run_spec
    from .campaign.spec import CampaignSpec, load_campaign

    if not isinstance(campaign, CampaignSpec):
        if not isinstance(campaign, (str, os.PathLike)):
            raise ConfigError("campaign", campaign, "a campaign name, a campaign file or a CampaignSpec")
        campaign = load_campaign(campaign)
    return run_spec(campaign, out_dir, backend=backend, workers=workers, scheduler=scheduler)  # type: ignore[arg-type]
