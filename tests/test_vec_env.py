"""AgentVecEnv (SB3 VecEnv, one row per agent) and AgentGymVectorEnv (its gymnasium face): layout, equivalence with
stand-alone POMAPFEnv copies, auto-reset and episode infos, SB3 and gymnasium compatibility, seeding, attributes,
rendering and bad input."""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.vector.utils import batch_space
from gymnasium.wrappers.vector import DictInfoToList, RecordEpisodeStatistics
from stable_baselines3 import DQN
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecMonitor

from sb3_sacha.envs import AgentVecEnv, POMAPFEnv, make_random_pomapf, random_grid, sample_instance
from sb3_sacha.envs.config import LEFT, N_ACTIONS, RIGHT, STAY, UP
from sb3_sacha.envs.gym_vector import AgentGymVectorEnv

EnvFn = Callable[[], gym.Env]
Obs = dict[str, np.ndarray]

FOV = 5
SEED = 3
#: Map shape and agent count of the three environments of the layout tests (different sizes and agent counts).
LAYOUT = (((6, 6), 2), ((9, 7), 5), ((5, 5), 1))
#: Keys of a stand-alone POMAPFEnv observation (the rows add ``neighbor_rows``, ``instance_start`` and ``position``).
AGENT_KEYS = ("fov", "neighbor_agents", "slot_mask")

# A 3 x 3 open instance solved by a known action sequence: agent 0 bumps into the border, then steps right onto its
# goal; agent 1 steps left onto its goal and waits. It terminates at step 2 with completion times (2, 1), 1 collision.
QUICK_GRID = np.zeros((3, 3), dtype=bool)
QUICK_STARTS = np.array([[0, 0], [2, 2]])
QUICK_GOALS = np.array([[0, 1], [2, 1]])
QUICK_SCRIPT = ((UP, LEFT), (RIGHT, STAY))


# ---------------------------------------------------------------------------------------------------------- helpers
def sampled(num_agents: int, shape: tuple[int, int], max_steps: int = 50, **kwargs: Any) -> EnvFn:
    """A POMAPFEnv drawing a new random map and instance at every reset."""
    return functools.partial(make_random_pomapf, num_agents, shape, fov_size=FOV, max_episode_steps=max_steps, **kwargs)


def fixed(num_agents: int, shape: tuple[int, int], seed: int, max_steps: int = 50, **kwargs: Any) -> EnvFn:
    """A POMAPFEnv on one fixed random instance (starts and goals given)."""
    grid = random_grid(*shape, 0.2, seed)
    starts, goals = sample_instance(grid, num_agents, seed)
    return functools.partial(POMAPFEnv, grid, starts, goals, fov_size=FOV, max_episode_steps=max_steps, **kwargs)


def quick(**kwargs: Any) -> EnvFn:
    return functools.partial(POMAPFEnv, QUICK_GRID, QUICK_STARTS, QUICK_GOALS, fov_size=FOV, **kwargs)


def layout_fns(**kwargs: Any) -> list[EnvFn]:
    return [sampled(n, shape, **kwargs) for shape, n in LAYOUT]


def autoreset_fns() -> list[EnvFn]:
    """Rows 0-1: the quick instance; rows 2-4: truncates after 3 steps; rows 5-6: runs on."""
    return [quick(), sampled(3, (6, 6), max_steps=3), sampled(2, (5, 5))]


def autoreset_actions(num_rows: int, t: int) -> np.ndarray:
    """Step ``t`` of the auto-reset script: the quick instance follows QUICK_SCRIPT, every other agent stays."""
    actions = np.full(num_rows, STAY)
    if t < len(QUICK_SCRIPT):
        actions[:2] = QUICK_SCRIPT[t]
    return actions


def random_actions(rng: np.random.Generator, num_rows: int) -> np.ndarray:
    return rng.integers(0, N_ACTIONS, size=num_rows)


def row_obs(obs: Obs, row: int) -> Obs:
    return {key: value[row] for key, value in obs.items()}


def rows_of(venv: AgentVecEnv, k: int) -> slice:
    start = int(venv.env_row_starts[k])
    return slice(start, start + int(venv.agent_counts[k]))


def assert_row_obs_in_space(space: spaces.Dict, obs: Obs) -> None:
    assert set(obs) == set(space.spaces)
    for key, sub in space.spaces.items():
        assert obs[key].shape == sub.shape and obs[key].dtype == sub.dtype, key
    assert space.contains(obs)


