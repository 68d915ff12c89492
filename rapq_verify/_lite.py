"""What the command line needs before the numerical packages load (``--help`` stays fast).

The names of the shipped scenario and campaign files, and the value syntax of
``--set KEY=VALUE``. :mod:`rapq_verify.scenario_files` and :mod:`rapq_verify.campaign.spec`
use them from here: one place for each.
"""

from __future__ import annotations

import tomllib
from typing import Any

__all__ = ["SHIPPED_SCENARIOS", "SHIPPED_CAMPAIGNS", "parse_value"]

SHIPPED_SCENARIOS: tuple[str, ...] = ("highway", "overtaking")
"""Names of the scenario files shipped in :mod:`rapq_verify.scenarios`."""

SHIPPED_CAMPAIGNS: tuple[str, ...] = ("highway-sweep", "fidelity")
"""Names of the campaign files shipped in :mod:`rapq_verify.campaigns`."""


def parse_value(text: str) -> Any:
    """A value given on the command line (``--set key=VALUE``): a TOML value (``0.2``, ``true``,
    ``[1, 2]``, ``"text"``), else the text itself (``constant`` for ``"constant"``)."""
    try:
        return tomllib.loads(f"value = {text}")["value"]
    except (tomllib.TOMLDecodeError, RecursionError):
        return text
