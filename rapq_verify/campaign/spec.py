"""Campaign files: a scenario, a sweep over its keys, and seeds; expanded into runs.

.. code-block:: toml

    name = "highway-sweep"
    description = "one line"                 # optional
    scenario = "highway"                     # a shipped scenario, or a path relative to this file
    first_seed = 0                           # optional (0): seeds first_seed, first_seed + 1, ...
    seeds = 10                               # runs per variant, integer >= 1
    confidence = 0.95                        # optional (0.95): of the Wilson intervals

    [sweep]                                  # optional: the variants are the Cartesian product
    alpha = [0.0, 0.2]                       # any key of the scenario file, dotted as in its errors
    "settings.speed_walk_mps" = [0.15, 0.3]
    "ego.y_m" = [0.0, 1.0]                   # initial positions
    vehicles = [[], [{x_m = 30.0, y_m = 4.5, speed_mps = 10.0, length_m = 4.0, width_m = 1.5}]]

A sweep key names a value of the scenario file (``alpha``, ``settings.n_samples``,
``vehicles[1].x_m``, ``vehicles`` for the whole traffic, i.e. its density); each of its
values replaces that value, and every variant is checked as the scenario file itself
would be, before anything runs. The campaign owns the seeds, so ``seed`` and ``runs`` of
the scenario cannot be swept.

Both examples can be swept. A run of Example 1 (``kind = "highway"``) is one seeded run of
the hybrid automaton; a run of Example 2 (``kind = "overtaking"``) is the planner and both
baselines on one prediction, which draws no random numbers, so its campaigns take
``seeds = 1`` and sweep parameters (``alpha``, ``"overtaking.car_width_m"``, ...; keys
that must change together, such as ``p_turn_right`` and ``p_turn_left``, cannot be swept
one at a time: sweep the whole ``overtaking`` table instead).

Run ``i`` of variant ``v`` has seed ``first_seed + i`` and index ``v * seeds + i``; its key
(the name of its result file) is the index and a digest of the variant's full scenario
and the seed, so a result file can only ever be the result of that run.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import itertools
import json
import math
import os
import re
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Iterator, Mapping

from .._lite import SHIPPED_CAMPAIGNS
from ..errors import Text
from ..kinds import kind_named
from ..limits import DEFAULT_LIMITS, Limits, campaign_check, estimate
from ..scenario_files import SHIPPED, ScenarioFile, ScenarioFileError, from_mapping, load, locate, not_a_file, parse

__all__ = ["SHIPPED_CAMPAIGNS", "CampaignError", "CampaignSpec", "Variant", "RunTask", "load_campaign", "parse_campaign",
           "spec_from_mapping"]


#: The most variants a sweep may have (their scenarios are all checked before anything runs).
MAX_VARIANTS = 10_000
_KEYS = {"name", "description", "scenario", "first_seed", "seeds", "confidence", "sweep"}
_UNSWEPT = {"kind", "name", "description", "seed", "runs"}


class CampaignError(ScenarioFileError):
    """A campaign file is unreadable, not TOML, or does not describe a valid campaign.

    The message names the file and the key: ``sweep.zeta: ...``, or for a variant whose
    scenario is invalid, the variant and the scenario file's own key.
    """


@dataclass(frozen=True, slots=True)
class Variant:
    """One point of the sweep: its overrides and the scenario they give.

    Attributes
    ----------
    index : int
    overrides : tuple of (key, value)
        The sweep's value of each key, in the file's order (empty without a sweep).
    scenario : ScenarioFile
    """

    index: int
    overrides: tuple[tuple[str, Any], ...]
    scenario: ScenarioFile

    @property
    def label(self) -> str:
        """``alpha=0.2, settings.speed_walk_mps=0.3`` (``base`` without overrides)."""
        return _label(self.overrides)


@dataclass(frozen=True, slots=True)
class RunTask:
    """What a worker needs for one run: plain data only (it may travel to another machine).

    Attributes
    ----------
    index, variant, seed : int
    key : str
        ``{index:05d}-{digest}``: the run's result file is ``runs/{key}.json``.
    scenario : dict
        The variant's scenario in the file layout (:meth:`ScenarioFile.to_mapping`).
    source : str
        Names the variant in errors.
    """

    index: int
    key: str
    variant: int
    seed: int
    scenario: Mapping[str, Any]
    source: str

    def scenario_file(self) -> ScenarioFile:
        return from_mapping(self.scenario, self.source)


@dataclass(frozen=True, slots=True)
class CampaignSpec:
    """A campaign: base scenario, sweep and seeds (see the module docstring)."""

    name: str
    description: str
    source: str
    scenario: ScenarioFile
    first_seed: int
    seeds: int
    confidence: float
    sweep: tuple[tuple[str, tuple[Any, ...]], ...]
    variants: tuple[Variant, ...]

    @property
    def n_runs(self) -> int:
        return len(self.variants) * self.seeds

    def tasks(self) -> tuple[RunTask, ...]:
        """Every run, in index order (:meth:`iter_tasks` materialised)."""
        return tuple(self.iter_tasks())

    def iter_tasks(self, start: int = 0) -> Iterator[RunTask]:
        """The runs from index ``start`` on, in index order, made one at a time (a campaign of
        a million runs never holds them all)."""
        for variant in self.variants[start // self.seeds:] if self.seeds else ():
            mapping = variant.scenario.to_mapping()
            text = json.dumps(mapping, sort_keys=True, separators=(",", ":"))
            for i in range(max(start - variant.index * self.seeds, 0), self.seeds):
                yield self._task(variant, mapping, text, i)

    def task(self, index: int) -> RunTask | None:
        """The run of index ``index`` (None when there is none)."""
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < self.n_runs:
            return None
        variant = self.variants[index // self.seeds]
        mapping = variant.scenario.to_mapping()
        return self._task(variant, mapping, json.dumps(mapping, sort_keys=True, separators=(",", ":")),
                          index % self.seeds)

    def task_of_key(self, key: object) -> RunTask | None:
        """The run whose key is ``key`` (``00042-1a2b3c4d5e6f``), or None."""
        if not isinstance(key, str) or not re.fullmatch(r"\d{5,}-[0-9a-f]{12}", key):
            return None
        task = self.task(int(key.split("-")[0]))
        return task if task is not None and task.key == key else None

    def _task(self, variant: Variant, mapping: Mapping[str, Any], text: str, i: int) -> RunTask:
        seed = self.first_seed + i
        index = variant.index * self.seeds + i
        digest = hashlib.sha256(f"{text}\n{seed}".encode()).hexdigest()[:12]
        return RunTask(index, f"{index:05d}-{digest}", variant.index, seed, mapping,
                       f"{self.source} (variant {variant.label})")

    def to_mapping(self) -> dict[str, Any]:
        """The campaign resolved: its keys, the base scenario and every variant's scenario (JSON-ready)."""
        return {"name": self.name, "description": self.description, "source": self.source,
                "first_seed": self.first_seed, "seeds": self.seeds, "confidence": self.confidence,
                "sweep": {key: list(values) for key, values in self.sweep},
                "scenario": self.scenario.to_mapping(),
                "variants": [{"index": v.index, "label": v.label, "overrides": dict(v.overrides)}
                             for v in self.variants]}

    def digest(self) -> str:
        """A digest of every run's key: equal digests, equal runs."""
        digest = hashlib.sha256()
        for n, task in enumerate(self.iter_tasks()):
            digest.update(f"{chr(10) if n else ''}{task.key}".encode())
        return digest.hexdigest()[:16]


