"""Starts and goals with head-on encounters planted in narrow passages: a training distribution beyond the paper.

The last failures of the trained models at 64 agents are two-agent jams where a passage is one cell wide: two agents
face to face in a corridor, each on the other's way, or one agent in a dead end and the other at its mouth, wanting
in (benchmarks/suites/swaps). Uniform starts and goals plant such an encounter in few episodes, so a learner rarely
sees one. :class:`PlantedSwaps` draws instances where ``pairs`` of the agents start in such an encounter and the
others are drawn as :func:`~sb3_sacha.envs.instances.sample_instance` draws them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sb3_sacha.common.validation import is_integer
from sb3_sacha.envs.instances import _goals_in_components, _indices_to_cells, cell_neighbours, connected_components

__all__ = ["PlantedSwaps", "narrow_cells"]


def narrow_cells(grid: np.ndarray) -> np.ndarray:
    """Boolean mask of the free cells where two agents cannot pass each other: at most two free neighbours, and in no
    2 x 2 block of free cells (a corner of an open area has two free neighbours too, but lies in such a block)."""
    free = ~np.asarray(grid, dtype=bool)
    degree = cell_neighbours(~free)[1].reshape(free.shape)
    block = free[:-1, :-1] & free[1:, :-1] & free[:-1, 1:] & free[1:, 1:]  # block[r, c]: the 2 x 2 from (r, c) is free
    in_block = np.zeros_like(free)
    for dr in (0, 1):
        for dc in (0, 1):
            in_block[dr:dr + block.shape[0], dc:dc + block.shape[1]] |= block
    return free & (degree <= 2) & ~in_block


@dataclass(frozen=True)
class PlantedSwaps:
    """Uniform starts and goals, with ``pairs`` pairs of agents planted face to face in narrow passages.

    A pair is drawn as follows: a cell ``x`` of :func:`narrow_cells` and a free neighbour ``y`` of it, both not yet
    anyone's start; agent A starts on ``x``, agent B on ``y``. A's goal lies ``0..reach`` cells beyond ``y`` on a walk
    away from ``x`` (``y`` itself for 0), B's goal as far beyond ``x`` on a walk away from ``y``. Each walk stops early at
    a dead end or at a cell already someone's goal, so in a dead end B's goal may be ``x`` itself: A must leave it
    past B. The pairs are agents ``0, 1``, ``2, 3``, ...; fewer are planted when the map runs out of narrow cells. The
    other agents get distinct free starts and distinct free goals in their start's component, uniformly.

    Used as ``POMAPFEnv(..., instance_sampler=PlantedSwaps(4))``.

    :param pairs: the number of pairs planted (at most half the agents)
    :param reach: the greatest number of cells a goal lies beyond the partner's start
    """

    pairs: int = 4
    reach: int = 3

    def __post_init__(self) -> None:
        for name in ("pairs", "reach"):
            value = getattr(self, name)
            if not is_integer(value) or value < 0:
                raise ValueError(f"PlantedSwaps: {name} must be a whole number >= 0, got {value!r}")

    def __call__(self, grid: np.ndarray, n_agents: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """(n, 2) int64 starts and goals of ``n_agents`` agents on ``grid``, drawn from ``rng``."""
        grid = np.asarray(grid, dtype=bool)
        labels = connected_components(grid).ravel()
        free = np.flatnonzero(labels >= 0)
        if not is_integer(n_agents) or not 1 <= n_agents <= free.size:
            raise ValueError(f"n_agents must be an integer in [1, {free.size}] (the free cells), got {n_agents!r}")
        cols = grid.shape[1]
        neighbours, _ = cell_neighbours(grid)  # (cells, 4), -1 where no way
        taken_start = np.zeros(grid.size, dtype=bool)
        taken_goal = np.zeros(grid.size, dtype=bool)
        starts: list[int] = []
        goals: list[int] = []

        def walk(cell: int, previous: int, steps: int) -> int:
            """The end of a walk of up to ``steps`` cells from ``cell``, never back, never onto a goal taken."""
            for _ in range(steps):
                ahead = [c for c in neighbours[cell] if c >= 0 and c != previous and not taken_goal[c]]
                if not ahead:
                    break
                previous, cell = cell, int(ahead[rng.integers(len(ahead))])
            return cell

        candidates = rng.permutation(np.flatnonzero(narrow_cells(grid).ravel()))
        for x in candidates:
            if len(starts) + 2 > 2 * min(self.pairs, n_agents // 2):
                break
            x = int(x)
            if taken_start[x] or taken_goal[x]:
                continue
            sides = [c for c in neighbours[x] if c >= 0 and not taken_start[c] and not taken_goal[c]]
            if not sides:
                continue
            y = int(sides[rng.integers(len(sides))])
            taken_start[[x, y]] = True
            goal_a = walk(y, x, int(rng.integers(self.reach + 1)))
            taken_goal[goal_a] = True
            goal_b = walk(x, y, int(rng.integers(self.reach + 1)))
            if goal_b == goal_a:  # A's walk came round to x and B's took no step: B keeps its own start
                goal_b = y
            taken_goal[goal_b] = True
            starts += [x, y]
            goals += [goal_a, goal_b]
        rest = n_agents - len(starts)
        if rest:
            rest_starts = rng.choice(free[~taken_start[free]], size=rest, replace=False)
            open_goals = free[~taken_goal[free]]
            rest_goals = _goals_in_components(labels, open_goals, labels[rest_starts], rng)
            starts += rest_starts.tolist()
            goals += rest_goals.tolist()
        return _indices_to_cells(np.asarray(starts), cols), _indices_to_cells(np.asarray(goals), cols)
