"""Errors raised by :mod:`hybrid`.

Every error derives from :class:`HybridError` and from the matching built-in exception.
"""

from __future__ import annotations

__all__ = ["HybridError", "HybridConfigError", "LQRDesignError", "MembershipError"]


class HybridError(Exception):
    """Base class of every error raised by the hybrid package."""


class HybridConfigError(HybridError, ValueError):
    """A model parameter or input is invalid; names the field, the value and what was expected."""

    def __init__(self, field: str, value: object, expected: str) -> None:
        self.field = field
        self.value = value
        self.expected = expected
        text = repr(value)
        if len(text) > 80:
            text = text[:77] + "..."
        super().__init__(f"{field} = {text}: expected {expected}")


class LQRDesignError(HybridConfigError):
    """An LQR problem has no stabilising solution (singular weight, non-stabilisable pair, ...)."""


class MembershipError(HybridError, RuntimeError):
    """A zonotope-membership linear program did not solve; ``status`` is the solver's code."""

    def __init__(self, message: str, status: int) -> None:
        self.status = status
        super().__init__(message)