@dataclass
class Step:
    obs: Obs
    rewards: np.ndarray
    dones: np.ndarray
    infos: list[dict[str, Any]]


def run(venv: AgentVecEnv, actions: Sequence[np.ndarray]) -> list[Step]:
    return [Step(*venv.step(a)) for a in actions]


def trajectory(venv: AgentVecEnv, seed: int, steps: int = 8) -> list[Any]:
    """Seed, reset and step ``venv`` with fixed random actions; every observation and reward, in order."""
    venv.seed(seed)
    out: list[Any] = [venv.reset()]
    rng = np.random.default_rng(0)
    for step in run(venv, [random_actions(rng, venv.num_envs) for _ in range(steps)]):
        out += [step.obs, step.rewards, step.dones]
    return out


class CountingEnv(POMAPFEnv):
    """A POMAPFEnv that counts the calls of one method."""

    calls = 0

    def count_call(self, value: int, scale: int = 1) -> tuple[int, int]:
        self.calls += 1
        return self.num_agents, value * scale


class RandomPolicy:
    """The part of an SB3 model that ``evaluate_policy`` uses: uniformly random actions."""

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def predict(self, observation: Obs, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        return random_actions(self.rng, len(observation["instance_start"])), None


class EndsAtOnce(gym.Env):
    """A single environment whose episodes end at their first step (reference for SyncVectorEnv's infos)."""

    observation_space = spaces.Dict({"x": spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32)})
    action_space = spaces.Discrete(N_ACTIONS)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Obs, dict]:
        super().reset(seed=seed)
        return {"x": np.zeros(2, dtype=np.float32)}, {}

    def step(self, action: int) -> tuple[Obs, float, bool, bool, dict]:
        return {"x": np.ones(2, dtype=np.float32)}, 1.0, True, False, {"episode_metrics": {"success": True}}


@pytest.fixture
def layout_venv() -> AgentVecEnv:
    return AgentVecEnv(layout_fns())


@pytest.fixture
def autoreset_run() -> tuple[AgentVecEnv, Obs, list[Step]]:
    """The auto-reset script on AgentVecEnv: reset observation and the first three steps."""
    venv = AgentVecEnv(autoreset_fns())
    venv.seed(SEED)
    obs = venv.reset()
    return venv, obs, run(venv, [autoreset_actions(venv.num_envs, t) for t in range(3)])


# ---------------------------------------------------------------------------------------------------------- layout
def test_rows_layout_over_different_maps_and_agent_counts(layout_venv: AgentVecEnv) -> None:
    venv = layout_venv
    assert venv.num_envs == 8 and venv.num_instances == 3
    assert venv.agent_counts.tolist() == [2, 5, 1] and venv.env_row_starts.tolist() == [0, 2, 7]
    assert venv.agent_instance.tolist() == [0, 0, 1, 1, 1, 1, 1, 2]
    assert venv.action_space == spaces.Discrete(N_ACTIONS)
    shapes = {key: space.shape for key, space in venv.observation_space.spaces.items()}
    assert shapes == {"fov": (3, 3, FOV, FOV), "neighbor_agents": (3,), "slot_mask": (3,), "neighbor_rows": (3,),
                      "instance_start": (1,), "position": (2,)}
    venv.seed(SEED)
    obs = venv.reset()
    rng = np.random.default_rng(0)
    for _ in range(6):
        assert_rows_structure(venv, obs)
        obs, *_ = venv.step(random_actions(rng, venv.num_envs))


def assert_rows_structure(venv: AgentVecEnv, obs: Obs) -> None:
    n = venv.num_envs
    for key, space in venv.observation_space.spaces.items():
        assert obs[key].shape == (n, *space.shape), key
    for row in range(n):
        assert venv.observation_space.contains(row_obs(obs, row))
    instance = venv.agent_instance
    instance_start = obs["instance_start"][:, 0]
    assert instance_start.tolist() == venv.env_row_starts[instance].tolist()
    mask = obs["neighbor_agents"] >= 0
    np.testing.assert_array_equal(obs["slot_mask"], mask.astype(np.float32))
    assert (obs["neighbor_rows"][:, 0] == np.arange(n)).all()  # slot 0 is the agent itself
    rows = np.broadcast_to(instance_start[:, None], mask.shape)
    np.testing.assert_array_equal(obs["neighbor_rows"][mask], obs["neighbor_agents"][mask] + rows[mask])
    assert (obs["neighbor_rows"][~mask] == -1).all() and (obs["neighbor_agents"][~mask] == -1).all()
    assert (instance[obs["neighbor_rows"][mask]] == np.broadcast_to(instance[:, None], mask.shape)[mask]).all()
    assert (obs["neighbor_agents"] < venv.agent_counts[instance][:, None]).all()
    map_shapes = np.array([shape for shape, _ in LAYOUT])[instance]
    assert (obs["position"] >= 0).all() and (obs["position"] < map_shapes).all()
    np.testing.assert_array_equal(obs["position"], venv.positions)


