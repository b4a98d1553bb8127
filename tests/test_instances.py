"""Tests of sb3_sacha.envs.instances: components, instance validation and random instance sampling."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_sacha.envs.instances import connected_components, sample_instance, validate_instance
from sb3_sacha.envs.maps import random_grid


def grid_from(*rows: str) -> np.ndarray:
    """Grid from strings: '@' obstacle, '.' free."""
    return np.array([[ch == "@" for ch in row] for row in rows], dtype=bool)


#: Two components: the left column block {(0,0),(1,0),(2,0)} and the right block; the middle column is a wall.
SPLIT = grid_from(
    ".@..",
    ".@..",
    ".@@.",
)


def cells(*pairs: tuple[int, int]) -> np.ndarray:
    return np.array(pairs, dtype=np.int64)


# ------------------------------------------------------------------------------------------------------ components
def test_connected_components_labels_and_obstacles() -> None:
    labels = connected_components(SPLIT)
    assert labels.dtype == np.int32 and labels.shape == SPLIT.shape
    assert np.all(labels[SPLIT] == -1)
    assert len(set(labels[~SPLIT].tolist())) == 2
    assert len({labels[0, 0], labels[1, 0], labels[2, 0]}) == 1
    assert len({labels[0, 2], labels[0, 3], labels[1, 2], labels[1, 3], labels[2, 3]}) == 1
    assert labels[0, 0] != labels[0, 3]
    assert sorted(set(labels[~SPLIT].tolist())) == [0, 1]


def test_connected_components_use_four_connectivity() -> None:
    labels = connected_components(grid_from(".@", "@."))
    assert labels[0, 0] != labels[1, 1]
    assert np.all(connected_components(grid_from("@@")) == -1)


# ------------------------------------------------------------------------------------------------------ validation
def test_valid_instance_passes() -> None:
    validate_instance(SPLIT, cells((0, 0), (0, 2)), cells((2, 0), (2, 3)))
    validate_instance(SPLIT, [[0, 0]], [[0, 0]])  # lists; start == goal is allowed


@pytest.mark.parametrize(
    ("starts", "goals", "pattern"),
    [
        (cells((0, 0), (0, 2)), cells((3, 0), (2, 3)), "agent 0: goal (3, 0) is outside"),
        (cells((0, 0), (0, -1)), cells((2, 0), (2, 3)), "agent 1: start (0, -1) is outside"),
        (cells((0, 0), (0, 4)), cells((2, 0), (2, 3)), "agent 1: start (0, 4) is outside"),
        (cells((0, 0), (0, 1)), cells((2, 0), (2, 3)), "agent 1: start (0, 1) is on an obstacle"),
        (cells((0, 0), (0, 2)), cells((2, 2), (2, 3)), "agent 0: goal (2, 2) is on an obstacle"),
        (cells((0, 0), (0, 2), (0, 0)), cells((2, 0), (2, 3), (1, 0)), "agents 0 and 2 share the start (0, 0)"),
        (cells((0, 0), (0, 2), (1, 0)), cells((2, 0), (2, 3), (2, 0)), "agents 0 and 2 share the goal (2, 0)"),
        (cells((0, 0), (0, 2)), cells((2, 0), (1, 0)), "agent 1: goal (1, 0) is unreachable from start (0, 2)"),
    ],
)
def test_validate_instance_names_agent_and_cell(starts: np.ndarray, goals: np.ndarray, pattern: str) -> None:
    with pytest.raises(ValueError, match=re.escape(pattern)):
        validate_instance(SPLIT, starts, goals)


def test_too_many_agents_is_checked_first() -> None:
    grid = grid_from("..@")
    # also duplicate starts and an obstacle goal, but the agent count is reported
    with pytest.raises(ValueError, match="3 agents but the map has only 2 free cells"):
        validate_instance(grid, cells((0, 0), (0, 0), (0, 1)), cells((0, 2), (0, 1), (0, 0)))


@pytest.mark.parametrize(
    ("starts", "goals"),
    [
        (np.zeros((2, 3), dtype=np.int64), np.zeros((2, 3), dtype=np.int64)),
        (np.zeros((2, 2), dtype=float), cells((0, 0), (0, 2))),
        (cells((0, 0), (0, 2)), cells((0, 0))),
        (np.zeros((0, 2), dtype=np.int64), np.zeros((0, 2), dtype=np.int64)),
        (np.zeros(2, dtype=np.int64), np.zeros(2, dtype=np.int64)),
    ],
)
def test_validate_instance_rejects_bad_shapes_and_dtypes(starts: np.ndarray, goals: np.ndarray) -> None:
    with pytest.raises(ValueError):
        validate_instance(SPLIT, starts, goals)


def test_validate_instance_rejects_non_bool_grid() -> None:
    with pytest.raises(ValueError, match="bool"):
        validate_instance(SPLIT.astype(int), cells((0, 0)), cells((1, 0)))


# -------------------------------------------------------------------------------------------------------- sampling
def assert_valid_sample(grid: np.ndarray, starts: np.ndarray, goals: np.ndarray, n_agents: int) -> None:
    """The invariants of sample_instance, checked independently of validate_instance."""
    assert starts.shape == goals.shape == (n_agents, 2)
    assert starts.dtype == goals.dtype == np.int64
    assert len({tuple(c) for c in starts.tolist()}) == n_agents
    assert len({tuple(c) for c in goals.tolist()}) == n_agents
    assert not grid[starts[:, 0], starts[:, 1]].any()
    assert not grid[goals[:, 0], goals[:, 1]].any()
    labels = connected_components(grid)
    np.testing.assert_array_equal(labels[starts[:, 0], starts[:, 1]], labels[goals[:, 0], goals[:, 1]])


@st.composite
def grids(draw: st.DrawFn, max_side: int = 12) -> np.ndarray:
    """Random grids with at least one free cell, dense enough to be often disconnected."""
    rows, cols = draw(st.integers(1, max_side)), draw(st.integers(1, max_side))
    density = draw(st.sampled_from([0.0, 0.1, 0.3, 0.45, 0.6, 0.75]))
    grid = random_grid(rows, cols, density, draw(st.integers(0, 2**32 - 1)))
    if grid.all():
        grid[draw(st.integers(0, rows - 1)), draw(st.integers(0, cols - 1))] = False
    return grid


@settings(max_examples=300, deadline=None)
@given(grid=grids(), fraction=st.floats(0.0, 1.0), seed=st.integers(0, 2**32 - 1))
def test_sample_instance_invariants(grid: np.ndarray, fraction: float, seed: int) -> None:
    n_free = int((~grid).sum())
    n_agents = max(1, round(fraction * n_free))
    starts, goals = sample_instance(grid, n_agents, np.random.default_rng(seed))
    assert_valid_sample(grid, starts, goals, n_agents)
    validate_instance(grid, starts, goals)


@settings(max_examples=100, deadline=None)
@given(grid=grids(), seed=st.integers(0, 2**32 - 1))
def test_sample_instance_fully_crowded(grid: np.ndarray, seed: int) -> None:
    n_free = int((~grid).sum())
    starts, goals = sample_instance(grid, n_free, seed)
    assert_valid_sample(grid, starts, goals, n_free)
    # every free cell is both a start and a goal
    assert {tuple(c) for c in starts.tolist()} == {tuple(c) for c in goals.tolist()} == set(zip(*np.nonzero(~grid)))


def test_sample_instance_on_many_tiny_components() -> None:
    grid = np.ones((9, 9), dtype=bool)
    grid[::2, ::2] = False  # 25 isolated cells: each agent's goal must be its start
    starts, goals = sample_instance(grid, 25, 0)
    np.testing.assert_array_equal(starts, goals)
    starts, goals = sample_instance(grid, 7, 1)
    np.testing.assert_array_equal(starts, goals)


def test_sample_instance_is_uniform() -> None:
    # 1 agent on SPLIT: start uniform over the 8 free cells; goal uniform over the start's component.
    rng = np.random.default_rng(0)
    draws = [sample_instance(SPLIT, 1, rng) for _ in range(8000)]
    start_counts = {}
    goal_counts_left = {}
    for starts, goals in draws:
        start_counts[tuple(starts[0])] = start_counts.get(tuple(starts[0]), 0) + 1
        if starts[0, 1] == 0:
            goal_counts_left[tuple(goals[0])] = goal_counts_left.get(tuple(goals[0]), 0) + 1
    assert len(start_counts) == 8 and all(abs(c - 1000) < 150 for c in start_counts.values())  # sd ~ 30
    assert len(goal_counts_left) == 3
    assert all(abs(c - 1000) < 150 for c in goal_counts_left.values())  # 3000 left starts, 1/3 each


def test_goal_pairs_are_uniform_without_replacement() -> None:
    # 2 agents on a 1x3 corridor: the ordered goal pair is uniform over the 6 ordered pairs of distinct cells.
    grid = grid_from("...")
    rng = np.random.default_rng(1)
    pairs = [tuple(map(tuple, sample_instance(grid, 2, rng)[1].tolist())) for _ in range(6000)]
    counts = {pair: pairs.count(pair) for pair in set(pairs)}
    assert len(counts) == 6 and all(abs(c - 1000) < 150 for c in counts.values())


def test_sample_instance_seeding_and_components_argument() -> None:
    grid = random_grid(16, 16, 0.4, 3)
    a = sample_instance(grid, 20, 5)
    b = sample_instance(grid, 20, np.random.default_rng(5))
    c = sample_instance(grid, 20, 5, components=connected_components(grid))
    for x, y in [(a, b), (a, c)]:
        np.testing.assert_array_equal(x[0], y[0])
        np.testing.assert_array_equal(x[1], y[1])
    assert not np.array_equal(a[0], sample_instance(grid, 20, 6)[0])


@pytest.mark.parametrize("n_agents", [0, -3, 9, True, 1.5])
def test_sample_instance_rejects_bad_agent_counts(n_agents) -> None:
    with pytest.raises(ValueError):
        sample_instance(SPLIT, n_agents, 0)  # 8 free cells


def test_sample_instance_rejects_mismatched_components() -> None:
    with pytest.raises(ValueError):
        sample_instance(SPLIT, 2, 0, components=np.zeros((2, 2), dtype=np.int32))
