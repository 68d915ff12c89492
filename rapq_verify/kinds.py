"""Scenario kinds: one registry through which the CLI, the verdict, the report, the recording
and the campaign dispatch on a scenario's results.

A kind says how a scenario of its kind is run, judged, summarised in one line per
variant, reported and recorded, and which typed result its runs give:

=============  =========================================  ===============================
kind           scenario                                   result
=============  =========================================  ===============================
``highway``    Example 1, the 3-lane highway               :class:`HighwayResult`
``overtaking`` Example 2, the bicycle and the T-junction   :class:`~rapq_verify.overtaking.OvertakingResult`
=============  =========================================  ===============================

and the plug-in kind ``highway-env`` (highway-env episodes, :class:`~rapq_verify.highway_env.HighwayEnvResult`;
docs/highway-env.md), whose functions all live in :mod:`rapq_verify.highway_env`.

Output code finds the kind of a result with :func:`kind_of` (by its type, never by the
shape of a dict) and calls the kind's functions; the report and the recording load
matplotlib and Rerun only when one of their functions is called.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Callable, Mapping

from .errors import ConfigError
from .highway_env import HighwayEnvResult
from .overtaking import OvertakingResult, build_overtaking, run_overtaking
from .pipeline import HighwayRuns, run_many

__all__ = ["HighwayResult", "ScenarioKind", "KINDS", "kind_of", "kind_named", "run_scenario"]


@dataclass(frozen=True, slots=True)
class HighwayResult:
    """Example 1's results: the runs of each planner variant, named by its risk attitude.

    ``variants`` maps ``"averse"`` (the scenario's alpha) and ``"neutral"`` (alpha = 0)
    to their :class:`~rapq_verify.pipeline.HighwayRuns`; a campaign's run has one of them.
    At alpha = 0 both names may hold the same runs (they are judged and drawn once).
    """

    variants: Mapping[str, HighwayRuns]

    def __post_init__(self) -> None:
        variants = dict(self.variants) if isinstance(self.variants, Mapping) else None
        if not variants or not all(isinstance(k, str) and isinstance(v, HighwayRuns) for k, v in variants.items()):
            raise ConfigError("variants", self.variants, "a non-empty mapping of variant names to HighwayRuns")
        object.__setattr__(self, "variants", MappingProxyType(variants))

    @classmethod
    def of(cls, averse: HighwayRuns, neutral: HighwayRuns | None = None) -> "HighwayResult":
        """The two variants of a scenario run (``neutral`` defaults to ``averse``: alpha = 0)."""
        return cls({"averse": averse, "neutral": averse if neutral is None else neutral})

    def distinct(self) -> dict[str, HighwayRuns]:
        """The variants with each runs object once (the first name it has)."""
        out: dict[str, HighwayRuns] = {}
        for name, runs in self.variants.items():
            if not any(runs is seen for seen in out.values()):
                out[name] = runs
        return out


def _lazy(module: str, name: str) -> Callable[..., Any]:
    """``module.name``, imported when first called (keeps matplotlib and Rerun out of the CLI's start)."""
    def call(*args: Any, **kwargs: Any) -> Any:
        return getattr(importlib.import_module(module), name)(*args, **kwargs)
    call.__name__ = call.__qualname__ = name
    return call


@dataclass(frozen=True, slots=True)
class ScenarioKind:
    """How scenarios of one kind are run and read.

    Attributes
    ----------
    name : str
        The ``kind`` of a scenario file.
    title : str
        What the kind is, for reports and recordings.
    result_type : type
        The type of the results :attr:`run` returns.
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
    recording : callable
        ``recording(result, scenario_file, highway) -> RecordingParts``
        (:func:`rapq_verify.recording.write_recording`).
    """

    name: str
    title: str
    result_type: type
    steps: Callable[[Any], int]
    run: Callable[[Any, Callable[[str], None], Callable[[], None]], Any]
    judge: Callable[[Any], Any]
    summary: Callable[[Any, Any], list[str]]
    report: Callable[[Any, Any], dict]
    recording: Callable[[Any, Any, Any], Any]


def _n(count: int, noun: str) -> str:
    return f"{count} {noun}" + ("" if count == 1 else "s")


def _highway_steps(scenario: Any) -> int:
    return scenario.runs * (2 if scenario.alpha != 0.0 else 1)


def _run_highway(scenario: Any, on_step: Callable[[str], None], on_done: Callable[[], None]) -> HighwayResult:
    n = scenario.runs
    on_step(f"risk averse, alpha = {scenario.alpha:g}: {_n(n, 'run')}")
    averse = run_many(n, scenario.seed, scenario.settings, scenario.highway, progress=on_done)
    if scenario.alpha == 0.0:
        return HighwayResult.of(averse)
    neutral_file = scenario.with_overrides(alpha=0.0)
    on_step(f"risk neutral, alpha = 0: {_n(n, 'run')}")
    neutral = run_many(n, scenario.seed, neutral_file.settings, neutral_file.highway, progress=on_done)
    return HighwayResult.of(averse, neutral)


def _highway_summary(scenario: Any, result: HighwayResult) -> list[str]:
    lines = []
    for runs in result.distinct().values():          # alpha = 0: the one set of runs once
        alpha = runs.runs[0].settings.alpha if runs.runs else scenario.alpha
        key = "neutral" if alpha == 0 else "averse"
        plans = [p for r in runs.runs for p in r.plans]
        worst = max((p.result.certificate.relative for p in plans), default=0.0)
        clearance = min(r.min_clearance_m for r in runs.runs)
        replans = sum(len(r.replan_times_s()) for r in runs.runs)
        lines.append(f"risk {key} (alpha {alpha:g}): {runs.collisions}/{len(runs.runs)} runs collide, "
                     f"smallest clearance {clearance:.2f} m, lateral spread {runs.lateral_spread_m:.3f} m, "
                     f"{_n(len(plans), 'plan')} ({_n(replans, 'replan')}), largest relative certificate {worst:.1e}")
    return lines


def _run_overtaking(scenario: Any, on_step: Callable[[str], None], on_done: Callable[[], None]) -> OvertakingResult:
    on_step("prediction: Markov chains and conflict maps")
    model = build_overtaking(scenario.overtaking)
    on_done()
    on_step("planner and baselines")
    result = run_overtaking(model, range(scenario.seed, scenario.seed + scenario.runs))
    on_done()
    return result


def _overtaking_summary(_scenario: Any, result: OvertakingResult) -> list[str]:
    lines = [f"{policy}: largest collision probability per interval {run.max_p_collision:.4f}, "
             f"progress {result.progress_m(policy):.1f} m" for policy, run in result.runs.items()]
    if result.experiments:
        n = len(result.experiments)
        crashed = sum(e.collision_s is not None for e in result.experiments)
        overtook = sum(e.overtakes for e in result.experiments)
        progress = sorted(e.progress_m for e in result.experiments)
        lines.append(f"planner in {_n(n, 'experiment')} against realised traffic: {crashed}/{n} collide, "
                     f"{overtook}/{n} overtake, progress {progress[0]:.0f}-{progress[-1]:.0f} m")
    return lines


KINDS: Mapping[str, ScenarioKind] = MappingProxyType({
    "highway": ScenarioKind(
        name="highway", title="Example 1: 3-lane highway", result_type=HighwayResult,
        steps=_highway_steps, run=_run_highway, judge=_lazy("rapq_verify.verdict", "judge_highway"),
        summary=_highway_summary, report=_lazy("rapq_verify.report", "highway_report"),
        recording=_lazy("rapq_verify.recording", "highway_recording")),
    "overtaking": ScenarioKind(
        name="overtaking", title="Example 2: overtaking a bicycle before a T-intersection",
        result_type=OvertakingResult, steps=lambda _scenario: 2, run=_run_overtaking,
        judge=_lazy("rapq_verify.verdict", "judge_overtaking"), summary=_overtaking_summary,
        report=_lazy("rapq_verify.report", "overtaking_report"),
        recording=_lazy("rapq_verify.recording", "overtaking_recording")),
    # plug-in kind: everything it runs, judges and prints lives in rapq_verify.highway_env
    "highway-env": ScenarioKind(
        name="highway-env", title="highway-env (Gymnasium) episodes", result_type=HighwayEnvResult,
        steps=_lazy("rapq_verify.highway_env", "kind_steps"), run=_lazy("rapq_verify.highway_env", "kind_run"),
        judge=_lazy("rapq_verify.highway_env", "judge_highway_env"),
        summary=_lazy("rapq_verify.highway_env", "kind_summary"),
        report=_lazy("rapq_verify.highway_env", "kind_no_output"),
        recording=_lazy("rapq_verify.highway_env", "kind_no_output")),
})


def kind_named(name: str) -> ScenarioKind:
    """The kind ``name`` (a scenario file's ``kind``)."""
    try:
        return KINDS[name]
    except (KeyError, TypeError):
        raise ConfigError("kind", name, f"one of {list(KINDS)}") from None


def kind_of(result: object) -> ScenarioKind:
    """The kind whose runs give ``result`` (by its type)."""
    for kind in KINDS.values():
        if isinstance(result, kind.result_type):
            return kind
    raise ConfigError("results", type(result).__name__,
                      " or ".join(k.result_type.__name__ for k in KINDS.values()) + " (the result of a scenario run)")


def run_scenario(scenario: Any, on_step: Callable[[str], None] = lambda label: None,
                 on_done: Callable[[], None] = lambda: None) -> Any:
    """Run ``scenario`` by its kind; the typed result the verdict, report and recording take."""
    return kind_named(scenario.kind).run(scenario, on_step, on_done)
