"""One palette for every picture rapq-verify draws: the reports, the campaign report, the
recordings and the notebooks.

Colours are hex strings (matplotlib takes them as they are); :func:`rgba` gives the
``(r, g, b, a)`` bytes Rerun takes. The safety states keep one colour everywhere, the two
planner variants and the three Example 2 policies likewise, so a reader who learnt them in
one figure reads them in all. Colour-blind safe choices (Okabe and Ito's palette) for the
categories; the safety states use a light/dark ramp so that they stay distinct in grey.

Kept free of heavy imports: the command line and the recording import it.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Mapping

__all__ = ["SAFETY", "SAFETY_LABEL", "VARIANT", "VARIANTS", "POLICY", "EVENT", "EGO", "TRAFFIC", "PLAN",
           "WITNESS", "FCU_WITNESS", "THRESHOLD", "MODULE", "variant_colour", "rgba"]

# Okabe & Ito (2008), "Color Universal Design"
_BLUE, _ORANGE, _GREEN, _VERMILION = "#0072B2", "#E69F00", "#009E73", "#D55E00"
_SKY, _PURPLE, _YELLOW, _BLACK = "#56B4E9", "#CC79A7", "#F0E442", "#000000"

SAFETY: Mapping[str, str] = MappingProxyType({
    "un": "#3b3b3b",    # unsafe: off the road, a vehicle's body (dark)
    "sa": "#f4f4f4",    # safe (almost white)
    "hr": _VERMILION,   # high risk
    "lr": "#f5c77e",    # low risk (light orange)
    "tg": _GREEN,       # goal cells
    "cp": _BLUE,        # the ego's current cell
})
"""Colour of each cell safety state (:class:`rapq_verify.safety.SafetyState` values)."""

SAFETY_LABEL: Mapping[str, str] = MappingProxyType({
    "un": "un: unsafe", "sa": "sa: safe", "hr": "hr: high risk", "lr": "lr: low risk", "tg": "tg: target (goal)",
    "cp": "cp: current position (ego)"})

VARIANT: Mapping[str, str] = MappingProxyType({"averse": _BLUE, "neutral": _ORANGE})
"""Example 1's planner variants: risk averse (the scenario's alpha) and risk neutral (alpha = 0)."""

VARIANTS: tuple[str, ...] = (_BLUE, _ORANGE, _GREEN, _PURPLE, _SKY, _VERMILION, _YELLOW, "#7f7f7f")
"""Colours of the variants of a campaign, in order (cycled)."""

POLICY: Mapping[str, str] = MappingProxyType({"planner": _BLUE, "always_overtake": _VERMILION,
                                               "never_overtake": _GREEN})
"""Example 2's three policies."""

EVENT: Mapping[str, str] = MappingProxyType({"env": "#9a9a9a", "pl": _BLUE, "rpl": _VERMILION})
"""The hybrid automaton's transitions: environment update, plan, replan."""

EGO, TRAFFIC, PLAN = _BLUE, "#4d4d4d", "#222222"
WITNESS = "#C2185B"          # a collision (deep magenta: distinct from every category above)
FCU_WITNESS = _PURPLE        # an infeasible FCU check's witness
THRESHOLD = _VERMILION       # a probability threshold line

MODULE: Mapping[str, str] = MappingProxyType({
    "rau": _SKY, "plan": _BLUE, "fcu": _PURPLE, "other": "#bdbdbd",
    "planner_other": "#9ecae1", "baselines": _ORANGE, "evaluate": _GREEN})
"""The computation-time figures' module segments."""


def variant_colour(index: int, name: str | None = None) -> str:
    """The colour of a variant: its own for ``"averse"`` / ``"neutral"``, else by position."""
    if name is not None and name in VARIANT:
        return VARIANT[name]
    return VARIANTS[index % len(VARIANTS)]


def rgba(colour: str, alpha: int = 255) -> tuple[int, int, int, int]:
    """``(r, g, b, a)`` bytes of a ``#rrggbb`` colour, for Rerun.

    Raises
    ------
    ValueError
        ``colour`` is not ``#rrggbb`` or ``alpha`` is not in 0..255.
    """
    if not (isinstance(colour, str) and len(colour) == 7 and colour[0] == "#"):
        raise ValueError(f"colour = {colour!r}: expected '#rrggbb'")
    if not (isinstance(alpha, int) and 0 <= alpha <= 255):
        raise ValueError(f"alpha = {alpha!r}: expected an integer in 0..255")
    r, g, b = (int(colour[i:i + 2], 16) for i in (1, 3, 5))
    return (r, g, b, alpha)
