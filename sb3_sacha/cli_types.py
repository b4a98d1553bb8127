"""argparse value types shared by the command-line tools: one message per kind of bad value."""

from __future__ import annotations

import argparse
import math

__all__ = ["agent_index", "int_list", "map_name_list", "positive_float", "positive_int"]


def _integer_at_least(text: str, low: int, what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1."""
    return _integer_at_least(text, 1, "a positive integer")


def agent_index(text: str) -> int:
    """An integer >= 0 naming an agent."""
    return _integer_at_least(text, 0, "an agent index (0, 1, ...)")


def positive_float(text: str) -> float:
    """A finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def int_list(text: str) -> list[int]:
    """Comma-separated positive integers, duplicates dropped (``4,4`` is one setting)."""
    return list(dict.fromkeys(positive_int(part) for part in text.split(",") if part.strip()))


def map_name_list(text: str) -> list[str]:
    """Comma-separated map names without ``.map``, duplicates dropped (``m,m.map`` is one map)."""
    names = [part.strip() for part in text.split(",") if part.strip()]
    return list(dict.fromkeys(name[: -len(".map")] if name.endswith(".map") else name for name in names))