# ---------------------------------------------------------------------------------------------------------- equivalence
EQUIVALENCE_FNS = {
    "fixed": [fixed(2, (6, 6), seed=1, max_steps=7), fixed(5, (9, 7), seed=2, max_steps=5),
              fixed(1, (5, 5), seed=4, max_steps=9)],
    "sampled": [sampled(2, (6, 6), max_steps=7), sampled(5, (9, 7), max_steps=5), sampled(1, (5, 5), max_steps=9)],
}


def stack_singles(singles: Sequence[POMAPFEnv], single_obs: Sequence[Obs]) -> Obs:
    """The rows the stand-alone environments make together: their observations and positions, concatenated."""
    stacked = {key: np.concatenate([o[key] for o in single_obs]) for key in AGENT_KEYS}
    stacked["position"] = np.concatenate([env.positions for env in singles])
    return stacked


def assert_rows_match(obs: Obs, singles: Sequence[POMAPFEnv], single_obs: Sequence[Obs]) -> None:
    expected = stack_singles(singles, single_obs)
    for key, value in expected.items():
        np.testing.assert_array_equal(obs[key], value, err_msg=key)


@pytest.mark.parametrize("kind", sorted(EQUIVALENCE_FNS))
def test_rows_equal_stand_alone_envs_stepped_with_the_same_actions(kind: str) -> None:
    fns = EQUIVALENCE_FNS[kind]
    venv = AgentVecEnv(fns)
    venv.seed(SEED)
    obs = venv.reset()
    singles = [fn() for fn in fns]
    single_obs = [env.reset(seed=SEED + int(start))[0] for env, start in zip(singles, venv.env_row_starts)]
    assert_rows_match(obs, singles, single_obs)
    rng = np.random.default_rng(1)
    ended = 0
    for _ in range(16):
        actions = random_actions(rng, venv.num_envs)
        obs, rewards, dones, infos = venv.step(actions)
        for k, env in enumerate(singles):
            rows = rows_of(venv, k)
            single_obs[k], single_rewards, terminated, truncated, _ = env.step(actions[rows])
            np.testing.assert_array_equal(rewards[rows], single_rewards)
            assert (dones[rows] == (terminated or truncated)).all()
            if terminated or truncated:
                ended += 1
                terminal = {key: np.stack([infos[r]["terminal_observation"][key] for r in range(rows.start, rows.stop)])
                            for key in AGENT_KEYS}
                assert data_equivalence(terminal, {key: single_obs[k][key] for key in AGENT_KEYS}, exact=True)
                single_obs[k], _ = env.reset()
        assert_rows_match(obs, singles, single_obs)
    assert ended >= 3  # the step limits (7, 5, 9) make every instance reset at least once


# ---------------------------------------------------------------------------------------------------------- auto-reset
def assert_episode_info(info: dict[str, Any], steps: Sequence[Step], row: int, truncated: bool) -> None:
    episode = info["episode"]
    assert set(episode) == {"r", "l", "t"} and episode["t"] >= 0
    assert episode["l"] == len(steps)
    assert episode["r"] == pytest.approx(float(np.sum([s.rewards[row] for s in steps], dtype=np.float64)), rel=1e-6)
    assert info["TimeLimit.truncated"] is truncated


