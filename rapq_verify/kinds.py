"""Scenario kinds: the plug-in protocol through which scenario files, the CLI, the verdict, the
report, the recording and the campaign handle every scenario.

A *kind* is a plug-in: a :class:`ScenarioKind` registered with :func:`register_kind`. It
says how a scenario file of its kind is read (its tables, parsed into one typed, immutable
config), how the scenario is run, judged, summarised in one line per variant, reported,
drawn and recorded, which typed result its runs give, and what a campaign records of one
run. Output code never looks at a kind's name or at the shape of a result: it finds the
kind of a result with :func:`kind_of` (by its type), of a scenario or a report with
:func:`kind_named` (by the file's or the report's ``kind``), and calls the kind's hooks.

The shipped kinds are the modules of :mod:`rapq_verify.plugins`, each registering one kind
when imported; every module of that package is imported on the first look-up, so a new
scenario needs a new module there (and a TOML file), no edit elsewhere:

=================  ==============================================  =========================================
kind               scenario                                        plug-in module
=================  ==============================================  =========================================
``highway``        Example 1, the 3-lane highway                   :mod:`rapq_verify.plugins.highway`
``overtaking``     Example 2, the bicycle and the T-junction       :mod:`rapq_verify.plugins.overtaking`
``lane_closure``   a closed lane ahead on Example 1's highway      :mod:`rapq_verify.plugins.lane_closure`
``highway-env``    highway-env (Gymnasium) episodes                :mod:`rapq_verify.plugins.highway_env`
=================  ==============================================  =========================================

A plug-in outside the package registers its kind by calling :func:`register_kind` when it
is imported. ``docs/scenarios.md`` ("Writing a scenario plug-in") walks through one.
"""

from __future__ import annotations

import importlib
import pkgutil
import threading
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Callable, Mapping

from .errors import ConfigError

__all__ = ["ScenarioKind", "CampaignPart", "register_kind", "kinds", "kind_of", "kind_named", "run_scenario",
           "lazy"]


def lazy(module: str, name: str) -> Callable[..., Any]:
    """``module.name``, imported when first called (keeps matplotlib and Rerun out of the CLI's start).

    Parameters
    ----------
    module : str
        The dotted module name.
    name : str
        The function's name in it.
    """
    def call(*args: Any, **kwargs: Any) -> Any:
        return getattr(importlib.import_module(module), name)(*args, **kwargs)
    call.__name__ = call.__qualname__ = name
    return call


@dataclass(frozen=True, slots=True)
class CampaignPart:
    """What a campaign needs of a kind (:mod:`rapq_verify.campaign`).

    Attributes
    ----------
    run : callable
        ``run(scenario_file, seed, shared) -> (result, extra)``: the one run of a campaign
        task; ``shared`` is the campaign's :class:`~rapq_verify.campaign.runs.SharedArtefacts`
        installed in this process (or None); ``extra`` are record fields the run adds.
    record : callable
        ``record(result) -> (fields, timings_s)``: the run's fields of a campaign record
        (:attr:`outcomes` among them) and its wall-clock timings [s].
    outcomes : tuple of str
        The record fields ``runs.csv`` lists after the run's key.
    metrics : tuple of str
        The record fields whose quantile bands the aggregate reports.
    rate : tuple of (str, str)
        The key of the counted rate in the aggregate (``"collisions"``) and what a counted
        run did (``"collided"``).
    counted : callable
        ``counted(record) -> bool``: whether a finished run counts towards the rate.
    property : str
        The property every run is judged by, in the campaign's report.
    one_seed : bool
        The kind's runs draw no random numbers: a campaign sweeps it with ``seeds = 1``.
    share : callable
        ``share(scenario_file) -> (key, build)`` or None: what a variant's runs can share,
        built once per campaign; ``key`` deduplicates variants, ``build()`` returns
        ``(programs, reach_matrices)``.
    check_record : callable
        ``check_record(record) -> str | None``: why a finished run's record read back is
        not one of this kind (its fields' types, ranges and lengths), None when it is one
        (:func:`rapq_verify.schemas.record_problem`).
    margin : tuple of (str, str, str, bool)
        The campaign report's margin figure: the metric (one of :attr:`metrics`), its axis
        label with unit, the caption, and whether 0 is contact (a line drawn there).
    columns : tuple of (str, str)
        The campaign report's table: a column label and the metric whose median it shows
        (``"lateral_band.lateral_spread_m"``: the lateral band's spread).
    """

    run: Callable[[Any, int, Any], tuple[Any, dict]]
    record: Callable[[Any], tuple[dict, dict]]
    outcomes: tuple[str, ...]
    metrics: tuple[str, ...]
    rate: tuple[str, str]
    counted: Callable[[Mapping[str, Any]], bool]
    property: str
    one_seed: bool = False
    share: Callable[[Any], tuple[str, Callable[[], tuple[tuple, dict]]] | None] = lambda _sf: None
    check_record: Callable[[Mapping[str, Any]], str | None] = lambda _record: None
    margin: tuple[str, str, str, bool] = ("progress_m", "progress in a run [m]", "Each run's progress.", False)
    columns: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True, slots=True)
