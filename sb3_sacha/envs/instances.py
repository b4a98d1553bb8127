"""MAPF instances on a grid: connected components, validation and uniform random sampling of starts and goals."""

from __future__ import annotations

from typing import SupportsInt, cast

import numpy as np
from scipy import ndimage

from sb3_sacha.common.validation import is_integer
from sb3_sacha.envs.config import ACTION_DELTAS
from sb3_sacha.envs.maps import SeedLike

__all__ = ["cell_neighbours", "cells_to_indices", "check_placement", "connected_components", "sample_instance",
           "validate_instance"]

#: 4-connectivity structuring element for scipy.ndimage.label.
_FOUR_CONNECTED = ndimage.generate_binary_structure(2, 1)


def connected_components(grid: np.ndarray) -> np.ndarray:
    """int32 component labels (0, 1, ...) of the free cells under 4-connectivity; -1 on obstacles."""
    labels, _ = ndimage.label(~np.asarray(grid, dtype=bool), structure=_FOUR_CONNECTED)
    return (labels - 1).astype(np.int32)


def cell_neighbours(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(cells, 4) flat ids of each cell's free 4-neighbours in action order up, down, left, right (-1 padded, -1
    everywhere for an obstacle) and (cells,) their number."""
    grid = np.asarray(grid, dtype=bool)
    rows, cols = grid.shape
    r, c = np.divmod(np.arange(grid.size, dtype=np.int64), cols)
    moves = np.array(ACTION_DELTAS[:4], dtype=np.int64)  # STAY is last
    nr, nc = r[:, None] + moves[None, :, 0], c[:, None] + moves[None, :, 1]
    usable = (nr >= 0) & (nr < rows) & (nc >= 0) & (nc < cols)
    nr, nc = np.clip(nr, 0, rows - 1), np.clip(nc, 0, cols - 1)
    usable &= ~grid[nr, nc] & ~grid.ravel()[:, None]
    neighbours = np.where(usable, nr * cols + nc, -1)
    return np.ascontiguousarray(neighbours), usable.sum(axis=1).astype(np.int64)


def cells_to_indices(cells: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Row-major linear indices of (n, 2) in-bounds (row, col) cells."""
    return np.ravel_multi_index((cells[:, 0], cells[:, 1]), shape)


def _indices_to_cells(indices: np.ndarray, cols: int) -> np.ndarray:
    """(n, 2) int64 (row, col) cells of row-major linear indices."""
    return np.stack(np.divmod(indices.astype(np.int64), cols), axis=1)


# ------------------------------------------------------------------------------------------------------- validation
def _check_cells(name: str, cells: object) -> np.ndarray:
    """``cells`` as an (n, 2) integer array with n >= 1, or ValueError."""
    array = np.asarray(cells)
    if array.ndim != 2 or array.shape[1] != 2 or len(array) < 1 or not np.issubdtype(array.dtype, np.integer):
        raise ValueError(f"{name} must be an (n, 2) integer array with n >= 1, got dtype {array.dtype} shape {array.shape}")
    return array.astype(np.int64)


def _fail_first(bad: np.ndarray, cells: np.ndarray, message: str) -> None:
    """ValueError naming the first agent flagged in ``bad``, if any (``message`` takes ``{i}`` and ``{cell}``)."""
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(message.format(i=i, cell=tuple(int(v) for v in cells[i])))


def check_placement(grid: np.ndarray, name: str, cells: np.ndarray) -> np.ndarray:
    """Linear indices of ``cells``; ValueError for a cell outside the map or on an obstacle."""
    rows, cols = grid.shape
    outside = (cells[:, 0] < 0) | (cells[:, 0] >= rows) | (cells[:, 1] < 0) | (cells[:, 1] >= cols)
    _fail_first(outside, cells, f"agent {{i}}: {name} {{cell}} is outside the {rows}x{cols} map")
    indices = cells_to_indices(cells, grid.shape)
    _fail_first(grid.ravel()[indices], cells, f"agent {{i}}: {name} {{cell}} is on an obstacle")
    return indices