def test_termination_ends_all_rows_of_the_instance_only(autoreset_run: tuple[AgentVecEnv, Obs, list[Step]]) -> None:
    venv, _, steps = autoreset_run
    assert not steps[0].dones.any()
    assert steps[1].dones.tolist() == [True, True, False, False, False, False, False]
    infos = steps[1].infos
    assert all(info == {} for info in infos[2:])
    for agent, row in enumerate((0, 1)):
        info = infos[row]
        assert_episode_info(info, steps[:2], row, truncated=False)
        metrics = info["episode_metrics"]
        assert metrics["success"] is True and metrics["steps"] == 2 and metrics["collisions"] == 1
        assert metrics["completion_times"].tolist() == [2, 1] and metrics["avg_step"] == 1.5
        assert info["completion_time"] == [2, 1][agent]
        terminal = info["terminal_observation"]
        assert_row_obs_in_space(venv.observation_space, terminal)
        np.testing.assert_array_equal(terminal["position"], QUICK_GOALS[agent])
    # the returned observation is the new episode's: the agents are back on their starts
    np.testing.assert_array_equal(steps[1].obs["position"][:2], QUICK_STARTS)


def test_truncation_marks_time_limit_and_keeps_the_pre_reset_observation(
    autoreset_run: tuple[AgentVecEnv, Obs, list[Step]],
) -> None:
    venv, _, steps = autoreset_run
    assert not steps[1].dones[2:].any()
    assert steps[2].dones.tolist() == [False, False, True, True, True, False, False]
    before = steps[1].obs  # every agent of the instance stayed, so its last observation equals the one before
    for row in (2, 3, 4):
        info = steps[2].infos[row]
        assert_episode_info(info, steps[:3], row, truncated=True)
        metrics = info["episode_metrics"]
        assert metrics["success"] is False and metrics["steps"] == 3 and metrics["max_steps"] == 3
        assert metrics["completion_times"].tolist() == [3, 3, 3] and metrics["avg_step"] == 3.0
        assert metrics["collisions"] == 0 and info["completion_time"] == 3
        terminal = info["terminal_observation"]
        assert_row_obs_in_space(venv.observation_space, terminal)
        assert data_equivalence(terminal, row_obs(before, row), exact=True)
        assert not data_equivalence(terminal, row_obs(steps[2].obs, row), exact=True)  # a new random instance


# ---------------------------------------------------------------------------------------------------------- SB3
def test_vec_monitor_reports_every_episode() -> None:
    venv = VecMonitor(AgentVecEnv([sampled(2, (5, 5), max_steps=4), sampled(3, (6, 6), max_steps=6)]))
    venv.seed(SEED)
    venv.reset()
    rng = np.random.default_rng(0)
    returns, lengths = np.zeros(venv.num_envs), np.zeros(venv.num_envs, dtype=int)
    episodes = np.zeros(venv.num_envs, dtype=int)
    for _ in range(13):
        _, rewards, dones, infos = venv.step(random_actions(rng, venv.num_envs))
        returns += rewards
        lengths += 1
        for row in np.flatnonzero(dones):
            assert infos[row]["episode"]["r"] == pytest.approx(returns[row], rel=1e-5)
            assert infos[row]["episode"]["l"] == lengths[row]
        episodes += dones
        returns[dones], lengths[dones] = 0.0, 0
    assert (episodes >= 2).all()


def test_evaluate_policy_runs_the_requested_episodes() -> None:
    max_steps = 5
    venv = VecMonitor(AgentVecEnv([sampled(2, (5, 5), max_steps=max_steps), sampled(1, (4, 4), max_steps=max_steps)]))
    rewards, lengths = evaluate_policy(RandomPolicy(), venv, n_eval_episodes=2 * venv.num_envs, return_episode_rewards=True)
    assert len(rewards) == len(lengths) == 2 * venv.num_envs
    assert all(1 <= length <= max_steps for length in lengths)
    assert np.isfinite(rewards).all()


def test_dqn_learns_on_the_rows() -> None:
    venv = AgentVecEnv([sampled(2, (5, 5), max_steps=8), sampled(3, (6, 6), max_steps=8)])
    model = DQN("MultiInputPolicy", venv, learning_starts=50, buffer_size=1000, train_freq=2, batch_size=16,
                policy_kwargs={"net_arch": [16]}, device="cpu", seed=0)
    model.learn(total_timesteps=300)
    assert model.num_timesteps >= 300 and model.replay_buffer.size() > 0
    actions, _ = model.predict(venv.reset(), deterministic=True)
    assert actions.shape == (venv.num_envs,) and ((actions >= 0) & (actions < N_ACTIONS)).all()