class ScenarioKind:
    """How scenarios of one kind are read, run and reported: a scenario plug-in.

    Attributes
    ----------
    name : str
        The ``kind`` of a scenario file and of its report.
    title : str
        What the kind is, for reports and recordings.
    config_type : type
        The typed, immutable config a scenario file of the kind holds
        (:attr:`rapq_verify.scenario_files.ScenarioFile.config`); it has an ``alpha``
        attribute, the planner's risk factor (the one place it is stored).
    result_type : type
        The type of the results :attr:`run` returns.
    tables : tuple of str
        The top-level tables of a file of this kind (besides ``kind``, ``name``,
        ``description``, ``seed``, ``runs`` and ``alpha``).
    parse : callable
        ``parse(reader, data, alpha) -> config``: the config from the parsed TOML document
        ``data``, read with ``reader`` (:class:`rapq_verify.scenario_files.FileReader`,
        whose errors name the file and the dotted key).
    to_mapping : callable
        ``to_mapping(config) -> dict``: the config's tables in the file's layout (without
        ``alpha``); ``parse`` of it gives the config back.
    with_alpha : callable
        ``with_alpha(config, alpha) -> config``: the config with another risk factor.
    file_key : callable
        ``file_key(field) -> str``: the dotted file key of a config error's ``field``.
    ranges : mapping
        The physical range ``(low, high)`` of every number of the kind's tables, by dotted
        key with ``[]`` for any index (:func:`rapq_verify.scenario_files.range_of`).
    estimate : callable
        ``estimate(mapping) -> Estimate`` (:mod:`rapq_verify.limits`): memory and time of a
        file's mapping before anything is built.
    steps : callable
        ``steps(scenario) -> int``: the progress steps of :attr:`run`.
    run : callable
        ``run(scenario, on_step, on_done) -> result``; ``on_step(label)`` is called before
        each step, ``on_done()`` after it.
    judge : callable
        ``judge(result) -> Judgement`` (:mod:`rapq_verify.verdict`).
    summary : callable
        ``summary(scenario, result) -> list[str]``: one line per variant or policy.
    report : callable
        ``report(scenario_file, result) -> dict``: the kind's part of the report
        (:func:`rapq_verify.report.build_report` adds the common part).
    figures : callable
        ``figures() -> tuple[(name, maker), ...]``: the report's figures, each
        ``maker(fig, report) -> (title, caption)`` drawn from ``report.json`` alone (the
        ``report`` command re-draws them).
    recording : callable
        ``recording(result, scenario_file) -> RecordingParts`` (:mod:`rapq_verify.recording`).
    check_report : callable
        ``check_report(doc)``: the kind's checks of a ``report.json`` read back
        (:func:`rapq_verify.schemas.check_report`).
    campaign : CampaignPart
        What a campaign needs of the kind.
    run_time_s : callable
        ``run_time_s(scenario) -> float``: a rough upper bound of one run's wall-clock time [s],
        for the command line's ``--timeout`` default.
    check : callable
        ``check(reader, config)``: checks that need models (run after the limits).
    html : mapping
        Optional report-page hooks: ``"events"`` (``events(report) -> str``, HTML),
        ``"timings"`` (``timings(report) -> mapping``), ``"glossary_skip"`` (terms left
        out), ``"witness_drawn"`` (whether the witness of a variant is drawn on the figures).
    """

    name: str
    title: str
    config_type: type[Any]
    result_type: type
    tables: tuple[str, ...]
    parse: Callable[[Any, Mapping[str, Any], float], Any]
    to_mapping: Callable[[Any], dict]
    with_alpha: Callable[[Any, float], Any]
    file_key: Callable[[str], str]
    ranges: Mapping[str, tuple[float, float]]
    estimate: Callable[[Mapping[str, Any]], Any]
    steps: Callable[[Any], int]
    run: Callable[[Any, Callable[[str], None], Callable[[], None]], Any]
    judge: Callable[[Any], Any]
    summary: Callable[[Any, Any], list[str]]
    report: Callable[[Any, Any], dict]
    figures: Callable[[], tuple[tuple[str, Callable[..., Any]], ...]]
    recording: Callable[[Any, Any], Any]
    check_report: Callable[[Any], None]
    campaign: CampaignPart
    run_time_s: Callable[[Any], float]
    check: Callable[[Any, Any], None] = lambda _reader, _config: None
    html: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.replace("-", "_").isidentifier() \
                or self.name.startswith("-"):
            raise ConfigError("kind.name", self.name, "an identifier, hyphens allowed (the scenario file's kind)")
        for name in ("config_type", "result_type"):
            if not isinstance(getattr(self, name), type):
                raise ConfigError(f"kind.{name}", getattr(self, name), "a class")
        object.__setattr__(self, "ranges", MappingProxyType(dict(self.ranges)))
        object.__setattr__(self, "html", MappingProxyType(dict(self.html)))