def _check_distinct(name: str, cells: np.ndarray, indices: np.ndarray) -> None:
    """ValueError naming two agents that share a cell."""
    _, first, inverse = np.unique(indices, return_index=True, return_inverse=True)
    owner = first[inverse.ravel()]
    duplicate = owner != np.arange(len(indices))
    if duplicate.any():
        i = int(np.flatnonzero(duplicate)[0])
        cell = tuple(int(v) for v in cells[i])
        raise ValueError(f"agents {int(owner[i])} and {i} share the {name} {cell}")


def validate_instance(grid: np.ndarray, starts: np.ndarray, goals: np.ndarray) -> None:
    """Check a MAPF instance; ValueError naming the agent and cell of the first problem found."""
    grid = np.asarray(grid)
    if grid.ndim != 2 or grid.dtype != bool:
        raise ValueError(f"grid must be a 2-D bool array, got dtype {grid.dtype} shape {grid.shape}")
    starts, goals = _check_cells("starts", starts), _check_cells("goals", goals)
    if len(starts) != len(goals):
        raise ValueError(f"{len(starts)} starts but {len(goals)} goals")
    n_free = int(grid.size - np.count_nonzero(grid))
    if len(starts) > n_free:
        raise ValueError(f"{len(starts)} agents but the map has only {n_free} free cells")
    start_idx, goal_idx = check_placement(grid, "start", starts), check_placement(grid, "goal", goals)
    _check_distinct("start", starts, start_idx)
    _check_distinct("goal", goals, goal_idx)
    labels = connected_components(grid).ravel()
    unreachable = labels[start_idx] != labels[goal_idx]
    if unreachable.any():
        i = int(np.flatnonzero(unreachable)[0])
        raise ValueError(f"agent {i}: goal {tuple(goals[i].tolist())} is unreachable from start {tuple(starts[i].tolist())}")


# --------------------------------------------------------------------------------------------------------- sampling
def _check_n_agents(n_agents: object, n_free: int) -> int:
    if not is_integer(n_agents) or not 1 <= n_agents <= n_free:  # type: ignore[operator]
        raise ValueError(f"n_agents must be an integer in [1, {n_free}] (the free cells), got {n_agents!r}")
    return int(cast(SupportsInt, n_agents))


def _goals_in_components(
    labels: np.ndarray, free: np.ndarray, agent_labels: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """For each agent, a distinct goal drawn uniformly without replacement among its component's free cells.

    The free cells are shuffled, then stably grouped by component, so each component's cells form a contiguous,
    uniformly ordered block; the k agents of a component take the first k cells of its block.
    """
    shuffled = rng.permutation(free)
    blocks = shuffled[np.argsort(labels[shuffled], kind="stable")]
    block_start = np.concatenate(([0], np.cumsum(np.bincount(labels[free]))[:-1]))
    order = np.argsort(agent_labels, kind="stable")
    sorted_labels = agent_labels[order]
    rank = np.arange(len(order)) - np.searchsorted(sorted_labels, sorted_labels)
    goal_idx = np.empty(len(order), dtype=np.int64)
    goal_idx[order] = blocks[block_start[sorted_labels] + rank]
    return goal_idx


def sample_instance(
    grid: np.ndarray, n_agents: int, rng: SeedLike = None, components: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Uniformly random distinct starts, and distinct goals each in its start's connected component.

    Goals are drawn uniformly without replacement among the free cells of each start's component; the starts of a
    component are distinct cells of it, so it always holds enough goals. ``components`` (from
    :func:`connected_components`) may be passed to skip recomputing it. Returns int64 (n, 2) (row, col) arrays.
    """
    grid = np.asarray(grid, dtype=bool)
    labels = connected_components(grid) if components is None else np.asarray(components)
    if labels.shape != grid.shape:
        raise ValueError(f"components has shape {labels.shape}, the grid {grid.shape}")
    labels = labels.ravel()
    free = np.flatnonzero(labels >= 0)
    n_agents = _check_n_agents(n_agents, len(free))
    rng = np.random.default_rng(rng)
    start_idx = rng.choice(free, size=n_agents, replace=False)
    goal_idx = _goals_in_components(labels, free, labels[start_idx], rng)
    cols = grid.shape[1]
    return _indices_to_cells(start_idx, cols), _indices_to_cells(goal_idx, cols)
