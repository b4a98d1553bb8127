"""PIBT's dynamic agent priorities (Okumura et al., IJCAI 2019 / AIJ 2022), shared by the planners and the environment.

At an episode's start every agent gets a distinct fractional part ``eps_i in [0, 1)``: its distance to its goal over
the largest one plus one (farther agents first), ties broken by a random draw or by agent index. At every step an
agent off its goal adds 1, and an agent on its goal goes back to ``eps_i``. The planners
(:class:`~sb3_sacha.baselines.pibt.PIBTPriorities`) and the environment's priority observation
(``heuristic_norm="relative_distance_priority"``, docs/environment.md) both follow this rule.
"""

from __future__ import annotations

import numpy as np

__all__ = ["initial_priorities", "update_priorities"]


def initial_priorities(goal_distances: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
    """PIBT's fractional parts ``eps`` in [0, 1): farther agents (``goal_distances``, (n,)) first, ties random
    with ``rng`` (else by agent index, lower first)."""
    d = np.asarray(goal_distances, dtype=np.float64)
    if d.ndim != 1 or not np.isfinite(d).all() or (d < 0).any():
        raise ValueError(f"goal_distances must be a 1-D array of finite non-negative numbers, got {d!r}")
    n = len(d)
    tie = rng.random(n) if rng is not None else (n - np.arange(n)) / (n + 1.0)
    return (d + tie) / (d.max(initial=0.0) + 1.0)


def update_priorities(priorities: np.ndarray, base: np.ndarray, on_goal: np.ndarray) -> np.ndarray:
    """One step of PIBT's rule: +1 for an agent off its goal, back to its fractional part ``base`` on it."""
    return np.where(np.asarray(on_goal, dtype=bool), base, np.asarray(priorities, dtype=np.float64) + 1.0)
