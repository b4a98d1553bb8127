"""Map samplers: the random grids of the paper's training and the generated maps of rooms and doorways."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from sb3_sacha.envs import POMAPFEnv, RandomGridSampler, RoomMapSampler, connected_components


def test_random_grid_sampler_draws_the_named_density() -> None:
    grid = RandomGridSampler((12, 20), 0.25)(np.random.default_rng(0))
    assert grid.shape == (12, 20) and grid.dtype == bool
    assert grid.sum() == round(0.25 * 240)


@settings(max_examples=40, deadline=None)
@given(rows=st.integers(6, 90), cols=st.integers(6, 90), seed=st.integers(0, 2**32 - 1),
       solid=st.floats(0.0, 0.9), clutter=st.floats(0.0, 0.2))
@example(rows=6, cols=14, seed=6, solid=0.75, clutter=0.0)  # two rooms, both drawn solid: the last one stays open
def test_room_map_is_one_connected_component(rows: int, cols: int, seed: int, solid: float, clutter: float) -> None:
    grid = RoomMapSampler((rows, cols), solid_rooms=solid, clutter=clutter)(np.random.default_rng(seed))
    assert grid.shape == (rows, cols) and grid.dtype == bool
    labels = connected_components(grid)
    assert labels.max() == 0, "every free cell must reach every other"
    assert (~grid).sum() >= 6 * 6 * (1 - clutter) - 1, "at least one room's worth of free cells stays"


def test_room_map_has_rooms_joined_by_narrow_doorways() -> None:
    """Walls divide the map: a fully open map would have no cell whose 4 neighbours include two opposite walls."""
    sampler = RoomMapSampler((64, 64), solid_rooms=0.0, clutter=0.0)
    grid = sampler(np.random.default_rng(3))
    padded = np.pad(grid, 1, constant_values=True)
    free = ~padded[1:-1, 1:-1]
    # a doorway cell of a vertical or horizontal wall: free, walls on both sides across the passage
    across_rows = padded[:-2, 1:-1] & padded[2:, 1:-1]
    across_cols = padded[1:-1, :-2] & padded[1:-1, 2:]
    passage = free & (across_rows | across_cols)
    assert passage.any(), "no narrow passage: the map is not divided into rooms"
    assert 0.05 < grid.mean() < 0.5
    # the walls cut the map into several rooms: removing the passage cells disconnects the free space
    assert connected_components(grid | passage).max() >= 1


def test_room_map_is_reproducible_and_varies_with_the_seed() -> None:
    sampler = RoomMapSampler((40, 50))
    first, again = sampler(np.random.default_rng(7)), sampler(np.random.default_rng(7))
    assert np.array_equal(first, again)
    assert not np.array_equal(first, sampler(np.random.default_rng(8)))


def test_solid_rooms_and_clutter_add_obstacles() -> None:
    rng_seeds = range(10)
    plain = np.mean([RoomMapSampler((64, 64), solid_rooms=0.0, clutter=0.0)(np.random.default_rng(s)).mean()
                     for s in rng_seeds])
    dense = np.mean([RoomMapSampler((64, 64), solid_rooms=0.6, clutter=0.1)(np.random.default_rng(s)).mean()
                     for s in rng_seeds])
    assert dense > plain + 0.1


def test_room_map_sampler_drives_an_environment() -> None:
    env = POMAPFEnv(RoomMapSampler((48, 48)), num_agents=32, max_episode_steps=16)
    env.reset(seed=0)
    first = env.instance.grid.copy()
    assert connected_components(first).max() == 0
    for _ in range(3):
        env.step(env.action_space.sample())
    env.reset()
    assert not np.array_equal(first, env.instance.grid), "a new map is drawn at every reset"


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"map_size": (4, 40)}, "smaller than one room"),
        ({"min_room": 1}, "min_room"),
        ({"wall_thickness": (0, 2)}, "wall_thickness"),
        ({"wall_thickness": (3, 2)}, "wall_thickness"),
        ({"door_width": (1, 9)}, "wider than min_room"),
        ({"solid_rooms": 1.0}, "solid_rooms"),
        ({"clutter": float("nan")}, "clutter"),
        ({"map_size": 0}, "positive"),
    ],
)
def test_room_map_sampler_rejects_bad_settings(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        RoomMapSampler(**kwargs)


@pytest.mark.parametrize("map_size", [8.5, 8.0, (8, 8.5), (8, 8, 8), "8", True, (True, 8)])
def test_a_map_size_that_is_no_whole_side_or_pair_is_named(map_size) -> None:
    with pytest.raises(ValueError, match="map_size must be a whole number or a"):
        RandomGridSampler(map_size)


@pytest.mark.parametrize(("map_size", "shape"), [(8, (8, 8)), (np.int64(6), (6, 6)), ((5, 7), (5, 7)), ([5, 7], (5, 7))])
def test_whole_sides_and_pairs_are_accepted(map_size, shape) -> None:
    assert RandomGridSampler(map_size, 0.1)(np.random.default_rng(0)).shape == shape