# ---------------------------------------------------------------------------------------------------------- seeding
def test_seed_makes_reset_and_trajectories_reproducible() -> None:
    venv = AgentVecEnv([sampled(2, (6, 6), max_steps=3), sampled(3, (5, 5), max_steps=4)])
    first, again = trajectory(venv, SEED), trajectory(venv, SEED)
    assert data_equivalence(first, again, exact=True)
    assert not data_equivalence(first[0], trajectory(venv, SEED + 1)[0], exact=True)


def test_seed_is_kept_for_the_next_reset_across_auto_resets() -> None:
    venv = AgentVecEnv([sampled(2, (6, 6), max_steps=1), sampled(3, (5, 5))])
    venv.seed(SEED)
    expected = venv.reset()
    venv.seed(SEED)  # as DummyVecEnv: the seeds wait for the next reset(), auto-resets do not use them
    venv.step(np.full(venv.num_envs, STAY))  # environment 0 truncates and resets itself
    assert data_equivalence(venv.reset(), expected, exact=True)


def test_reset_options_are_not_used_by_auto_resets() -> None:
    venv = AgentVecEnv([sampled(2, (5, 5), max_steps=1)])
    venv.seed(SEED)
    venv.reset()
    venv.set_options({"grid": QUICK_GRID, "starts": QUICK_STARTS, "goals": QUICK_GOALS})  # for the next reset()
    positions = [venv.step(np.full(venv.num_envs, STAY))[0]["position"] for _ in range(3)]  # three auto-resets
    assert not all(np.array_equal(p, QUICK_STARTS) for p in positions)  # as DummyVecEnv: new random instances


# ---------------------------------------------------------------------------------------------------------- attributes
def test_get_and_set_attr_map_rows_to_their_environment(layout_venv: AgentVecEnv) -> None:
    venv = layout_venv
    assert venv.get_attr("num_agents") == [2, 2, 5, 5, 5, 5, 5, 1]
    assert venv.get_attr("num_agents", indices=[7, 3]) == [1, 5]
    venv.set_attr("tag", "mid", indices=[3])
    assert venv.get_attr("tag", indices=range(2, 7)) == ["mid"] * 5
    assert venv.envs[1].tag == "mid" and not hasattr(venv.envs[0], "tag") and not hasattr(venv.envs[2], "tag")


def test_env_method_calls_each_distinct_environment_once() -> None:
    venv = AgentVecEnv([functools.partial(CountingEnv, QUICK_GRID, QUICK_STARTS, QUICK_GOALS, fov_size=FOV),
                        functools.partial(CountingEnv, np.zeros((4, 4), dtype=bool), num_agents=1, fov_size=FOV)])
    assert venv.env_method("count_call", 7, scale=2) == [(2, 14), (2, 14), (1, 14)]
    assert [env.calls for env in venv.envs] == [1, 1]
    assert venv.env_method("count_call", 1, indices=[0, 1]) == [(2, 1), (2, 1)]
    assert [env.calls for env in venv.envs] == [2, 1]


# ---------------------------------------------------------------------------------------------------------- rendering
def test_render_ansi_gives_one_block_per_instance() -> None:
    venv = AgentVecEnv(layout_fns(render_mode="ansi"))
    venv.reset()
    blocks = venv.render("ansi").split("\n\n")
    assert len(blocks) == venv.num_instances
    for (shape, _), block, env in zip(LAYOUT, blocks, venv.envs):
        lines = block.split("\n")
        assert len(lines) == shape[0] and {len(line) for line in lines} == {shape[1]}
        assert block == env.render()


