"""What the command line needs before the numerical packages load (``--help`` stays fast).

The names of the shipped scenario and campaign files, and the value syntax of
``--set KEY=VALUE``. :mod:`rapq_verify.scenario_files` and :mod:`rapq_verify.campaign.spec`
use them from here: one place for each.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from typing import Any

__all__ = ["SHIPPED_SCENARIOS", "SHIPPED_CAMPAIGNS", "parse_value"]

_PAPER = ("highway", "overtaking")
SHIPPED_SCENARIOS: tuple[str, ...] = tuple(sorted(
    (f.name[:-len(".toml")] for f in resources.files("rapq_verify.scenarios").iterdir() if f.name.endswith(".toml")),
    key=lambda name: (name not in _PAPER, name)))
"""Names of the scenario files shipped in :mod:`rapq_verify.scenarios` (every ``*.toml`` there: the
paper's two first, then the others by name)."""

SHIPPED_CAMPAIGNS: tuple[str, ...] = ("highway-sweep", "fidelity")
"""Names of the campaign files shipped in :mod:`rapq_verify.campaigns`."""


def parse_value(text: str) -> Any:
    """A value given on the command line (``--set key=VALUE``): a TOML value (``0.2``, ``true``,
    ``[1, 2]``, ``"text"``), else the text itself (``constant`` for ``"constant"``)."""
    try:
        return tomllib.loads(f"value = {text}")["value"]
    except (tomllib.TOMLDecodeError, RecursionError):
        return text
