"""Errors raised by :mod:`rapq_verify`.

Every error derives from :class:`VerifyError` and also from the built-in exception
that matches its meaning, so callers can catch either
(``except rapq_verify.errors.ConfigError`` or ``except ValueError``).
"""

from __future__ import annotations

__all__ = [
    "VerifyError",
    "ConfigError",
    "SolverError",
    "RangeError",
]


class VerifyError(Exception):
    """Base class of every error raised by rapq-verify."""


class ConfigError(VerifyError, ValueError):
    """A model, setting or input value is invalid.

    Parameters
    ----------
    field : str
        Name of the offending parameter (dotted path for nested configs).
    value : object
        The value that was given.
    expected : str
        What would have been accepted.
    """

    def __init__(self, field: str, value: object, expected: str) -> None:
        self.field = field
        self.value = value
        self.expected = expected
        super().__init__(f"{field} = {_short(value)}: expected {expected}")


class SolverError(VerifyError, RuntimeError):
    """A solver failed, or returned an answer that failed verification.

    Parameters
    ----------
    message : str
        What went wrong.
    solver : str
        Name of the solver (e.g. ``"convex-exact/CLARABEL"``).
    status : str
        The solver's own status string, or ``"certificate"`` when the solver claimed
        success but the Bellman-residual certificate rejected its answer.
    """

    def __init__(self, message: str, *, solver: str, status: str) -> None:
        self.solver = solver
        self.status = status
        super().__init__(f"{solver} ({status}): {message}")


class RangeError(SolverError):
    """An instance's numerical range cannot be represented by a floating-point solver.

    Raised before solving, with the range that was found.
    """

    def __init__(self, message: str, *, solver: str, log_range: float) -> None:
        self.log_range = log_range
        super().__init__(message, solver=solver, status="range")


class Text(str):
    """A value that an error shows as its text, unquoted (``sweep = 30600 variants``), not as a repr.

    (A helper of the errors' messages, not an error: left out of ``__all__``.)
    """

    def __repr__(self) -> str:
        return str(self)


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."
