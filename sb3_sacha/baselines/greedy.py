"""The scripted shortest-path baseline: every agent steps downhill on its own BFS distance map.

It ignores the other agents except for not stepping into a cell one of them stands in, so it deadlocks in
corridors and around other agents' goals; it is the floor that a learned policy has to beat.
"""

from __future__ import annotations

import numpy as np

from sb3_sacha.baselines.binding import InstanceView, ScriptedPolicy
from sb3_sacha.envs.config import ACTION_DELTAS, N_ACTIONS, STAY

__all__ = ["GreedyPolicy", "greedy_actions"]

_DELTAS = np.array(ACTION_DELTAS, dtype=np.int64)  # (5, 2), STAY last
_MOVES = N_ACTIONS - 1  # the four move actions come first


def greedy_actions(
    grid: np.ndarray,
    distances: np.ndarray,
    positions: np.ndarray,
    occupied: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """(n,) int64 greedy actions of the agents of one instance, vectorised over agents.

    Each agent moves to the 4-neighbour with the smallest distance to its goal if that is strictly smaller than
    its current distance, else stays (on its goal, or with no improving move). Ties go to the first action in
    the order up, down, left, right, or to a uniformly random one among them with ``rng``. An agent whose chosen
    cell is occupied by another agent waits instead, and of several agents choosing the same free cell only the
    lowest-indexed one moves, so the joint action never collides.

    :param grid: (rows, cols) bool obstacle grid.
    :param distances: (n, rows, cols) distance of every cell to each agent's goal (inf where blocked).
    :param positions: (n, 2) current (row, col) cells.
    :param occupied: (rows, cols) bool grid of the cells agents stand in; computed from ``positions`` if None.
    :param rng: random tie breaking among equally good moves; None breaks ties by action order.
    """
    grid = np.asarray(grid, dtype=bool)
    distances = np.asarray(distances)
    positions = np.asarray(positions, dtype=np.int64).reshape(-1, 2)
    n = len(positions)
    if distances.shape != (n, *grid.shape):
        raise ValueError(f"distances must have shape {(n, *grid.shape)}, got {distances.shape}")
    if occupied is None:
        occupied = np.zeros(grid.shape, dtype=bool)
        occupied[positions[:, 0], positions[:, 1]] = True
    else:
        occupied = np.asarray(occupied, dtype=bool)
    # Gather the distances of the 5 candidate cells; cells off the map or on obstacles count as inf (this is
    # padding the maps with inf without copying them: O(n) per call, not O(n * rows * cols)).
    cells = positions[:, None, :] + _DELTAS[None, :, :]  # (n, 5, 2)
    r, c = cells[..., 0], cells[..., 1]
    inside = (r >= 0) & (r < grid.shape[0]) & (c >= 0) & (c < grid.shape[1])
    r, c = np.clip(r, 0, grid.shape[0] - 1), np.clip(c, 0, grid.shape[1] - 1)
    values = np.where(inside & ~grid[r, c], distances[np.arange(n)[:, None], r, c], np.inf)  # (n, 5)
    moves, current = values[:, :_MOVES], values[:, STAY]
    if rng is None:
        best = moves.argmin(axis=1)  # first minimum: action order
    else:
        is_min = moves == moves.min(axis=1, keepdims=True)
        best = np.where(is_min, rng.random(moves.shape), -1.0).argmax(axis=1)
    rows = np.arange(n)
    actions = np.where(moves[rows, best] < current, best, STAY)
    target = cells[rows, actions]  # on the map: an improving move never leaves it
    actions[(actions != STAY) & occupied[target[:, 0], target[:, 1]]] = STAY
    # of several agents moving into the same free cell, the first (lowest index) goes and the others wait; waiting
    # agents keep cells nobody moves into (occupied cells are never targets), so one pass leaves no conflict
    movers = np.flatnonzero(actions != STAY)
    linear = target[movers, 0] * grid.shape[1] + target[movers, 1]
    _, first = np.unique(linear, return_index=True)
    contested = np.ones(len(movers), dtype=bool)
    contested[first] = False
    actions[movers[contested]] = STAY
    return actions.astype(np.int64)


class GreedyPolicy(ScriptedPolicy):
    """The greedy shortest-path policy (:func:`greedy_actions`) with an SB3 model's ``predict`` interface.

    This is a privileged scripted policy: it reads the environment's state (map, goal distance maps, agent
    positions) at every call and ignores the observation it is given, so it must be bound to the environment
    that produced that observation.

    :param env: a :class:`~sb3_sacha.envs.POMAPFEnv` (``predict`` returns (n,) actions, one per agent) or an
        :class:`~sb3_sacha.envs.AgentVecEnv` (``predict`` returns (num_envs,) actions, one per row); gymnasium
        and VecEnv wrappers around either are unwrapped.
    :param seed: seed of the random tie breaking used by ``predict(..., deterministic=False)``.
    """

    def instance_actions(self, view: InstanceView, deterministic: bool, episode_start: np.ndarray | None) -> np.ndarray:
        """Greedy actions of one instance; ties by action order, or at random when not ``deterministic``."""
        return greedy_actions(view.grid, view.distances, view.positions,
                              rng=None if deterministic else self.rng)