def test_get_images_gives_one_image_per_instance() -> None:
    venv = AgentVecEnv(layout_fns(render_mode="rgb_array"))
    venv.reset()
    images = venv.get_images()
    assert len(images) == venv.num_instances
    cells = set()
    for (shape, _), image, env in zip(LAYOUT, images, venv.envs):
        assert image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8
        assert image.shape[0] % shape[0] == 0 and image.shape[0] // shape[0] == image.shape[1] // shape[1]
        cells.add(image.shape[0] // shape[0])
        np.testing.assert_array_equal(image, env.render())
    assert len(cells) == 1  # one cell size for every map


def test_render_rgb_array_tiles_same_size_maps() -> None:
    venv = AgentVecEnv([sampled(2, (6, 6), render_mode="rgb_array"), sampled(1, (6, 6), render_mode="rgb_array")])
    venv.reset()
    height, width, _ = venv.get_images()[0].shape
    assert venv.render("rgb_array").shape == (2 * height, width, 3)


def test_render_rgb_array_with_maps_of_different_sizes() -> None:
    venv = AgentVecEnv(layout_fns(render_mode="rgb_array"))
    venv.reset()
    image = venv.render("rgb_array")
    assert isinstance(image, np.ndarray) and image.ndim == 3


# ---------------------------------------------------------------------------------------------------------- instance views
def assert_views_match(venv: AgentVecEnv) -> None:
    """Every instance view of ``venv`` reads what its environment holds: rows, map, goals, distances, cells, step."""
    views = venv.instance_views()
    assert [view.index for view in views] == list(range(venv.num_instances))
    assert [view.rows for view in views] == venv.layout.slices()
    for view, env in zip(views, venv.envs):
        own = env.instance_views()
        assert len(own) == 1 and own[0].rows == env.layout.slice(0) and own[0].step == view.step
        assert view.instance is env.instance and own[0].instance is env.instance
        np.testing.assert_array_equal(view.positions, venv.positions[view.rows])
        np.testing.assert_array_equal(view.positions, env.positions)
        np.testing.assert_array_equal(view.grid, env.instance.grid)
        np.testing.assert_array_equal(view.goals, env.instance.goals)
        np.testing.assert_array_equal(view.distances, env.instance.distances)
        np.testing.assert_array_equal(view.on_goal, venv.on_goal[view.rows])
        assert view.num_agents == view.rows.stop - view.rows.start


def test_instance_views_follow_the_state_through_steps_and_auto_resets() -> None:
    venv = AgentVecEnv(autoreset_fns())
    venv.seed(SEED)
    venv.reset()
    assert [view.step for view in venv.instance_views()] == [0, 0, 0]
    assert_views_match(venv)
    for t in range(4):
        venv.step(autoreset_actions(venv.num_envs, t))
        assert_views_match(venv)
    assert [view.step for view in venv.instance_views()] == [2, 1, 4]  # the quick instance and rows 2-4 restarted


def test_a_stand_alone_env_views_its_own_instance() -> None:
    env = POMAPFEnv(QUICK_GRID, QUICK_STARTS, QUICK_GOALS, fov_size=FOV)
    with pytest.raises(RuntimeError, match="reset"):
        env.instance_views()
    _, info = env.reset()
    env.step(np.array(QUICK_SCRIPT[0]))
    (view,) = env.instance_views()
    assert view.index == 0 and view.rows == slice(0, 2) and view.step == 1 and not env.attached
    np.testing.assert_array_equal(view.positions, env.positions)
    np.testing.assert_array_equal(view.goals, QUICK_GOALS)


def test_sample_episode_seeds_like_reset() -> None:
    env = make_random_pomapf(3, (6, 6), fov_size=FOV)
    first = env.sample_episode(seed=SEED)
    again = env.sample_episode(seed=SEED)
    np.testing.assert_array_equal(first.grid, again.grid)
    np.testing.assert_array_equal(first.starts, again.starts)
    env.reset(seed=SEED)
    np.testing.assert_array_equal(env.instance.starts, first.starts)


def test_an_environment_that_changes_its_number_of_agents_is_refused() -> None:
    venv = AgentVecEnv([sampled(2, (5, 5))])
    venv.envs[0].num_agents = 3
    with pytest.raises(RuntimeError, match="agent counts changed"):
        venv.reset()


# ---------------------------------------------------------------------------------------------------------- bad input
def test_wrong_action_shape_raises_and_leaves_the_state_alone(layout_venv: AgentVecEnv) -> None:
    venv = layout_venv
    venv.reset()
    positions = venv.positions
    for bad in (np.zeros(venv.num_envs + 1, dtype=int), np.zeros((venv.num_envs, 2), dtype=int)):
        with pytest.raises(ValueError, match="one action per row"):
            venv.step(bad)
    np.testing.assert_array_equal(venv.positions, positions)
    venv.step(np.full(venv.num_envs, STAY))  # still usable


def test_step_before_reset_raises(layout_venv: AgentVecEnv) -> None:
    with pytest.raises(RuntimeError, match="reset"):
        layout_venv.step(np.full(layout_venv.num_envs, STAY))


def test_mixing_fov_sizes_raises() -> None:
    with pytest.raises(ValueError, match="fov_size"):
        AgentVecEnv([sampled(2, (6, 6)), functools.partial(make_random_pomapf, 2, 6, fov_size=FOV + 2)])


def test_mixing_vertex_conflict_rules_raises() -> None:
    with pytest.raises(ValueError, match="vertex_conflicts"):
        AgentVecEnv([sampled(2, (6, 6)),
                     functools.partial(make_random_pomapf, 2, 6, fov_size=FOV, vertex_conflicts="cancel_all")])


@pytest.mark.parametrize("rule", ["lowest_index", "cancel_all"])
def test_the_vertex_conflict_rule_reaches_the_shared_batch(rule: str) -> None:
    grid = np.zeros((1, 3), dtype=bool)  # agents 0 and 1 both move into the middle cell
    starts, goals = np.array([[0, 0], [0, 2]]), np.array([[0, 2], [0, 0]])
    venv = AgentVecEnv([lambda: POMAPFEnv(grid, starts, goals, vertex_conflicts=rule)])
    venv.reset()
    venv.step(np.array([RIGHT, LEFT]))
    moved = (venv.positions != np.array([[0, 0], [0, 2]])).any(axis=1).tolist()
    assert moved == ([True, False] if rule == "lowest_index" else [False, False])


def test_non_pomapf_environment_raises() -> None:
    with pytest.raises(TypeError, match="POMAPFEnv"):
        AgentVecEnv([sampled(2, (6, 6)), EndsAtOnce])


def test_empty_env_list_raises() -> None:
    with pytest.raises(ValueError, match="at least one"):
        AgentVecEnv([])


# ---------------------------------------------------------------------------------------------------------- AgentGymVectorEnv
def test_vector_env_spaces_metadata_and_api_types() -> None:
    env = AgentGymVectorEnv(layout_fns())
    n = env.num_envs
    assert n == 8 and env.single_observation_space == env.vec_env.observation_space
    assert env.single_action_space == spaces.Discrete(N_ACTIONS)
    assert env.observation_space == batch_space(env.single_observation_space, n)
    assert env.action_space == spaces.MultiDiscrete(np.full(n, N_ACTIONS))
    assert env.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    obs, infos = env.reset(seed=SEED)
    assert infos == {} and env.observation_space.contains(obs)
    env.action_space.seed(0)
    for _ in range(4):
        obs, rewards, terminations, truncations, infos = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs) and rewards.shape == (n,)
        assert terminations.shape == truncations.shape == (n,) and terminations.dtype == truncations.dtype == np.bool_
    env.close()
    assert env.closed


