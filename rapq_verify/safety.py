"""Cell safety states and high-level actions of the local MDP (the paper's Section III)."""

from __future__ import annotations

from enum import Enum

__all__ = ["SafetyState", "Action"]


class SafetyState(str, Enum):
    """Safety state of a grid cell, :math:`\\mathcal{Z} = \\{un, sa, hr, lr, tg, cp\\}`.

    ``code`` is the state's integer index used in arrays (``np.int8`` safety maps).
    """

    UN = "un"  #: unsafe: occupied by an obstacle, or will eventually fail
    SA = "sa"  #: safe
    HR = "hr"  #: high risk: the safety mode likely cannot avoid a crash
    LR = "lr"  #: low risk: avoidable, with hard braking or a sudden turn
    TG = "tg"  #: terminal goal
    CP = "cp"  #: current position of the ego vehicle

    @property
    def code(self) -> int:
        """Integer index of the state (its position in the enumeration)."""
        return _CODES[self]

    @property
    def is_hazard(self) -> bool:
        """``un``, ``hr`` and ``lr``: a swept cell in one of these states is paid wherever the
        ego's footprint touches it; the others only where the ego's centre is
        (:attr:`rapq_verify.mdp.LocalMDP.swept_charged`)."""
        return self in _HAZARDS

    @classmethod
    def from_code(cls, code: int) -> "SafetyState":
        """The state whose :attr:`code` is ``code``."""
        return _STATES[int(code)]


_STATES = tuple(SafetyState)
_CODES = {state: index for index, state in enumerate(_STATES)}
_HAZARDS = frozenset({SafetyState.UN, SafetyState.HR, SafetyState.LR})


class Action(str, Enum):
    """High-level action: move one column forward, staying in the row or changing it.

    ``row_step`` is the intended change of row index (rows increase with the lateral
    coordinate ``y``, so *left* — towards ``+y`` when driving towards ``+x`` — is ``+1``).
    """

    STRAIGHT = "straight"
    LEFT = "left"
    RIGHT = "right"

    @property
    def row_step(self) -> int:
        """Intended change of row index."""
        return {"straight": 0, "left": 1, "right": -1}[self.value]

    @property
    def index(self) -> int:  # type: ignore[override]  # replaces str.index on purpose: a member is a column
        """Column of this action in Q arrays."""
        return _ACTIONS.index(self)


_ACTIONS = tuple(Action)