# ------------------------------------------------------------------------------------------ reading

def load_campaign(path: str | os.PathLike[str], limits: Limits = DEFAULT_LIMITS) -> CampaignSpec:
    """Read and :func:`parse_campaign` a shipped campaign (:data:`SHIPPED_CAMPAIGNS`) or the file at ``path``."""
    text = os.fspath(path)
    if text in SHIPPED_CAMPAIGNS:
        with resources.as_file(resources.files("rapq_verify.campaigns").joinpath(f"{text}.toml")) as shipped_file:
            return load_campaign(shipped_file, limits)
    file = Path(text)
    source = str(file)
    if not file.is_file():
        raise CampaignError(source, "file", source,
                            f"a shipped campaign ({', '.join(SHIPPED_CAMPAIGNS)}) or the path of a campaign TOML file "
                            f"({not_a_file(file)})")
    try:
        text = file.read_bytes().decode("utf-8")
    except OSError as err:
        raise CampaignError(source, "file", source, f"a readable file ({err.strerror or err})") from None
    except UnicodeDecodeError:
        raise CampaignError(source, "file", source, "UTF-8 text (TOML)") from None
    return parse_campaign(text, source, base_dir=file.parent, limits=limits)


def parse_campaign(text: str, source: str, base_dir: str | os.PathLike[str] = ".",
                   limits: Limits = DEFAULT_LIMITS) -> CampaignSpec:
    """The campaign of the TOML ``text`` read from ``source``; scenario paths are relative to ``base_dir``.

    Every variant is checked as a scenario file (with ``limits``), and the whole campaign's
    estimated run time against ``limits.max_campaign_time_s``, before any run is made.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise CampaignError(source, "toml", " ".join(str(err).split()), "valid TOML") from None
    except RecursionError:
        raise CampaignError(source, "toml", "nested too deeply to parse",
                            "a campaign file with tables nested a few levels deep") from None
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        close = difflib.get_close_matches(unknown[0], sorted(_KEYS), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise CampaignError(source, unknown[0], data[unknown[0]], f"one of {sorted(_KEYS)}{hint}")
    for key in ("name", "scenario", "seeds"):
        if key not in data:
            raise CampaignError(source, key, "(missing)", "a value (required)")
    name = _string(source, "name", data["name"])
    description = _string(source, "description", data.get("description", ""), empty=True)
    first_seed = _integer(source, "first_seed", data.get("first_seed", 0), 0)
    seeds = _integer(source, "seeds", data["seeds"], 1)
    confidence = data.get("confidence", 0.95)
    if isinstance(confidence, bool) or not isinstance(confidence, (int, float)) or not 0 < confidence < 1:
        raise CampaignError(source, "confidence", confidence, "a confidence level in (0, 1)")
    scenario_name = _string(source, "scenario", data["scenario"])
    base = _base_scenario(source, scenario_name, Path(base_dir), limits)
    if kind_named(base.kind).campaign.one_seed and seeds != 1:
        raise CampaignError(source, "seeds", seeds,
                            f"1 for a {base.kind!r} scenario (the kind draws no random numbers: every seed gives the "
                            "same run; sweep its parameters instead)")
    sweep_table = data.get("sweep", {})
    if not isinstance(sweep_table, dict):
        raise CampaignError(source, "sweep", sweep_table, "a table of key = [values]")
    base_mapping = base.to_mapping()
    sweep: list[tuple[str, tuple[Any, ...]]] = []
    for key, values in sweep_table.items():
        field = f"sweep.{_quoted(key)}"
        _path(source, field, key, base_mapping)
        if not isinstance(values, list) or not values:
            raise CampaignError(source, field, values, "a non-empty array of values")
        seen: list[str] = []
        for value in values:
            text_value = json.dumps(value, sort_keys=True, default=str)
            if text_value in seen:
                raise CampaignError(source, field, value, "distinct values (this one is repeated)")
            seen.append(text_value)
        sweep.append((key, tuple(values)))
    n_variants = math.prod(len(values) for _, values in sweep)
    if n_variants > MAX_VARIANTS:
        raise CampaignError(source, "sweep", Text(f"{n_variants} variants"),
                            f"at most {MAX_VARIANTS} variants (the product of the sweep's arrays' lengths)")
    variants = []
    for index, combo in enumerate(itertools.product(*(values for _, values in sweep))):
        overrides = tuple((key, value) for (key, _), value in zip(sweep, combo, strict=True))
        mapping = copy.deepcopy(base_mapping)
        for key, value in overrides:
            container, last = _path(source, f"sweep.{_quoted(key)}", key, mapping)
            container[last] = copy.deepcopy(value)
        scenario = from_mapping(mapping, f"{source} (variant {_label(overrides)})", limits)
        variants.append(Variant(index, overrides, scenario))
    per_run = max(estimate(v.scenario.with_overrides(runs=1).to_mapping()).time_s for v in variants)
    campaign_check(per_run, n_variants * seeds, seeds, n_variants, source, limits, CampaignError)
    spec = CampaignSpec(name=name, description=description, source=source, scenario=base, first_seed=first_seed,
                        seeds=seeds, confidence=float(confidence), sweep=tuple(sweep), variants=tuple(variants))
    mappings = [json.dumps(v.scenario.to_mapping(), sort_keys=True) for v in spec.variants]
    if len(set(mappings)) != len(mappings):
        first = next(i for i, m in enumerate(mappings) if mappings.index(m) != i)
        raise CampaignError(source, "sweep", spec.variants[first].label,
                            f"distinct variants (this one equals variant {mappings.index(mappings[first])}'s scenario)")
    return spec


def spec_from_mapping(data: Mapping[str, Any], source: str) -> CampaignSpec:
    """The campaign of :meth:`CampaignSpec.to_mapping` (a campaign directory's manifest), rebuilt.

    Each variant's scenario is the base scenario with the variant's overrides set, as the
    sweep made it, so every run's key comes out as it was.
    """
    try:
        base = from_mapping(data["scenario"], f"{source}: campaign.scenario")
        sweep = tuple((str(key), tuple(values)) for key, values in data["sweep"].items())
        variants = tuple(Variant(int(v["index"]), tuple(v["overrides"].items()),
                                 base.with_settings(list(v["overrides"].items()),
                                                    f"{data['source']} (variant {_label(tuple(v['overrides'].items()))})"))
                         for v in data["variants"])
        return CampaignSpec(name=str(data["name"]), description=str(data["description"]), source=str(data["source"]),
                            scenario=base, first_seed=int(data["first_seed"]), seeds=int(data["seeds"]),
                            confidence=float(data["confidence"]), sweep=sweep, variants=variants)
    except ScenarioFileError:
        raise
    except (KeyError, TypeError, AttributeError, ValueError) as err:
        raise CampaignError(source, "campaign", type(err).__name__,
                            f"the resolved campaign that 'rapq-verify campaign' writes ({err})") from None


def _base_scenario(source: str, name: str, base_dir: Path, limits: Limits) -> ScenarioFile:
    if name in SHIPPED:
        return load(name, limits)
    path = Path(name)
    path = path if path.is_absolute() else base_dir / path
    if not path.is_file():
        raise CampaignError(source, "scenario", name,
                            f"a shipped scenario ({', '.join(SHIPPED)}) or a scenario file relative to the campaign "
                            f"file ({path} does not exist)")
    try:
        return parse(path.read_text(encoding="utf-8"), str(path), limits)
    except UnicodeDecodeError:
        raise CampaignError(str(path), "file", str(path), "UTF-8 text (TOML)") from None


def _path(source: str, field: str, key: str, mapping: dict) -> tuple[Any, Any]:
    """The container and last segment of the dotted ``key`` in ``mapping``; error when absent."""
    if not isinstance(key, str) or key.split(".")[0].split("[")[0] in _UNSWEPT:
        raise CampaignError(source, field, key, f"a scenario key other than {sorted(_UNSWEPT)} "
                                                "(the campaign owns seeds and runs)")
    return locate(mapping, key, source=source, field=field, error=CampaignError)


def _string(source: str, key: str, value: Any, empty: bool = False) -> str:
    if not isinstance(value, str) or (not empty and not value.strip()):
        raise CampaignError(source, key, value, "a string" if empty else "a non-empty string")
    return value


def _integer(source: str, key: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise CampaignError(source, key, value, f"an integer >= {minimum}")
    return value


def _quoted(key: Any) -> str:
    return key if isinstance(key, str) and re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(str(key))


def _label(overrides: tuple[tuple[str, Any], ...]) -> str:
    return ", ".join(f"{key}={_short(value)}" for key, value in overrides) if overrides else "base"


def _short(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}" if math.isfinite(value) else str(value)
    text = json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)
    if len(text) <= 40:
        return text
    return f"[{len(value)} items {hashlib.sha256(text.encode()).hexdigest()[:6]}]" if isinstance(value, list) \
        else f"{text[:30]}... {hashlib.sha256(text.encode()).hexdigest()[:6]}"