def reference_same_step_infos() -> dict[str, Any]:
    """The infos gymnasium's SyncVectorEnv gives with same-step autoreset on the step where every episode ends."""
    reference = SyncVectorEnv([EndsAtOnce, EndsAtOnce], autoreset_mode=AutoresetMode.SAME_STEP)
    reference.reset(seed=0)
    return reference.step(np.zeros(2, dtype=np.int64))[4]


def assert_same_step_layout(infos: dict[str, Any], done: np.ndarray, space: spaces.Dict) -> None:
    """``infos`` is laid out like SyncVectorEnv's (same keys, types, masks) for the rows ``done``."""
    reference = reference_same_step_infos()
    assert set(reference) <= set(infos)
    assert infos["final_obs"].dtype == reference["final_obs"].dtype == object
    for key in ("_final_obs", "_final_info"):
        assert infos[key].dtype == reference[key].dtype and infos[key].tolist() == done.tolist()
    assert isinstance(infos["final_info"], dict) and isinstance(reference["final_info"], dict)
    for row, final in enumerate(infos["final_obs"]):
        if done[row]:
            assert_row_obs_in_space(space, final)
        else:
            assert final is None


def test_vector_env_same_step_autoreset() -> None:
    env = AgentGymVectorEnv(autoreset_fns())
    n = env.num_envs
    env.reset(seed=SEED)
    steps = [env.step(autoreset_actions(n, t)) for t in range(3)]
    assert steps[0][4] == {} and not (steps[0][2] | steps[0][3]).any()
    obs, _, terminations, truncations, infos = steps[1]
    assert terminations.tolist() == [True, True] + [False] * 5 and not truncations.any()
    assert_same_step_layout(infos, terminations, env.single_observation_space)
    np.testing.assert_array_equal(np.stack([infos["final_obs"][r]["position"] for r in (0, 1)]), QUICK_GOALS)
    np.testing.assert_array_equal(obs["position"][:2], QUICK_STARTS)  # reset within the step
    final = infos["final_info"]
    assert final["episode"]["l"][:2].tolist() == [2, 2] and final["_episode"].tolist() == terminations.tolist()
    assert final["completion_time"][:2].tolist() == [2, 1] and final["episode_metrics"]["success"][:2].all()
    _, _, terminations, truncations, infos = steps[2]
    assert truncations.tolist() == [False, False, True, True, True, False, False] and not terminations.any()
    assert_same_step_layout(infos, truncations, env.single_observation_space)
    assert "TimeLimit.truncated" not in infos["final_info"] and "terminal_observation" not in infos["final_info"]


