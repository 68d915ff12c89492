"""The verdict of a scenario's results: one judgement for the exit code and the report.

Each scenario kind judges its own results (:attr:`rapq_verify.kinds.ScenarioKind.judge`,
e.g. :func:`rapq_verify.plugins.highway.judge_highway`): :func:`judge` finds the kind of
a result by its type and returns its :class:`Judgement`, *verified*, *violated* (with
the witness) or *failed*.

Exit codes: 0 verified, 1 violated, 2 failed.
"""

from __future__ import annotations

import builtins
from dataclasses import dataclass, field
from typing import Any, Literal, Mapping

from .kinds import kind_of

__all__ = ["Judgement", "judge", "n_noun"]

_CODES = {"verified": 0, "violated": 1, "failed": 2}


@dataclass(frozen=True, slots=True)
class Judgement:
    """A verdict, its one-line summary, the property checked and the witness.

    ``extra`` holds further report entries (Example 1: ``first_infeasible``).
    """

    status: Literal["verified", "violated", "failed"]
    summary: str
    property: str
    witness: dict | None
    extra: Mapping[str, Any] = field(default_factory=dict)

    @builtins.property  # the builtin: the field `property` (the property checked) shadows the name here
    def code(self) -> int:
        """The exit code: 0 verified, 1 violated, 2 failed."""
        return _CODES[self.status]

    def report_entry(self) -> dict:
        """The ``verdict`` section of a report."""
        return {"status": self.status, "property": self.property, "witness": self.witness, **self.extra}


def judge(result: object) -> Judgement:
    """Judge a scenario's result by its kind (:func:`rapq_verify.kinds.kind_of`; see the module docstring)."""
    return kind_of(result).judge(result)


def n_noun(count: int, noun: str) -> str:
    """``"1 run"``, ``"2 runs"``: a count and its noun, plural when it is not 1.

    Parameters
    ----------
    count : int
    noun : str
        The singular.
    """
    return f"{count} {noun}" + ("" if count == 1 else "s")
