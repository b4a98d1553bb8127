"""Exact shortest-path distances to goals on a 4-connected grid (the basis of SACHA's heuristic maps, Sec. IV-A)."""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import shortest_path

from sb3_sacha.envs.instances import cells_to_indices, check_placement
from sb3_sacha.envs.kernels import bfs_distances

__all__ = ["free_cell_graph", "shortest_path_distances"]


def free_cell_graph(grid: np.ndarray) -> tuple[csr_matrix, np.ndarray]:
    """The free cells' 4-neighbour graph (upper-triangular, to be used undirected) and each cell's node id (-1 if blocked).

    Built without a Python loop: horizontal edges join free cells (r, c)-(r, c+1), vertical ones (r, c)-(r+1, c).
    """
    free = ~np.asarray(grid, dtype=bool)
    node = np.full(free.shape, -1, dtype=np.int32)
    node[free] = np.arange(np.count_nonzero(free), dtype=np.int32)
    horizontal = free[:, :-1] & free[:, 1:]
    vertical = free[:-1, :] & free[1:, :]
    src = np.concatenate((node[:, :-1][horizontal], node[:-1, :][vertical]))
    dst = np.concatenate((node[:, 1:][horizontal], node[1:, :][vertical]))
    n = int(np.count_nonzero(free))
    graph = coo_matrix((np.ones(len(src), dtype=np.float64), (src, dst)), shape=(n, n)).tocsr()
    return graph, node


def shortest_path_distances(grid: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """float32 (n, rows, cols): BFS distance from every cell to each goal; inf on obstacles and unreachable cells.

    ``goals`` is an (n, 2) integer array of free (row, col) cells; each distinct goal is searched once.
    """
    grid = np.asarray(grid, dtype=bool)
    goals = np.asarray(goals)
    if goals.ndim != 2 or goals.shape[1] != 2 or not np.issubdtype(goals.dtype, np.integer):
        raise ValueError(f"goals must be an (n, 2) integer array, got dtype {goals.dtype} shape {goals.shape}")
    out = np.full((len(goals), *grid.shape), np.inf, dtype=np.float32)
    if len(goals) == 0:
        return out
    check_placement(grid, "goal", goals.astype(np.int64))
    if bfs_distances is not None:
        bfs_distances(np.ascontiguousarray(~grid), goals.astype(np.int64), out)
        return out
    return _scipy_distances(grid, goals, out)


def _scipy_distances(grid: np.ndarray, goals: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Reference implementation with scipy's csgraph (used without numba, and to check the compiled BFS)."""
    graph, node = free_cell_graph(grid)
    unique_goals, inverse = np.unique(node.ravel()[cells_to_indices(goals, grid.shape)], return_inverse=True)
    dist = shortest_path(graph, method="D", directed=False, unweighted=True, indices=unique_goals)
    out.reshape(len(goals), -1)[:, node.ravel() >= 0] = dist[inverse.ravel()]
    return out
