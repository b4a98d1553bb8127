"""The public read-only view of the live state of one MAPF instance, as baselines, the shield and rendering read it.

:meth:`POMAPFEnv.instance_views() <sb3_sacha.envs.POMAPFEnv.instance_views>` gives one view,
:meth:`AgentVecEnv.instance_views() <sb3_sacha.envs.AgentVecEnv.instance_views>` one per instance; the rows of a
view are its slice of the environment's :class:`~sb3_sacha.envs.layout.RowLayout` (``env.layout``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sb3_sacha.envs.config import PRIORITY_NORMS
from sb3_sacha.envs.engine import Instance
from sb3_sacha.envs.episodes import BatchedEpisodes

__all__ = ["InstanceView", "batch_views"]


@dataclass(frozen=True)
class InstanceView:
    """The state of one instance at one step: its rows, map, goals, distance maps and the agents' cells.

    :param index: the instance's index in its environment (0 for a :class:`~sb3_sacha.envs.POMAPFEnv`).
    :param rows: the instance's rows (its agents) in the environment's row layout.
    :param instance: the instance (grid, starts, goals, goal-distance maps); the same object for a whole episode.
    :param positions: (agents, 2) the agents' current cells (row, col).
    :param step: the step of the instance's current episode (0 right after a reset).
    :param priorities: (agents,) the priorities the agents observe (PIBT's rule, :mod:`sb3_sacha.envs.priorities`)
        when the environment's observation shows them (``heuristic_norm="relative_distance_priority"``), else None.
        Planners bound to such an environment plan with them, so that what an agent sees matches how they rank it.
    """

    index: int
    rows: slice
    instance: Instance
    positions: np.ndarray
    step: int
    priorities: np.ndarray | None = None

    @property
    def grid(self) -> np.ndarray:
        """(rows, cols) bool obstacle grid."""
        return self.instance.grid

    @property
    def goals(self) -> np.ndarray:
        """(agents, 2) goal cells (row, col)."""
        return self.instance.goals

    @property
    def distances(self) -> np.ndarray:
        """(agents, rows, cols) shortest-path distance of every cell to each agent's goal (inf where unreachable)."""
        return self.instance.distances

    @property
    def num_agents(self) -> int:
        return self.instance.num_agents

    @property
    def on_goal(self) -> np.ndarray:
        """(agents,) whether each agent stands on its goal."""
        return (self.positions == self.instance.goals).all(axis=1)


def batch_views(batch: BatchedEpisodes, indices: Sequence[int] | None = None) -> list[InstanceView]:
    """Views of the instances ``indices`` (default: all) of ``batch``, with their rows in the batch's layout.

    :param batch: the episodes whose instances are viewed.
    :param indices: instance indices; None means every instance.
    """
    world = batch.world
    if not world.instances:
        raise RuntimeError("call reset() first: the environment has no instance yet")
    positions = world.positions()
    observed = world.heuristic_norm in PRIORITY_NORMS
    indices = range(world.num_instances) if indices is None else indices
    views = []
    for b in indices:
        rows = world.layout.slice(b)
        priorities = world.priority[rows].copy() if observed else None
        views.append(InstanceView(int(b), rows, world.instances[b], positions[rows], int(batch.steps[b]), priorities))
    return views
