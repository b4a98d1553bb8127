"""Checks of arguments shared by the package: integers (a Python or numpy integer, never a bool or a float) and
choices among named options.

Each check returns the value (an integer as a Python ``int``) or raises ``error`` (ValueError by default) with the
message ``"{name} must be ..., got {value!r}"``; ``name`` carries any prefix the caller's messages use
(``"POMAPFEnv: num_agents"``).
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from typing import TypeVar

T = TypeVar("T")

__all__ = ["check_choice", "check_int_at_least", "check_non_negative_int", "check_positive_int", "is_integer"]


def is_integer(value: object) -> bool:
    """Whether ``value`` is an integer (``int`` or a numpy integer), not a bool."""
    return not isinstance(value, bool) and isinstance(value, numbers.Integral)


def _checked(name: str, value: object, low: int, wanted: str, error: type[Exception]) -> int:
    if not is_integer(value) or value < low:  # type: ignore[operator]
        raise error(f"{name} must be {wanted}, got {value!r}")
    return int(value)  # type: ignore[call-overload]


def check_positive_int(name: str, value: object, error: type[Exception] = ValueError) -> int:
    """``value`` as an int if it is an integer >= 1: ``"{name} must be a positive integer, got {value!r}"`` otherwise."""
    return _checked(name, value, 1, "a positive integer", error)


def check_non_negative_int(name: str, value: object, error: type[Exception] = ValueError) -> int:
    """``value`` as an int if it is an integer >= 0: ``"{name} must be a non-negative integer, got {value!r}"`` otherwise."""
    return _checked(name, value, 0, "a non-negative integer", error)


def check_int_at_least(name: str, value: object, low: int, error: type[Exception] = ValueError) -> int:
    """``value`` as an int if it is an integer >= ``low``: ``"{name} must be an integer >= {low}, got {value!r}"``
    otherwise."""
    return _checked(name, value, low, f"an integer >= {low}", error)


def check_choice(name: str, value: T, choices: Sequence[T], error: type[Exception] = ValueError) -> T:
    """``value`` if it is one of ``choices``: ``"{name} must be one of {choices}, got {value!r}"`` otherwise."""
    if value not in choices:
        raise error(f"{name} must be one of {tuple(choices)}, got {value!r}")
    return value