def test_vector_env_works_with_gymnasium_vector_wrappers() -> None:
    env = RecordEpisodeStatistics(AgentGymVectorEnv([sampled(2, (5, 5), max_steps=3), sampled(3, (6, 6), max_steps=4)]))
    env.reset(seed=SEED)
    env.action_space.seed(0)
    finished = 0
    for _ in range(9):
        *_, terminations, truncations, infos = env.step(env.action_space.sample())
        done = terminations | truncations
        if done.any():
            mine = infos["final_info"]["episode"]
            np.testing.assert_allclose(infos["episode"]["r"][done], mine["r"][done], rtol=1e-5)
            np.testing.assert_array_equal(infos["episode"]["l"][done], mine["l"][done])
            finished += int(done.sum())
    assert finished == env.episode_count > 0
    listed = DictInfoToList(AgentGymVectorEnv([quick()]))
    listed.reset()
    listed.step(np.array(QUICK_SCRIPT[0]))
    rows = listed.step(np.array(QUICK_SCRIPT[1]))[4]
    assert len(rows) == 2 and all(set(row) == {"final_obs", "final_info"} for row in rows)
    assert [row["final_info"]["completion_time"] for row in rows] == [2, 1]


def test_vector_env_seeding_matches_agent_vec_env() -> None:
    env = AgentGymVectorEnv(layout_fns())
    first, _ = env.reset(seed=SEED)
    assert data_equivalence(first, env.reset(seed=SEED)[0], exact=True)
    assert not data_equivalence(first, env.reset(seed=SEED + 1)[0], exact=True)
    venv = AgentVecEnv(layout_fns())
    venv.seed(SEED)
    assert data_equivalence(first, venv.reset(), exact=True)
    per_row = env.reset(seed=[SEED + row for row in range(env.num_envs)])[0]
    assert data_equivalence(first, per_row, exact=True)
    with pytest.raises(ValueError, match="one seed per row"):
        env.reset(seed=[SEED])
    with pytest.raises(ValueError, match="partial resets"):
        env.reset(options={"reset_mask": np.ones(env.num_envs, dtype=bool)})


def test_vector_env_reset_options_fix_the_instance() -> None:
    env = AgentGymVectorEnv([quick(), sampled(2, (5, 5))])
    goals = np.array([[1, 1], [0, 2]])
    obs, _ = env.reset(options={"grid": QUICK_GRID, "starts": QUICK_GOALS, "goals": goals})
    np.testing.assert_array_equal(obs["position"], np.concatenate([QUICK_GOALS, QUICK_GOALS]))


def test_vector_env_render_attributes_and_from_vec_env() -> None:
    venv = AgentVecEnv(layout_fns(render_mode="ansi"))
    env = AgentGymVectorEnv.from_vec_env(venv)
    assert env.vec_env is venv and env.num_envs == venv.num_envs and env.render_mode == "ansi"
    env.reset(seed=SEED)
    assert env.render() == tuple(venv.render("ansi").split("\n\n"))
    assert env.get_attr("num_agents") == env.call("num_agents") == (2, 2, 5, 5, 5, 5, 5, 1)
    env.set_attr("tag", ["a", "a"] + ["b"] * 5 + ["c"])
    assert [e.tag for e in venv.envs] == ["a", "b", "c"]
    with pytest.raises(ValueError, match="share environment 1"):
        env.set_attr("tag", ["a", "a", "b", "x", "b", "b", "b", "c"])
    with pytest.raises(TypeError, match="AgentVecEnv"):
        AgentGymVectorEnv.from_vec_env(env)  # type: ignore[arg-type]
