"""Tests of sb3_sacha.envs.heuristics: exact BFS distances to goals."""

from __future__ import annotations

from collections import deque
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_sacha.envs.heuristics import free_cell_graph, shortest_path_distances
from sb3_sacha.envs.maps import load_map, random_grid, read_scen


def reference_bfs(grid: np.ndarray, goal: tuple[int, int]) -> np.ndarray:
    """Plain deque BFS from ``goal`` over free 4-neighbours."""
    rows, cols = grid.shape
    dist = np.full(grid.shape, np.inf)
    dist[goal] = 0
    queue = deque([goal])
    while queue:
        r, c = queue.popleft()
        for nr, nc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if 0 <= nr < rows and 0 <= nc < cols and not grid[nr, nc] and dist[nr, nc] == np.inf:
                dist[nr, nc] = dist[r, c] + 1
                queue.append((nr, nc))
    return dist


@settings(max_examples=200, deadline=None)
@given(
    rows=st.integers(1, 14),
    cols=st.integers(1, 14),
    density=st.sampled_from([0.0, 0.2, 0.4, 0.6]),
    seed=st.integers(0, 2**32 - 1),
    n_goals=st.integers(1, 6),
)
def test_matches_reference_bfs(rows: int, cols: int, density: float, seed: int, n_goals: int) -> None:
    grid = random_grid(rows, cols, density, seed)
    free = np.argwhere(~grid)
    if len(free) == 0:
        grid[0, 0] = False
        free = np.argwhere(~grid)
    goals = free[np.random.default_rng(seed).integers(0, len(free), n_goals)]  # duplicates allowed
    dist = shortest_path_distances(grid, goals)
    assert dist.dtype == np.float32 and dist.shape == (n_goals, rows, cols)
    for i, goal in enumerate(goals):
        np.testing.assert_array_equal(dist[i], reference_bfs(grid, tuple(goal)))


def test_inf_on_obstacles_and_unreachable_cells() -> None:
    grid = np.array(
        [
            [0, 0, 1, 0],
            [0, 0, 1, 0],
            [1, 1, 1, 0],
        ],
        dtype=bool,
    )
    dist = shortest_path_distances(grid, np.array([[0, 0], [2, 3]]))
    np.testing.assert_array_equal(dist[0], [[0, 1, np.inf, np.inf], [1, 2, np.inf, np.inf], [np.inf] * 4])
    np.testing.assert_array_equal(dist[1], [[np.inf, np.inf, np.inf, 2], [np.inf, np.inf, np.inf, 1], [np.inf] * 3 + [0]])


def test_paths_go_around_walls() -> None:
    grid = np.array(
        [
            [0, 1, 0],
            [0, 1, 0],
            [0, 0, 0],
        ],
        dtype=bool,
    )
    dist = shortest_path_distances(grid, np.array([[0, 0]]))[0]
    assert dist[0, 2] == 6 and dist[2, 1] == 3


def test_duplicate_goals_give_identical_layers() -> None:
    grid = random_grid(10, 10, 0.3, 0)
    free = np.argwhere(~grid)
    goals = free[[0, 3, 0, 3, 0]]
    dist = shortest_path_distances(grid, goals)
    np.testing.assert_array_equal(dist[0], dist[2])
    np.testing.assert_array_equal(dist[1], dist[3])
    assert not np.array_equal(dist[0], dist[1])


@pytest.mark.parametrize("goal", [(0, 1), (5, 0), (-1, 0)])
def test_rejects_goals_on_obstacles_or_outside(goal: tuple[int, int]) -> None:
    grid = np.array([[0, 1], [0, 0]], dtype=bool)
    with pytest.raises(ValueError, match=r"agent 0: goal"):
        shortest_path_distances(grid, np.array([goal]))


def test_rejects_malformed_goals() -> None:
    grid = np.zeros((2, 2), dtype=bool)
    with pytest.raises(ValueError):
        shortest_path_distances(grid, np.zeros((1, 3), dtype=int))
    with pytest.raises(ValueError):
        shortest_path_distances(grid, np.zeros((1, 2), dtype=float))


def test_no_goals_gives_empty_stack() -> None:
    assert shortest_path_distances(np.zeros((3, 4), dtype=bool), np.zeros((0, 2), dtype=int)).shape == (0, 3, 4)


def test_free_cell_graph_edges() -> None:
    graph, node = free_cell_graph(np.zeros((3, 4), dtype=bool))
    assert graph.shape == (12, 12) and graph.nnz == 3 * 3 + 2 * 4  # horizontal + vertical neighbour pairs
    graph, node = free_cell_graph(np.array([[0, 1], [0, 0]], dtype=bool))
    assert node[0, 1] == -1 and graph.nnz == 2


def test_distances_match_scen_optimal_lengths(maps_dir: Path, scen_dir: Path) -> None:
    grid = load_map(maps_dir / "den312d.map")
    scen = read_scen(scen_dir / "den312d-dev-1.scen")
    dist = shortest_path_distances(grid, scen.goals)
    at_starts = dist[np.arange(scen.n_agents), scen.starts[:, 0], scen.starts[:, 1]]
    np.testing.assert_array_equal(at_starts, scen.optimal_lengths)
