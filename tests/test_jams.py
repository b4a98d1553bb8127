"""Planted head-on encounters in narrow passages (sb3_sacha.envs.jams): the cells, the instances, the env hook."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_sacha.envs import POMAPFEnv, RandomGridSampler, RoomMapSampler, connected_components, validate_instance
from sb3_sacha.envs.heuristics import shortest_path_distances
from sb3_sacha.envs.jams import PlantedSwaps, narrow_cells
from sb3_sacha.envs.scenarios import generate_scenarios

#: an open room (3 x 4) on the left, a corridor one cell wide to the right ending in a dead end
ROOM_AND_CORRIDOR = np.array([[c == "@" for c in line] for line in [
    "@@@@@@@@@@",
    "@....@@@@@",
    "@.........",
    "@....@@@@@",
    "@@@@@@@@@@",
]])


def test_narrow_cells_are_the_corridor_and_the_dead_end_not_the_corners_of_a_room() -> None:
    narrow = narrow_cells(ROOM_AND_CORRIDOR)
    assert narrow[2, 5:].all(), "the corridor and its dead end are narrow"
    assert not narrow[1:4, 1:5].any(), "the room's cells, corners included, are not"
    assert not narrow[ROOM_AND_CORRIDOR].any(), "obstacles are never narrow"


def test_a_planted_pair_faces_each_other_in_the_corridor() -> None:
    for seed in range(20):
        starts, goals = PlantedSwaps(pairs=1, reach=0)(ROOM_AND_CORRIDOR, 2, np.random.default_rng(seed))
        a, b = map(tuple, starts)
        assert narrow_cells(ROOM_AND_CORRIDOR)[a]
        assert abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1, "the pair starts on neighbouring cells"
        assert tuple(goals[0]) == b and tuple(goals[1]) == a, "with reach 0 each wants the other's cell"


def test_every_pair_is_planted_and_each_goal_lies_within_reach_beyond_the_partner() -> None:
    grid = RoomMapSampler((48, 48))(np.random.default_rng(5))
    sampler = PlantedSwaps(pairs=6, reach=3)
    starts, goals = sampler(grid, 40, np.random.default_rng(1))
    distances = shortest_path_distances(grid, goals)
    narrow = narrow_cells(grid)
    for k in range(6):
        x, y = starts[2 * k], starts[2 * k + 1]
        assert narrow[tuple(x)] and np.abs(x - y).sum() == 1
        assert distances[2 * k][tuple(y)] <= 3, "A's goal lies within reach of B's start"
        assert distances[2 * k + 1][tuple(x)] <= 3, "B's goal lies within reach of A's start"


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), agents=st.integers(1, 120), pairs=st.integers(0, 80), reach=st.integers(0, 6),
       rooms=st.booleans())
def test_planted_instances_are_valid(seed: int, agents: int, pairs: int, reach: int, rooms: bool) -> None:
    """Distinct free starts, distinct free goals each reachable from its start, on any map and for any counts."""
    rng = np.random.default_rng(seed)
    grid = RoomMapSampler((24, 30))(rng) if rooms else RandomGridSampler((20, 26), 0.3)(rng)
    agents = min(agents, int((~grid).sum()))
    starts, goals = PlantedSwaps(pairs, reach)(grid, agents, rng)
    assert starts.shape == goals.shape == (agents, 2)
    validate_instance(grid, starts, goals)  # raises on a shared cell, an obstacle or an unreachable goal
    labels = connected_components(grid)
    assert np.array_equal(labels[starts[:, 0], starts[:, 1]], labels[goals[:, 0], goals[:, 1]])


def test_planted_instances_are_reproducible_from_the_rng() -> None:
    grid = RoomMapSampler((40, 40))(np.random.default_rng(0))
    first = PlantedSwaps(4)(grid, 32, np.random.default_rng(9))
    again = PlantedSwaps(4)(grid, 32, np.random.default_rng(9))
    other = PlantedSwaps(4)(grid, 32, np.random.default_rng(10))
    assert all(np.array_equal(u, v) for u, v in zip(first, again))
    assert not np.array_equal(first[0], other[0])


def test_a_map_without_narrow_cells_plants_no_pair_and_still_places_every_agent() -> None:
    open_grid = np.zeros((6, 6), dtype=bool)
    starts, goals = PlantedSwaps(3)(open_grid, 10, np.random.default_rng(0))
    validate_instance(open_grid, starts, goals)
    assert len(starts) == 10


@pytest.mark.parametrize("kwargs, needle", [({"pairs": -1}, "pairs"), ({"reach": 1.5}, "reach"), ({"pairs": "4"}, "pairs")])
def test_bad_settings_are_value_errors_naming_them(kwargs: dict, needle: str) -> None:
    with pytest.raises(ValueError, match=needle):
        PlantedSwaps(**kwargs)


def test_too_many_agents_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="free cells"):
        PlantedSwaps(1)(ROOM_AND_CORRIDOR, 100, np.random.default_rng(0))


def test_the_env_draws_its_episodes_from_the_instance_sampler() -> None:
    env = POMAPFEnv(ROOM_AND_CORRIDOR, num_agents=4, instance_sampler=PlantedSwaps(1, reach=0), seed=3)
    env.reset()
    starts, goals = env.instance.starts, env.instance.goals
    assert np.abs(starts[0] - starts[1]).sum() == 1
    assert np.array_equal(goals[0], starts[1]) and np.array_equal(goals[1], starts[0])
    uniform = POMAPFEnv(ROOM_AND_CORRIDOR, num_agents=4, seed=3)
    uniform.reset()
    assert not np.array_equal(uniform.instance.starts, starts), "without the sampler the draw is the uniform one"


def test_the_env_refuses_a_sampler_beside_a_fixed_instance_or_not_callable() -> None:
    cells = np.array([[2, 1], [2, 2]])
    with pytest.raises(ValueError, match="instance_sampler"):
        POMAPFEnv(ROOM_AND_CORRIDOR, cells, cells[::-1], instance_sampler=PlantedSwaps(1))
    with pytest.raises(ValueError, match="instance_sampler must be callable"):
        POMAPFEnv(ROOM_AND_CORRIDOR, num_agents=2, instance_sampler=4)  # type: ignore[arg-type]


def test_the_env_names_a_sampler_that_draws_the_wrong_count_or_a_bad_instance() -> None:
    def two_agents(grid: np.ndarray, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        return PlantedSwaps(1)(grid, 2, rng)

    with pytest.raises(ValueError, match="drew 2 starts for 3 agents"):
        POMAPFEnv(ROOM_AND_CORRIDOR, num_agents=3, instance_sampler=two_agents).reset()

    def on_a_wall(grid: np.ndarray, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        return np.array([[0, 0]]), np.array([[2, 2]])

    with pytest.raises(ValueError, match="obstacle"):
        POMAPFEnv(ROOM_AND_CORRIDOR, num_agents=1, instance_sampler=on_a_wall).reset()


def test_generated_scenarios_plant_pairs_only_when_asked() -> None:
    grid = ROOM_AND_CORRIDOR
    plain = generate_scenarios(grid, 4, files=3, seed=1, map_name="corridor")
    planted = generate_scenarios(grid, 4, files=3, seed=1, map_name="corridor", planted_pairs=1)
    again = generate_scenarios(grid, 4, files=3, seed=1, map_name="corridor", planted_pairs=1)
    for scen, twin in zip(planted, again):
        assert np.array_equal(scen.starts, twin.starts) and np.array_equal(scen.goals, twin.goals)
        assert np.abs(scen.starts[0] - scen.starts[1]).sum() == 1
        validate_instance(grid, scen.starts, scen.goals)
    assert any(not np.array_equal(p.starts, q.starts) for p, q in zip(plain, planted))
    with pytest.raises(ValueError, match="planted_pairs"):
        generate_scenarios(grid, 4, planted_pairs=-2, map_name="corridor")
