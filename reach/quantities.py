"""Named collision-probability quantities per interval: what a reported number means.

Wherever a collision probability is reported there are two numbers per interval
``[t_k, t_{k+1}]`` (docs/reach.md), and a consumer (the RAU, Example 2's evaluation, a
report) must say which one a verdict rests on:

``estimate``
    From the Markov chain. It converges to Monte Carlo as the abstraction refines; it is
    not a bound. Tested tolerance: :data:`ESTIMATE_TOLERANCE`.
``upper_bound``
    From the sound weighted boxes (:func:`reach.reach_tube`): never below the probability
    of the continuous model. The default basis of "verified".

:func:`collision_quantities` turns a :class:`reach.FootprintCollision` into a
:class:`CollisionQuantities` holding one :class:`IntervalQuantity` of each kind.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from reach.errors import ReachConfigError
from reach.footprint import FootprintCollision

__all__ = [
    "QuantityName",
    "ESTIMATE_TOLERANCE",
    "ESTIMATE_KIND",
    "UPPER_BOUND_KIND",
    "IntervalQuantity",
    "CollisionQuantities",
    "collision_quantities",
]

QuantityName = Literal["estimate", "upper_bound"]
"""The two quantities: the chain's ``"estimate"`` and the sound ``"upper_bound"``."""

ESTIMATE_TOLERANCE = "L1 over the intervals <= 0.1 + 15% of the Monte Carlo interval sum"
"""The estimate's tolerance against Monte Carlo that the tests check (on 2.5 m x 1 m/s cells,
random straight and curved paths; the side car's interval sum within 25% on the default cells)."""

ESTIMATE_KIND = f"estimate (converges to Monte Carlo, tested {ESTIMATE_TOLERANCE})"
"""What an ``"estimate"`` means, as a report prints it."""

UPPER_BOUND_KIND = "sound upper bound"
"""What an ``"upper_bound"`` means, as a report prints it."""