_REGISTRY: dict[str, ScenarioKind] = {}
_ORDER: list[str] = []              # the plug-ins' names in discovery order
_DISCOVERED = False
_DISCOVERY = threading.RLock()      # a worker's threads may look a kind up at the same time


def register_kind(kind: ScenarioKind) -> ScenarioKind:
    """Register a scenario plug-in; a plug-in module calls it once when imported.

    Parameters
    ----------
    kind : ScenarioKind
        The kind; its ``name`` is the ``kind`` of its scenario files.

    Returns
    -------
    ScenarioKind
        ``kind`` (so that a module can keep it as ``KIND = register_kind(...)``).

    Raises
    ------
    ConfigError
        Another kind of that name, or of that result type, is registered.
    """
    if not isinstance(kind, ScenarioKind):
        raise ConfigError("kind", kind, "a ScenarioKind")
    old = _REGISTRY.get(kind.name)
    if old is not None and old is not kind:
        raise ConfigError("kind.name", kind.name, f"a name no other plug-in has (registered: {sorted(_REGISTRY)})")
    for other in _REGISTRY.values():
        if other is not kind and other.result_type is kind.result_type:
            raise ConfigError("kind.result_type", kind.result_type.__name__,
                              f"a result type of its own ({other.name!r} has this one)")
    _REGISTRY[kind.name] = kind
    return kind


def _discover() -> None:
    """Import every module of :mod:`rapq_verify.plugins` (once): each registers its kind."""
    global _DISCOVERED
    if _DISCOVERED:
        return
    with _DISCOVERY:
        if _DISCOVERED:
            return
        from . import plugins

        first = tuple(getattr(plugins, "FIRST", ()))
        order = {name: i for i, name in enumerate(first)}
        for info in sorted(pkgutil.iter_modules(plugins.__path__),
                           key=lambda m: (order.get(m.name, len(first)), m.name)):
            if not info.name.startswith("_"):
                module = importlib.import_module(f"{plugins.__name__}.{info.name}")
                kind = getattr(module, "KIND", None)
                if isinstance(kind, ScenarioKind):
                    _ORDER.append(kind.name)
        _DISCOVERED = True                  # only once every plug-in is registered


def kinds() -> Mapping[str, ScenarioKind]:
    """The registered kinds by name (the shipped plug-ins and any registered since).

    Returns
    -------
    Mapping of str to ScenarioKind
        A read-only view: the shipped plug-ins in discovery order (the paper's two first),
        then the others in registration order.
    """
    _discover()
    names = [n for n in _ORDER if n in _REGISTRY] + [n for n in _REGISTRY if n not in _ORDER]
    return MappingProxyType({name: _REGISTRY[name] for name in names})


def kind_named(name: object) -> ScenarioKind:
    """The kind ``name`` (a scenario file's or a report's ``kind``).

    Parameters
    ----------
    name : str
        The kind's name.

    Raises
    ------
    ConfigError
        No plug-in of that name is registered.
    """
    registered = kinds()
    if isinstance(name, str) and name in registered:
        return registered[name]
    raise ConfigError("kind", name, " or ".join(repr(k) for k in registered))


def kind_of(result: object) -> ScenarioKind:
    """The kind whose runs give ``result``, by its type (the exact type first, then a subclass).

    Parameters
    ----------
    result : object
        A scenario's result (:func:`run_scenario`).

    Raises
    ------
    ConfigError
        ``result`` is no registered kind's result.
    """
    registered = kinds().values()
    for kind in registered:
        if type(result) is kind.result_type:
            return kind
    for kind in registered:
        if isinstance(result, kind.result_type):
            return kind
    raise ConfigError("results", type(result).__name__,
                      " or ".join(k.result_type.__name__ for k in registered) + " (the result of a scenario run)")


def run_scenario(scenario: Any, on_step: Callable[[str], None] = lambda label: None,
                 on_done: Callable[[], None] = lambda: None) -> Any:
    """Run ``scenario`` by its kind; the typed result the verdict, report and recording take.

    Parameters
    ----------
    scenario : rapq_verify.scenario_files.ScenarioFile
        The scenario.
    on_step : callable
        Called with a label before each step.
    on_done : callable
        Called after each step.
    """
    return kind_named(scenario.kind).run(scenario, on_step, on_done)
