"""Scripted baselines: policies with an SB3-style ``predict`` that a learned policy must beat, and the CS-PIBT shield."""

from __future__ import annotations

from typing import Any

from sb3_sacha.baselines.greedy import GreedyPolicy, greedy_actions
from sb3_sacha.baselines.pibt import PIBTPolicy, PIBTSwapPolicy, pibt_actions
from sb3_sacha.baselines.shield import ShieldedPolicy, shield_actions

#: The scripted baselines by name.
BASELINES: dict[str, type[GreedyPolicy] | type[PIBTPolicy]] = {"greedy": GreedyPolicy, "pibt": PIBTPolicy,
                                                                "pibt_swap": PIBTSwapPolicy}


def make_baseline(name: str, env: Any, seed: int | None = None) -> GreedyPolicy | PIBTPolicy:
    """The baseline ``name`` (a key of :data:`BASELINES`) bound to ``env``."""
    if name not in BASELINES:
        raise ValueError(f"unknown baseline {name!r}; choose from {', '.join(BASELINES)}")
    return BASELINES[name](env, seed=seed)


__all__ = [
    "BASELINES",
    "GreedyPolicy",
    "PIBTPolicy",
    "PIBTSwapPolicy",
    "ShieldedPolicy",
    "greedy_actions",
    "make_baseline",
    "pibt_actions",
    "shield_actions",
]
