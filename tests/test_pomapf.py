"""POMAPFEnv: rewards (Table I), shaping (Eq. 1), episode ends and metrics, observation content, seeding, errors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import sb3_sacha  # noqa: F401 - registers the ids
from sb3_sacha.envs import POMAPFEnv, RewardConfig, make_pomapf
from sb3_sacha.envs.config import DOWN, LEFT, RIGHT, STAY, UP

CORRIDOR = np.zeros((1, 5), dtype=bool)
NO_SHAPING = {"hurl_lambda": 1.0}


def corridor_env(starts: list[int], goals: list[int], **kwargs) -> POMAPFEnv:
    """Agents on a 1 x 5 corridor, given by their column."""
    rows = np.zeros((len(starts), 1), dtype=np.int64)
    env = POMAPFEnv(CORRIDOR, np.hstack([rows, np.c_[starts]]), np.hstack([rows, np.c_[goals]]), **kwargs)
    env.reset(seed=0)
    return env


# ---------------------------------------------------------------------------- rewards
def test_table_one_rewards_without_shaping() -> None:
    env = corridor_env([0, 2, 4], [1, 2, 0], **NO_SHAPING)
    # agent 0 moves, agent 1 stays on its goal, agent 2 moves into agent 1 (collision)
    _, rewards, terminated, truncated, info = env.step(np.array([RIGHT, STAY, LEFT]))
    np.testing.assert_allclose(rewards, [-0.075, 0.0, -0.075], atol=1e-7)  # move, stay on goal, move
    assert info["collisions"].tolist() == [False, False, False]
    _, rewards, _, _, info = env.step(np.array([STAY, STAY, LEFT]))
    np.testing.assert_allclose(rewards, [0.0, 0.0, -0.5], atol=1e-7)  # stay on goal, stay on goal, collision
    assert info["collisions"].tolist() == [False, False, True]
    _, rewards, *_ = env.step(np.array([LEFT, STAY, STAY]))
    np.testing.assert_allclose(rewards, [-0.075, 0.0, -0.075], atol=1e-7)  # move off goal, on goal, stay off goal
    assert not terminated and not truncated


def test_goal_reward_replaces_the_step_reward_and_terminates() -> None:
    env = corridor_env([0, 3], [1, 3], **NO_SHAPING)
    _, rewards, terminated, truncated, info = env.step(np.array([RIGHT, STAY]))
    assert terminated and not truncated
    np.testing.assert_allclose(rewards, [3.0, 3.0])
    assert info["episode_metrics"]["success"] is True


def test_arrive_and_leave_rewards_are_added_on_stepping_onto_and_off_the_goal() -> None:
    env = corridor_env([0, 3], [1, 4], rewards={"arrive": 2.0, "leave": -1.5}, **NO_SHAPING)
    _, rewards, *_ = env.step(np.array([RIGHT, STAY]))  # agent 0 arrives; agent 1 stays off its goal
    np.testing.assert_allclose(rewards, [-0.075 + 2.0, -0.075], atol=1e-6)
    _, rewards, *_ = env.step(np.array([STAY, STAY]))  # staying on the goal is not a new arrival
    np.testing.assert_allclose(rewards, [0.0, -0.075], atol=1e-6)
    _, rewards, *_ = env.step(np.array([LEFT, STAY]))  # agent 0 leaves its goal
    np.testing.assert_allclose(rewards, [-0.075 - 1.5, -0.075], atol=1e-6)
    _, rewards, terminated, *_ = env.step(np.array([RIGHT, RIGHT]))  # both arrive: the last step adds to the goal reward
    assert terminated
    np.testing.assert_allclose(rewards, [3.0 + 2.0, 3.0 + 2.0], atol=1e-6)


def test_reward_constants_are_overridable_and_unknown_keys_rejected() -> None:
    env = corridor_env([0, 3], [4, 2], rewards={"move": -1.0, "collision": -7.0}, **NO_SHAPING)
    _, rewards, *_ = env.step(np.array([RIGHT, RIGHT]))
    np.testing.assert_allclose(rewards, [-1.0, -1.0])
    _, rewards, *_ = env.step(np.array([RIGHT, RIGHT]))  # agent 1 at column 4 runs into the border
    np.testing.assert_allclose(rewards, [-1.0, -7.0])
    with pytest.raises(ValueError, match="Unknown reward key"):
        RewardConfig.from_value({"mvoe": 1.0})


def test_hurl_shaping_adds_discounted_negated_normalised_distance() -> None:
    lam, gamma = 0.1, 0.95
    env = corridor_env([0], [4], hurl_lambda=lam, gamma=gamma)
    _, rewards, *_ = env.step(np.array([RIGHT]))
    # new cell (0, 1): distance 3 of a largest distance 4 -> h = -0.75
    np.testing.assert_allclose(rewards, [-0.075 + (1 - lam) * gamma * -0.75], rtol=1e-6)
    _, rewards, *_ = env.step(np.array([LEFT]))
    np.testing.assert_allclose(rewards, [-0.075 + (1 - lam) * gamma * -1.0], rtol=1e-6)


# ---------------------------------------------------------------------------- episode ends and metrics
def test_truncation_at_the_step_limit_with_failure_metrics() -> None:
    env = corridor_env([0, 2], [4, 1], max_episode_steps=2, **NO_SHAPING)
    _, _, terminated, truncated, info = env.step(np.array([STAY, LEFT]))
    assert not terminated and not truncated and "episode_metrics" not in info
    _, _, terminated, truncated, info = env.step(np.array([STAY, STAY]))
    assert truncated and not terminated
    metrics = info["episode_metrics"]
    assert metrics["success"] is False
    assert metrics["completion_times"].tolist() == [2, 2]  # a failed instance counts every agent at the limit
    assert metrics["avg_step"] == 2.0
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.array([STAY, STAY]))


def test_completion_time_is_the_last_arrival_when_an_agent_leaves_and_returns() -> None:
    env = corridor_env([1, 4], [1, 2], **NO_SHAPING)
    env.step(np.array([RIGHT, LEFT]))  # 0 -> col 2, 1 -> col 3
    env.step(np.array([LEFT, STAY]))  # 0 back on its goal at step 2
    _, _, terminated, _, info = env.step(np.array([STAY, LEFT]))  # 1 on its goal at step 3
    assert terminated
    metrics = info["episode_metrics"]
    assert metrics["completion_times"].tolist() == [2, 3]
    assert metrics["avg_step"] == 2.5
    assert metrics["collisions"] == 0


def test_collisions_are_counted_in_metrics() -> None:
    env = corridor_env([0, 1], [4, 3], max_episode_steps=3, **NO_SHAPING)
    env.step(np.array([RIGHT, LEFT]))  # swap: both collide
    env.step(np.array([LEFT, STAY]))  # border
    *_, info = env.step(np.array([STAY, STAY]))
    assert info["episode_metrics"]["collisions"] == 3
    assert info["episode_metrics"]["agent_collisions"].tolist() == [2, 1]


# ---------------------------------------------------------------------------- observations
def observation_env(**kwargs) -> tuple[POMAPFEnv, dict[str, np.ndarray]]:
    grid = np.zeros((6, 6), dtype=bool)
    grid[2, 3] = True
    starts = np.array([[2, 2], [2, 4], [1, 2], [5, 5], [0, 0]])
    goals = np.array([[5, 0], [0, 5], [3, 2], [4, 4], [0, 1]])
    env = POMAPFEnv(grid, starts, goals, fov_size=3, num_neighbors=3, **kwargs)
    obs, _ = env.reset(seed=0)
    return env, obs


def test_observation_shapes_and_spaces() -> None:
    env, obs = observation_env()
    assert obs["fov"].shape == (5, 3, 3, 3, 3) and obs["fov"].dtype == np.float32
    assert obs["neighbor_agents"].shape == (5, 3)
    assert env.observation_space.contains(obs)


def test_neighbor_slots_are_nearest_by_manhattan_then_lower_index() -> None:
    _, obs = observation_env()
    # agent 0 at (2, 2): agent 2 at (1, 2) is 1 away; agent 1 at (2, 4) is outside its 3 x 3 window
    assert obs["neighbor_agents"][0].tolist() == [0, 2, -1]
    assert obs["slot_mask"][0].tolist() == [1.0, 1.0, 0.0]
    assert obs["neighbor_agents"][3].tolist() == [3, -1, -1]
    # agent 4 at (0, 0) sees nobody in its window
    assert obs["neighbor_agents"][4].tolist() == [4, -1, -1]


def test_tie_between_equally_near_agents_goes_to_the_lower_index() -> None:
    grid = np.zeros((3, 3), dtype=bool)
    starts = np.array([[1, 1], [1, 2], [0, 1], [1, 0]])  # agents 1, 2, 3 all at distance 1 of agent 0
    env = POMAPFEnv(grid, starts, np.array([[0, 0], [0, 2], [2, 0], [2, 2]]), fov_size=3, num_neighbors=3)
    obs, _ = env.reset()
    assert obs["neighbor_agents"][0].tolist() == [0, 1, 2]


def test_obstacle_and_agent_channels_with_padding_outside_the_map() -> None:
    _, obs = observation_env()
    own = obs["fov"][4, 0]  # agent 4 in the corner (0, 0)
    np.testing.assert_array_equal(own[0], [[1, 1, 1], [1, 0, 0], [1, 0, 0]])  # outside the map counts as obstacle
    np.testing.assert_array_equal(own[1], [[0, 0, 0], [0, 1, 0], [0, 0, 0]])
    centre = obs["fov"][0, 0]  # agent 0 at (2, 2): obstacle at (2, 3), agent 2 above
    np.testing.assert_array_equal(centre[0], [[0, 0, 0], [0, 0, 1], [0, 0, 0]])
    np.testing.assert_array_equal(centre[1], [[0, 1, 0], [0, 1, 0], [0, 0, 0]])
    # the neighbour's slot shares the window channels of the observer
    np.testing.assert_array_equal(obs["fov"][0, 1, :2], centre[:2])


def test_empty_slots_are_zero() -> None:
    _, obs = observation_env()
    assert not obs["fov"][0, 2].any()
    assert not obs["fov"][4, 1:].any()


def test_relative_heuristic_channel_is_distance_change_from_the_slot_agent_cell() -> None:
    env, obs = observation_env()
    dist = env.instance.distances
    # slot 1 of agent 0 is agent 2 (goal (3, 2)) seen in agent 0's window centred on (2, 2)
    window = dist[2, 1:4, 1:4]
    expected = np.clip((window - dist[2, 1, 2]) / (3 - 1), -1, 1)
    expected[~np.isfinite(window)] = 1.0
    np.testing.assert_allclose(obs["fov"][0, 1, 2], expected)
    assert obs["fov"][0, 0, 2][1, 1] == 0.0  # the agent's own cell is the reference


def test_global_heuristic_channel_is_distance_over_max_distance() -> None:
    env, obs = observation_env(heuristic_norm="global")
    dist = env.instance.distances[0]
    window = dist[1:4, 1:4] / dist[np.isfinite(dist)].max()
    window[~np.isfinite(window)] = 1.0
    np.testing.assert_allclose(obs["fov"][0, 0, 2], window, rtol=1e-6)


def test_relative_distance_channel_is_relative_with_each_slot_agent_distance_on_its_own_cell() -> None:
    env, relative = observation_env()
    _, obs = observation_env(heuristic_norm="relative_distance")
    dist, positions = env.instance.distances, env.positions
    for observer, slot, agent in ((0, 0, 0), (0, 1, 2), (4, 0, 4)):
        row, col = positions[agent] - positions[observer] + 1  # the slot agent's cell in the 3 x 3 window
        d = dist[agent][tuple(positions[agent])]
        expected = relative["fov"][observer, slot, 2].copy()
        assert expected[row, col] == 0.0
        expected[row, col] = d / (d + 3 - 1)
        np.testing.assert_allclose(obs["fov"][observer, slot, 2], expected, rtol=1e-6)
        assert d > 0  # the cue is not the relative map's zero
    np.testing.assert_array_equal(obs["fov"][:, :, :2], relative["fov"][:, :, :2])


def test_relative_heuristic_does_not_depend_on_map_size() -> None:
    small = POMAPFEnv(np.zeros((5, 5), dtype=bool), np.array([[2, 2]]), np.array([[2, 4]]), fov_size=5)
    large = POMAPFEnv(np.zeros((50, 50), dtype=bool), np.array([[2, 2]]), np.array([[2, 4]]), fov_size=5)
    large_far = POMAPFEnv(np.zeros((50, 50), dtype=bool), np.array([[30, 30]]), np.array([[30, 32]]), fov_size=5)
    a, b, c = (env.reset()[0]["fov"][0, 0, 2] for env in (small, large, large_far))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(b, c)


# ---------------------------------------------------------------------------- sampling, seeding, registration
def test_same_seed_same_episode_and_different_seed_differs() -> None:
    def rollout(seed: int) -> list[np.ndarray]:
        env = make_pomapf("POMAPF-v0", num_agents=4, map_size=8, density=None, max_episode_steps=20)
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        frames = [obs["fov"]]
        for _ in range(10):
            obs, *_ = env.step(rng.integers(0, 5, 4))
            frames.append(obs["fov"])
        return frames

    first, again, other = rollout(7), rollout(7), rollout(8)
    assert all(np.array_equal(a, b) for a, b in zip(first, again))
    assert not all(np.array_equal(a, b) for a, b in zip(first, other))


def test_constructor_seed_is_used_by_the_first_reset() -> None:
    def first_obs(seed: int) -> np.ndarray:
        return make_pomapf("POMAPF-v0", num_agents=3, map_size=7, seed=seed).reset()[0]["fov"]

    np.testing.assert_array_equal(first_obs(5), first_obs(5))


def test_sampled_instances_respect_the_map_size_and_agent_count() -> None:
    env = make_pomapf("POMAPF-v0", num_agents=6, map_size=(7, 9), density=0.3, seed=1)
    for _ in range(5):
        env.reset()
        inst = env.instance
        assert inst.grid.shape == (7, 9)
        assert round(inst.grid.mean() * 63) == round(0.3 * 63)
        assert inst.num_agents == 6


def test_gym_make_builds_the_registered_env() -> None:
    env = gym.make("POMAPF-v0", num_agents=2, map_size=6)
    obs, _ = env.reset(seed=0)
    assert obs["fov"].shape == (2, 3, 3, 9, 9)
    assert isinstance(env.unwrapped, POMAPFEnv)


def test_movingai_env_plays_the_first_agents_of_a_scenario(maps_dir, scen_dir) -> None:
    from sb3_sacha.envs import load_scen

    env = make_pomapf("POMAPF-MovingAI-v0", map="den312d", scen=scen_dir / "den312d-dev-1.scen", num_agents=8)
    env.reset()
    starts, goals = load_scen(scen_dir / "den312d-dev-1.scen", 8)
    np.testing.assert_array_equal(env.positions, starts)
    np.testing.assert_array_equal(env.instance.goals, goals)
    with pytest.raises(ValueError, match="65"):
        make_pomapf("POMAPF-MovingAI-v0", map="den312d", scen=scen_dir / "den312d-dev-1.scen", num_agents=65)
    with pytest.raises(ValueError, match="width|height"):
        make_pomapf("POMAPF-MovingAI-v0", map="random-32-32-10", scen=scen_dir / "den312d-dev-1.scen", num_agents=2)


def test_reset_options_give_a_one_off_instance() -> None:
    env = POMAPFEnv(np.zeros((4, 4), dtype=bool), num_agents=2)
    env.reset(options={"starts": [[0, 0], [3, 3]], "goals": [[0, 3], [3, 0]]})
    np.testing.assert_array_equal(env.positions, [[0, 0], [3, 3]])
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"start": [[0, 0]]})
    with pytest.raises(ValueError, match="3 agents"):
        env.reset(options={"starts": [[0, 0], [1, 1], [2, 2]], "goals": [[0, 3], [3, 0], [3, 3]]})


# ---------------------------------------------------------------------------- errors and rendering
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"starts": [[0, 0]]}, "both starts and goals"),
        ({"num_agents": None}, "num_agents"),
        ({"starts": [[0, 0]], "goals": [[0, 1]], "num_agents": 2}, "does not match"),
        ({"num_agents": 2, "render_mode": "human"}, "render_mode"),
        ({"num_agents": 2, "fov_size": 4}, "odd"),
        ({"num_agents": 2, "hurl_lambda": 1.5}, "hurl_lambda"),
        ({"num_agents": 2, "max_episode_steps": 0}, "max_episode_steps"),
        ({"starts": [[0, 0], [0, 0]], "goals": [[0, 1], [0, 2]]}, "agent"),
    ],
)
def test_bad_arguments_raise_value_errors(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        POMAPFEnv(np.zeros((3, 3), dtype=bool), **kwargs)


def test_more_agents_than_free_cells_is_an_error_at_construction() -> None:
    with pytest.raises(ValueError, match="num_agents=2 exceeds the 1 free cells"):
        POMAPFEnv(np.array([[False, True], [True, True]]), num_agents=2)
    POMAPFEnv(np.array([[False, False], [True, True]]), num_agents=2).reset()  # as many agents as free cells


def test_a_sampled_grid_too_small_is_an_error_at_reset() -> None:
    env = POMAPFEnv(lambda rng: np.array([[False, True], [True, True]]), num_agents=2)
    with pytest.raises(ValueError, match="free cells"):
        env.reset()


@pytest.mark.parametrize("seed", [-1, 1.5, True, "0"])
def test_a_bad_seed_is_an_error_at_construction(seed: object) -> None:
    with pytest.raises(ValueError, match="POMAPFEnv: seed"):
        POMAPFEnv(np.zeros((3, 3), dtype=bool), num_agents=2, seed=seed)


def test_bad_actions_raise() -> None:
    env = corridor_env([0, 2], [4, 1])
    with pytest.raises(ValueError, match="shape"):
        env.step(np.array([UP, DOWN, LEFT]))
    with pytest.raises(ValueError):
        env.step(np.array([UP, 9]))


def test_render_modes() -> None:
    text_env = corridor_env([0, 2], [4, 1], render_mode="ansi")
    text = text_env.render()
    assert isinstance(text, str) and len(text.splitlines()[0]) == 5
    rgb_env = corridor_env([0, 2], [4, 1], render_mode="rgb_array")
    image = rgb_env.render()
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    assert image.shape[1] == 5 * image.shape[0]


def test_episode_counters_survive_a_neighbouring_instance_changing_size() -> None:
    from sb3_sacha.envs.engine import make_instance
    from sb3_sacha.envs.episodes import BatchedEpisodes, EpisodeRules

    batch = BatchedEpisodes(fov_size=3, num_neighbors=2)
    corridor = make_instance(CORRIDOR, np.array([[0, 0]]), np.array([[0, 2]]))
    other = make_instance(np.zeros((2, 2), dtype=bool), np.array([[0, 0]]), np.array([[1, 1]]))
    rules = EpisodeRules(hurl_lambda=1.0)
    batch.set_instances([other, corridor], [rules, rules])
    batch.step(np.array([STAY, RIGHT]))
    batch.step(np.array([STAY, LEFT]))  # the corridor agent moved twice: return -0.15
    bigger = make_instance(np.zeros((3, 3), dtype=bool), np.array([[0, 0], [2, 2]]), np.array([[2, 2], [0, 0]]))
    batch.replace_instances([0], [bigger], [rules])
    assert batch.steps.tolist() == [0, 2]
    np.testing.assert_allclose(batch.returns, [0.0, 0.0, -0.15])
    batch.step(np.array([STAY, STAY, RIGHT]))
    _, terminated, _, _ = batch.step(np.array([STAY, STAY, RIGHT]))
    assert terminated.tolist() == [False, True]  # the corridor agent reaches its goal at its episode's step 4
    assert batch.metrics(1)["steps"] == 4
    assert batch.metrics(1)["completion_times"].tolist() == [4]
