"""The priority observation (``heuristic_norm="relative_distance_priority"``, beyond the paper): the environment's
PIBT priorities, the marks of the agents channel, and the planners that read the same priorities."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sb3_sacha.baselines import PIBTPolicy
from sb3_sacha.envs import AgentVecEnv, GridBatch, POMAPFEnv, make_instance, random_grid, sample_instance
from sb3_sacha.envs.config import LOWER_PRIORITY_MARK, RIGHT, STAY
from sb3_sacha.envs.priorities import initial_priorities, update_priorities

NORM = "relative_distance_priority"


def start_distances(inst) -> np.ndarray:
    return inst.distances[np.arange(inst.num_agents), inst.starts[:, 0], inst.starts[:, 1]]


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(2, 12))
def test_the_environment_priorities_follow_pibt_rule_step_by_step(seed: int, agents: int) -> None:
    rng = np.random.default_rng(seed)
    grid = random_grid(6, 6, 0.2, rng)
    free = int((~grid).sum())
    inst = make_instance(grid, *sample_instance(grid, min(agents, free), rng))
    world = GridBatch(fov_size=3, num_neighbors=2, heuristic_norm=NORM)
    world.set_instances([inst])
    base = initial_priorities(start_distances(inst))
    expected = base.copy()
    np.testing.assert_array_equal(world.priority, expected)
    for _ in range(12):
        world.step(rng.integers(0, 5, world.num_agents))
        expected = update_priorities(expected, base, world.on_goal())
        np.testing.assert_array_equal(world.priority, expected)


def test_the_agents_channel_marks_the_visible_agents_ranked_below_the_observer() -> None:
    grid = np.zeros((5, 5), dtype=bool)
    starts, goals = np.array([[2, 2], [2, 3], [1, 2]]), np.array([[2, 0], [2, 4], [4, 4]])
    plain = POMAPFEnv(grid, starts, goals, fov_size=3, num_neighbors=3, heuristic_norm="relative_distance")
    marked = POMAPFEnv(grid, starts, goals, fov_size=3, num_neighbors=3, heuristic_norm=NORM)
    (p, _), (m, _) = plain.reset(seed=0), marked.reset(seed=0)
    # start distances 2, 1, 5: agent 2 ranks first, then agent 0, then agent 1
    priority = marked.unwrapped._batch.world.priority
    assert priority[2] > priority[0] > priority[1]
    agents = p["fov"][0, 0, 1]
    np.testing.assert_array_equal(agents, [[0, 1, 0], [0, 1, 1], [0, 0, 0]])
    # the observer (agent 0, centre) and agent 2 above it keep 1; agent 1 to its right ranks below it
    np.testing.assert_array_equal(m["fov"][0, 0, 1], [[0, 1, 0], [0, 1, LOWER_PRIORITY_MARK], [0, 0, 0]])
    # seen by agent 1, everyone ranks above it; the channel is the plain one
    np.testing.assert_array_equal(m["fov"][1, 0, 1], p["fov"][1, 0, 1])
    # every slot shares the observer's window, and the other channels are those of relative_distance
    np.testing.assert_array_equal(m["fov"][0, 1, 1], m["fov"][0, 0, 1])
    np.testing.assert_array_equal(m["fov"][:, :, [0, 2]], p["fov"][:, :, [0, 2]])
    # all three stay off their goals: each gains 1, so the marks do not change
    obs, *_ = marked.step(np.array([STAY, STAY, STAY]))
    np.testing.assert_array_equal(obs["fov"][0, 0, 1], m["fov"][0, 0, 1])


def test_an_agent_on_its_goal_drops_below_the_agents_still_travelling() -> None:
    grid = np.zeros((1, 5), dtype=bool)
    starts, goals = np.array([[0, 1], [0, 3]]), np.array([[0, 2], [0, 0]])
    env = POMAPFEnv(grid, starts, goals, fov_size=5, num_neighbors=2, heuristic_norm=NORM)
    obs, _ = env.reset(seed=0)
    assert obs["fov"][0, 0, 1, 2, 4] == 1.0  # agent 1 (distance 3) ranks above agent 0 (distance 1)
    obs, *_ = env.step(np.array([RIGHT, STAY]))  # agent 0 reaches its goal: back to its fractional part
    assert obs["fov"][1, 0, 1, 2, 1] == LOWER_PRIORITY_MARK and obs["fov"][0, 0, 1, 2, 3] == 1.0


def test_replacing_an_instance_keeps_the_other_instances_priorities() -> None:
    grid = np.zeros((3, 3), dtype=bool)
    first = make_instance(grid, np.array([[0, 0], [2, 2]]), np.array([[0, 2], [2, 0]]))
    world = GridBatch(fov_size=3, num_neighbors=2, heuristic_norm=NORM)
    world.set_instances([first, first])
    world.step(np.full(4, STAY))
    kept = world.priority[:2].copy()
    larger = make_instance(np.zeros((4, 4), dtype=bool), np.array([[0, 0], [1, 1], [3, 3]]),
                           np.array([[3, 0], [0, 3], [0, 0]]))
    world.replace_instances([1], [larger])
    np.testing.assert_array_equal(world.priority[:2], kept)
    np.testing.assert_array_equal(world.priority[2:], initial_priorities(start_distances(larger)))


def test_planners_rank_agents_by_the_priorities_the_agents_observe() -> None:
    grid = np.zeros((4, 4), dtype=bool)
    starts, goals = np.array([[0, 0], [3, 3], [0, 3]]), np.array([[3, 3], [0, 0], [3, 0]])
    venv = AgentVecEnv([lambda: POMAPFEnv(grid, starts, goals, heuristic_norm=NORM)])
    plain = AgentVecEnv([lambda: POMAPFEnv(grid, starts, goals, heuristic_norm="relative_distance")])
    venv.reset(), plain.reset()
    (view,), (plain_view,) = venv.instance_views(), plain.instance_views()
    assert plain_view.priorities is None
    np.testing.assert_array_equal(view.priorities, venv._batch.world.priority)
    pibt = PIBTPolicy(venv, seed=3)
    priorities, _ = pibt.planning_inputs(view, True, None)
    np.testing.assert_array_equal(priorities, view.priorities)
    own, _ = PIBTPolicy(plain, seed=3).planning_inputs(plain_view, True, None)
    assert not np.array_equal(own, view.priorities)  # PIBT's own draws break the distance ties otherwise