_KINDS: dict[str, tuple[str, bool]] = {"estimate": (ESTIMATE_KIND, False), "upper_bound": (UPPER_BOUND_KIND, True)}


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class IntervalQuantity:
    """One named collision probability per participant and interval, with its meaning.

    Parameters
    ----------
    name : {"estimate", "upper_bound"}
        Which quantity.
    participants : tuple of str
        Participant names, one row each.
    per_interval : array_like, shape (n_participants, n_steps)
        Probability at a uniformly chosen instant of each interval, in [0, 1].
    per_time : array_like, shape (n_participants, n_steps + 1)
        Probability at the time points ``t_k``, in [0, 1].

    Attributes
    ----------
    kind : str
        :data:`ESTIMATE_KIND` or :data:`UPPER_BOUND_KIND`.
    sound : bool
        True for the upper bound (never below the true probability).
    """

    name: QuantityName
    participants: tuple[str, ...]
    per_interval: NDArray[np.float64]
    per_time: NDArray[np.float64]

    def __post_init__(self) -> None:
        if self.name not in _KINDS:
            raise ReachConfigError("name", self.name, "'estimate' or 'upper_bound'")
        object.__setattr__(self, "participants", tuple(str(p) for p in self.participants))
        n = len(self.participants)
        for field in ("per_interval", "per_time"):
            a = np.array(getattr(self, field), dtype=float)
            if a.ndim != 2 or a.shape[0] != n:
                raise ReachConfigError(field, a.shape, f"shape (n_participants = {n}, n)")
            if not np.all(np.isfinite(a)) or np.any(a < 0.0) or np.any(a > 1.0):
                raise ReachConfigError(field, a.shape, "probabilities in [0, 1]")
            a.setflags(write=False)
            object.__setattr__(self, field, a)
        if self.per_time.shape[1] != self.per_interval.shape[1] + 1:
            raise ReachConfigError("per_time", self.per_time.shape,
                                   f"{self.per_interval.shape[1] + 1} time points (one more than the intervals)")

    @property
    def kind(self) -> str:
        """What the number means (:data:`ESTIMATE_KIND` or :data:`UPPER_BOUND_KIND`)."""
        return _KINDS[self.name][0]

    @property
    def sound(self) -> bool:
        """True for the upper bound: never below the probability of the continuous model."""
        return _KINDS[self.name][1]

    @property
    def interval_sum(self) -> NDArray[np.float64]:
        """Sum over the intervals, per participant."""
        return self.per_interval.sum(axis=1)

    def any_participant(self) -> NDArray[np.float64]:
        """Per interval, the probability of a collision with any participant: ``min(1, sum over participants)``.

        For the upper bound this is the union bound, so it stays sound whatever the
        dependence between participants; for the estimate it is an approximation.
        """
        return np.minimum(self.per_interval.sum(axis=0), 1.0)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready record: name, kind, sound, participants, per-interval and per-time values."""
        return {
            "name": self.name,
            "kind": self.kind,
            "sound": self.sound,
            "participants": list(self.participants),
            "per_interval": self.per_interval.tolist(),
            "per_time": self.per_time.tolist(),
        }


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: identity equality
class CollisionQuantities:
    """The two collision quantities of one prediction, and which one a verdict rests on.

    Parameters
    ----------
    estimate : IntervalQuantity
        ``name == "estimate"``.
    upper_bound : IntervalQuantity
        ``name == "upper_bound"``, same participants and intervals.
    """

    estimate: IntervalQuantity
    upper_bound: IntervalQuantity

    def __post_init__(self) -> None:
        if not isinstance(self.estimate, IntervalQuantity) or self.estimate.name != "estimate":
            raise ReachConfigError("estimate", getattr(self.estimate, "name", self.estimate), "an IntervalQuantity named 'estimate'")
        if not isinstance(self.upper_bound, IntervalQuantity) or self.upper_bound.name != "upper_bound":
            raise ReachConfigError("upper_bound", getattr(self.upper_bound, "name", self.upper_bound),
                                   "an IntervalQuantity named 'upper_bound'")
        if (self.estimate.participants != self.upper_bound.participants
                or self.estimate.per_interval.shape != self.upper_bound.per_interval.shape):
            raise ReachConfigError("upper_bound", (self.upper_bound.participants, self.upper_bound.per_interval.shape),
                                   f"the estimate's participants and shape {self.estimate.per_interval.shape}")

    def quantity(self, basis: QuantityName = "upper_bound") -> IntervalQuantity:
        """The quantity named ``basis`` (default the sound upper bound)."""
        if basis == "estimate":
            return self.estimate
        if basis == "upper_bound":
            return self.upper_bound
        raise ReachConfigError("basis", basis, "'estimate' or 'upper_bound'")

    def below(self, threshold: float, basis: QuantityName = "upper_bound") -> bool:
        """True when, in every interval, the any-participant probability of ``basis`` is at most ``threshold``.

        Parameters
        ----------
        threshold : float
            Accepted collision probability per interval, in [0, 1].
        basis : {"upper_bound", "estimate"}
            The quantity the verdict rests on; "verified" should rest on the upper bound.
        """
        t = float(threshold)
        if not 0.0 <= t <= 1.0:
            raise ReachConfigError("threshold", threshold, "a probability in [0, 1]")
        return bool(np.all(self.quantity(basis).any_participant() <= t))

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready record of both quantities (:meth:`IntervalQuantity.as_dict`)."""
        return {"estimate": self.estimate.as_dict(), "upper_bound": self.upper_bound.as_dict()}


def collision_quantities(result: FootprintCollision) -> CollisionQuantities:
    """The named quantities of a footprint collision result (:func:`reach.footprint_collision`).

    Parameters
    ----------
    result : FootprintCollision
        Estimate (chains) and upper bound (tubes) per participant.
    """
    if not isinstance(result, FootprintCollision):
        raise ReachConfigError("result", type(result).__name__, "a FootprintCollision")
    return CollisionQuantities(
        IntervalQuantity("estimate", result.participants, result.estimate, result.estimate_time),
        IntervalQuantity("upper_bound", result.participants, result.upper_bound, result.upper_bound_time),
    )
