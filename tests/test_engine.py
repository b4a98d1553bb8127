"""MAPF move rules (Section II): every collision case, and invariants under random play (hypothesis)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_sacha.envs import GridBatch, make_instance, random_grid, sample_instance
from sb3_sacha.envs.config import (
    DEFAULT_VERTEX_CONFLICTS,
    DOWN,
    HEURISTIC_NORMS,
    LEFT,
    RIGHT,
    STAY,
    UP,
    VERTEX_CONFLICT_RULES,
)

FREE_3x3 = np.zeros((3, 3), dtype=bool)


def world_with(grid: np.ndarray, starts: list[tuple[int, int]], goals: list[tuple[int, int]] | None = None,
               vertex_conflicts: str = DEFAULT_VERTEX_CONFLICTS) -> GridBatch:
    if goals is None:  # any distinct free cells will do when goals do not matter
        free = np.argwhere(~grid)
        goals = [tuple(free[-1 - k]) for k in range(len(starts))]
    world = GridBatch(fov_size=3, num_neighbors=2, vertex_conflicts=vertex_conflicts)
    world.set_instances([make_instance(grid, np.array(starts), np.array(goals))])
    return world


def step(world: GridBatch, actions: list[int]) -> tuple[list[tuple[int, int]], list[bool]]:
    collided = world.step(np.array(actions))
    return [tuple(map(int, p)) for p in world.positions()], collided.tolist()


def test_border_and_obstacle_moves_are_cancelled() -> None:
    grid = FREE_3x3.copy()
    grid[1, 1] = True
    world = world_with(grid, [(0, 0), (1, 0)])
    positions, collided = step(world, [UP, RIGHT])  # leaves the map / enters the obstacle
    assert positions == [(0, 0), (1, 0)]
    assert collided == [True, True]


def test_swap_is_an_edge_conflict_for_both() -> None:
    world = world_with(FREE_3x3, [(0, 0), (0, 1)])
    assert step(world, [RIGHT, LEFT]) == ([(0, 0), (0, 1)], [True, True])


def test_the_default_vertex_rule_is_the_authors_lowest_index_rule() -> None:
    assert DEFAULT_VERTEX_CONFLICTS == "lowest_index" and GridBatch().vertex_conflicts == "lowest_index"


def test_cancel_all_vertex_conflict_cancels_every_mover_into_the_cell() -> None:
    world = world_with(FREE_3x3, [(0, 0), (0, 2), (2, 1)], vertex_conflicts="cancel_all")
    assert step(world, [RIGHT, LEFT, STAY]) == ([(0, 0), (0, 2), (2, 1)], [True, True, False])


def test_lowest_index_vertex_conflict_lets_the_lowest_index_mover_in() -> None:
    # three movers into the centre: agent 1 has the lowest index of them; agent 0 stays and is not involved
    world = world_with(FREE_3x3, [(2, 2), (0, 1), (1, 0), (1, 2)], vertex_conflicts="lowest_index")
    assert step(world, [STAY, DOWN, RIGHT, LEFT]) == ([(2, 2), (1, 1), (1, 0), (1, 2)], [False, False, True, True])
    # the rule is by index, not by position or direction: the same cells with the indices reversed
    world = world_with(FREE_3x3, [(1, 2), (1, 0), (0, 1)], vertex_conflicts="lowest_index")
    assert step(world, [LEFT, RIGHT, DOWN]) == ([(1, 1), (1, 0), (0, 1)], [False, True, True])


@pytest.mark.parametrize("rule", VERTEX_CONFLICT_RULES)
def test_a_cell_that_an_agent_keeps_is_never_entered(rule: str) -> None:
    # agent 2 stays in the centre: both movers stay, whatever the rule
    world = world_with(FREE_3x3, [(0, 1), (1, 0), (1, 1)], vertex_conflicts=rule)
    assert step(world, [DOWN, RIGHT, STAY]) == ([(0, 1), (1, 0), (1, 1)], [True, True, False])
    # agent 2 tries to leave the centre into the border's obstacle cell, so it stays after all: both movers stay
    world = world_with(np.array([[0, 0, 0], [0, 0, 0], [0, 1, 0]], dtype=bool), [(0, 1), (1, 0), (1, 1)],
                       vertex_conflicts=rule)
    assert step(world, [DOWN, RIGHT, DOWN]) == ([(0, 1), (1, 0), (1, 1)], [True, True, True])


@pytest.mark.parametrize("rule", VERTEX_CONFLICT_RULES)
def test_a_swap_blocks_the_cell_for_a_third_mover(rule: str) -> None:
    # agents 0 and 1 swap-conflict; agent 2 targets agent 1's cell, which agent 1 keeps
    world = world_with(FREE_3x3, [(0, 0), (0, 1), (1, 1)], vertex_conflicts=rule)
    assert step(world, [RIGHT, LEFT, UP]) == ([(0, 0), (0, 1), (1, 1)], [True, True, True])


def test_moving_into_a_staying_agent_is_cancelled_and_the_stayer_is_not_collided() -> None:
    world = world_with(FREE_3x3, [(0, 0), (0, 1)])
    assert step(world, [RIGHT, STAY]) == ([(0, 0), (0, 1)], [True, False])


def test_blocking_chains_propagate() -> None:
    world = world_with(FREE_3x3, [(0, 0), (0, 1), (0, 2)])
    # the head runs into the border, so each follower is blocked by the agent in front of it
    assert step(world, [RIGHT, RIGHT, RIGHT]) == ([(0, 0), (0, 1), (0, 2)], [True, True, True])


def test_a_vertex_conflict_blocks_the_followers_behind_it() -> None:
    # agents 0 and 1 both target (0, 1); agent 2 follows agent 0 into (0, 0), agent 3 follows agent 1 into (0, 2)
    starts, actions = [(0, 0), (0, 2), (1, 0), (1, 2)], [RIGHT, LEFT, UP, UP]
    world = world_with(FREE_3x3, starts, vertex_conflicts="cancel_all")
    assert step(world, actions) == (starts, [True] * 4)
    # lowest index: agent 0 gets in and agent 2 follows it; agent 1 stays, so agent 3 is blocked behind it
    world = world_with(FREE_3x3, starts, vertex_conflicts="lowest_index")
    assert step(world, actions) == ([(0, 1), (0, 2), (0, 0), (1, 2)], [False, True, False, True])


def test_following_an_agent_that_moves_away_is_allowed() -> None:
    world = world_with(FREE_3x3, [(0, 0), (0, 1)])
    assert step(world, [RIGHT, RIGHT]) == ([(0, 1), (0, 2)], [False, False])


def test_rotating_cycle_of_four_agents_is_allowed() -> None:
    world = world_with(np.zeros((2, 2), dtype=bool), [(0, 0), (0, 1), (1, 1), (1, 0)], [(0, 1), (1, 1), (1, 0), (0, 0)])
    assert step(world, [RIGHT, DOWN, LEFT, UP]) == ([(0, 1), (1, 1), (1, 0), (0, 0)], [False] * 4)


def test_instances_do_not_interact_in_one_batch() -> None:
    world = GridBatch(fov_size=3, num_neighbors=2)
    first = make_instance(FREE_3x3, np.array([[0, 0]]), np.array([[0, 1]]))
    second = make_instance(np.zeros((2, 4), dtype=bool), np.array([[0, 1]]), np.array([[1, 3]]))
    world.set_instances([first, second])
    # identical local cells would clash if the instances shared a map
    assert step(world, [RIGHT, LEFT]) == ([(0, 1), (0, 0)], [False, False])


def test_invalid_actions_raise() -> None:
    world = world_with(FREE_3x3, [(0, 0)])
    with pytest.raises(ValueError, match="shape"):
        world.step(np.array([0, 1]))
    with pytest.raises(ValueError, match=r"\[0, 4\]"):
        world.step(np.array([5]))
    with pytest.raises(ValueError, match="integers"):
        world.step(np.array([0.5]))


def test_bad_sizes_raise() -> None:
    with pytest.raises(ValueError, match="odd"):
        GridBatch(fov_size=8)
    with pytest.raises(ValueError, match="num_neighbors"):
        GridBatch(num_neighbors=0)
    with pytest.raises(ValueError, match="heuristic_norm"):
        GridBatch(heuristic_norm="max")
    with pytest.raises(ValueError, match="vertex_conflicts"):
        GridBatch(vertex_conflicts="random")


@st.composite
def random_batches(draw: st.DrawFn) -> tuple[GridBatch, np.random.Generator]:
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    instances = []
    for _ in range(draw(st.integers(1, 3))):
        rows, cols = draw(st.integers(1, 8)), draw(st.integers(1, 8))
        grid = random_grid(rows, cols, draw(st.floats(0.0, 0.5)), rng)
        free = int((~grid).sum())
        if free == 0:
            grid[0, 0], free = False, 1
        n = draw(st.integers(1, free))  # up to completely crowded maps
        instances.append(make_instance(grid, *sample_instance(grid, n, rng)))
    world = GridBatch(fov_size=draw(st.sampled_from([3, 5, 9])), num_neighbors=draw(st.integers(1, 4)),
                      heuristic_norm=draw(st.sampled_from(HEURISTIC_NORMS)),
                      vertex_conflicts=draw(st.sampled_from(VERTEX_CONFLICT_RULES)))
    world.set_instances(instances)
    return world, rng


@settings(max_examples=60, deadline=None)
@given(random_batches())
def test_random_play_keeps_every_step_a_valid_mapf_step(case: tuple[GridBatch, np.random.Generator]) -> None:
    world, rng = case
    inst_of = world.layout.row_instance
    for _ in range(15):
        before = world.positions()
        world.step(rng.integers(0, 5, world.num_agents))
        after = world.positions()
        # one grid step at most, never onto an obstacle or off the map
        assert np.all(np.abs(after - before).sum(axis=1) <= 1)
        for b, inst in enumerate(world.instances):
            mine = after[inst_of == b]
            assert np.all((mine >= 0) & (mine < inst.shape))
            assert not inst.grid[mine[:, 0], mine[:, 1]].any()
            # no shared cell
            assert len({tuple(p) for p in mine}) == len(mine)
            # no swap: no pair exchanged cells
            old = before[inst_of == b]
            moved_from = {(tuple(o), tuple(a)) for o, a in zip(old, mine) if tuple(o) != tuple(a)}
            assert not any((a, o) in moved_from for o, a in moved_from)


def reference_lowest_index_step(grid: np.ndarray, positions: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """The authors' move resolution, agent by agent: walls, then swaps, then vertex conflicts (lowest index enters)."""
    deltas = np.array([(-1, 0), (1, 0), (0, -1), (0, 1), (0, 0)])
    current = [tuple(p) for p in positions]
    target = [tuple(p + deltas[a]) for p, a in zip(positions, actions)]
    for i, (r, c) in enumerate(target):
        if not (0 <= r < grid.shape[0] and 0 <= c < grid.shape[1]) or grid[r, c]:
            target[i] = current[i]
    moving = [t != c for t, c in zip(target, current)]
    changed = True
    while changed:  # swaps
        changed = False
        for i in range(len(current)):
            j = current.index(target[i]) if moving[i] and target[i] in current else -1
            if j >= 0 and moving[j] and target[j] == current[i]:
                target[i], target[j], moving[i], moving[j], changed = current[i], current[j], False, False, True
    changed = True
    while changed:  # vertex conflicts
        changed = False
        for cell in set(target):
            claimants = [i for i in range(len(current)) if target[i] == cell]
            if len(claimants) < 2:
                continue
            keep = [] if any(not moving[i] for i in claimants) else [min(claimants)]
            for i in claimants:
                if moving[i] and i not in keep:
                    target[i], moving[i], changed = current[i], False, True
    return np.array(target)


@settings(max_examples=60, deadline=None)
@given(random_batches())
def test_lowest_index_resolution_equals_an_agent_by_agent_reference(case: tuple[GridBatch, np.random.Generator]) -> None:
    world, rng = case
    world.vertex_conflicts = "lowest_index"
    inst_of = world.layout.row_instance
    for _ in range(10):
        before, actions = world.positions(), rng.integers(0, 5, world.num_agents)
        world.step(actions)
        for b, inst in enumerate(world.instances):
            mine = inst_of == b
            np.testing.assert_array_equal(world.positions()[mine], reference_lowest_index_step(inst.grid, before[mine],
                                                                                             actions[mine]))


@settings(max_examples=40, deadline=None)
@given(random_batches())
def test_compiled_observation_equals_the_numpy_reference(case: tuple[GridBatch, np.random.Generator]) -> None:
    world, rng = case
    for _ in range(5):
        world.step(rng.integers(0, 5, world.num_agents))
        fov, neighbors = world.observe()
        ref_fov, ref_neighbors = world.observe_numpy()
        np.testing.assert_array_equal(neighbors, ref_neighbors)
        np.testing.assert_array_equal(fov, ref_fov)
        rows = rng.choice(world.num_agents, size=max(1, world.num_agents // 2), replace=False)
        sub_fov, sub_neighbors = world.observe(rows)
        np.testing.assert_array_equal(sub_fov, fov[rows])
        np.testing.assert_array_equal(sub_neighbors, neighbors[rows])


def test_replacing_an_instance_by_a_larger_one_keeps_the_other_instances_state() -> None:
    world = GridBatch(fov_size=3, num_neighbors=2)
    first = make_instance(FREE_3x3, np.array([[0, 0], [2, 2]]), np.array([[0, 2], [2, 0]]))
    second = make_instance(FREE_3x3, np.array([[1, 1]]), np.array([[0, 0]]))
    world.set_instances([first, second])
    world.step(np.array([RIGHT, LEFT, UP]))
    starts, goals = np.array([[4, 5], [0, 0], [2, 3]]), np.array([[0, 5], [4, 0], [3, 3]])
    larger = make_instance(np.zeros((5, 6), dtype=bool), starts, goals)
    world.replace_instances([1], [larger])
    np.testing.assert_array_equal(world.positions(), [[0, 1], [2, 1], [4, 5], [0, 0], [2, 3]])
    assert world.layout.counts.tolist() == [2, 3]
    # occupancy follows the kept agents: 0 and 1 both move into (1, 1), and only agent 0 gets in
    assert step(world, [DOWN, UP, STAY, STAY, STAY]) == ([(1, 1), (2, 1), (4, 5), (0, 0), (2, 3)],
                                                        [False, True, False, False, False])
