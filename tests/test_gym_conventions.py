"""gymnasium conventions: what ``gym.make`` returns for the POMAPF ids works in AgentVecEnv and SACHA, exactly as a
user writes it; its TimeLimit sets the step limit; other wrappers and one env object used twice are clear errors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import TimeLimit

import sb3_sacha  # noqa: F401 - registers the ids
from sb3_sacha import SACHA, AgentVecEnv
from sb3_sacha.envs import AgentGymVectorEnv, POMAPFEnv, load_scen
from sb3_sacha.envs.config import STAY

SMALL = {"features_extractor_kwargs": {"features_dim": 32, "channels": 8, "num_heads": 2}}


def stay_until_done(venv: AgentVecEnv, limit: int = 1000) -> tuple[int, list[dict]]:
    """Step ``venv`` (one instance) with the stay action until its episode ends; (steps, infos of the last step)."""
    venv.reset()
    for step in range(1, limit + 1):
        _, _, dones, infos = venv.step(np.full(venv.num_envs, STAY))
        if dones.any():
            return step, infos
    raise AssertionError(f"no episode end in {limit} steps")


def test_agent_vec_env_takes_gym_make() -> None:
    venv = AgentVecEnv([lambda: gym.make("POMAPF-v0", num_agents=4, map_size=8, density=0.15)])
    obs = venv.reset()
    assert venv.num_envs == 4 and obs["fov"].shape == (4, 3, 3, 9, 9)
    assert isinstance(venv.envs[0], POMAPFEnv)
    venv.step(np.full(4, STAY))


def test_agent_vec_env_takes_several_gym_make_envs() -> None:
    venv = AgentVecEnv([lambda: gym.make("POMAPF-v0", num_agents=4, map_size=8, density=0.15) for _ in range(8)])
    assert venv.num_envs == 32 and len({id(env) for env in venv.envs}) == 8


def test_the_time_limit_of_gym_make_truncates_the_episode() -> None:
    venv = AgentVecEnv([lambda: gym.make("POMAPF-v0", num_agents=4, map_size=8, density=0.15, max_episode_steps=5)])
    venv.seed(0)
    steps, infos = stay_until_done(venv)
    assert steps == 5 and venv.envs[0].max_episode_steps == 5
    assert all(info["TimeLimit.truncated"] for info in infos) and infos[0]["episode"]["l"] == 5
    assert infos[0]["episode_metrics"]["max_steps"] == 5
    assert venv.env_is_wrapped(TimeLimit) == [True] * 4


def test_a_time_limit_above_the_envs_own_wins() -> None:
    # gym.make keeps max_episode_steps for its TimeLimit, so the env keeps its default 256: the wrapper's 300 wins
    venv = AgentVecEnv([lambda: gym.make("POMAPF-v0", num_agents=2, map_size=6, density=0.0, max_episode_steps=300)])
    venv.seed(0)
    assert stay_until_done(venv)[0] == 300
    venv = AgentVecEnv([lambda: TimeLimit(POMAPFEnv(np.zeros((6, 6), bool), num_agents=2, max_episode_steps=4), 9)])
    venv.seed(0)
    assert stay_until_done(venv)[0] == 9


def test_without_a_time_limit_the_envs_own_limit_stays() -> None:
    venv = AgentVecEnv([lambda: gym.make("POMAPF-v0", num_agents=2, map_size=6, density=0.0)])
    assert venv.envs[0].max_episode_steps == 256 and venv.env_is_wrapped(TimeLimit) == [False, False]
    venv = AgentVecEnv([lambda: POMAPFEnv(np.zeros((6, 6), bool), num_agents=2, max_episode_steps=7)])
    venv.seed(0)
    assert stay_until_done(venv)[0] == 7


def test_the_movingai_id_through_gym_make() -> None:
    venv = AgentVecEnv([lambda: gym.make("POMAPF-MovingAI-v0", map="den312d", scen="den312d-dev-1", num_agents=8,
                                         max_episode_steps=20)])
    venv.reset()
    starts, _ = load_scen("den312d-dev-1", 8)
    np.testing.assert_array_equal(venv.positions, starts)
    steps, infos = stay_until_done(venv)
    assert steps == 20 and infos[0]["episode_metrics"]["max_steps"] == 20


def test_gym_make_with_the_env_checker_is_accepted() -> None:
    venv = AgentVecEnv([lambda: gym.make("POMAPF-v0", num_agents=4, map_size=8, density=0.15, disable_env_checker=False)])
    assert venv.num_envs == 4


def test_agent_vector_env_takes_gym_make() -> None:
    env = AgentGymVectorEnv([lambda: gym.make("POMAPF-v0", num_agents=4, map_size=8, density=0.15, max_episode_steps=5)])
    assert env.num_envs == 4 and env.vec_env.envs[0].max_episode_steps == 5


@pytest.mark.parametrize(("wrap", "name"), [
    (gym.wrappers.FlattenObservation, "FlattenObservation"),
    (lambda env: gym.wrappers.TransformReward(env, lambda r: 2 * r), "TransformReward"),
    (gym.wrappers.RecordEpisodeStatistics, "RecordEpisodeStatistics"),
])
def test_other_wrappers_are_refused_by_name(wrap, name) -> None:
    with pytest.raises(TypeError, match=f"environment 0 is wrapped in {name}"):
        AgentVecEnv([lambda: wrap(gym.make("POMAPF-v0", num_agents=4, map_size=8, density=0.15))])


def test_a_non_mapf_env_is_refused() -> None:
    with pytest.raises(TypeError, match="environment 0 is a CartPoleEnv, AgentVecEnv needs POMAPFEnv"):
        AgentVecEnv([lambda: gym.make("CartPole-v1")])


def test_the_same_env_object_twice_is_refused() -> None:
    env = gym.make("POMAPF-v0", num_agents=4, map_size=8, density=0.15)
    with pytest.raises(ValueError, match="environments 0 and 1 are the same POMAPFEnv object"):
        AgentVecEnv([lambda: env, lambda: env])
    with pytest.raises(ValueError, match="environments 0 and 2 are the same"):
        AgentVecEnv([lambda: env, lambda: gym.make("POMAPF-v0", num_agents=2), lambda: env.unwrapped])
    with pytest.raises(ValueError, match="same POMAPFEnv object"):
        AgentVecEnv([lambda: env for _ in range(8)])


def test_sacha_takes_gym_make() -> None:
    model = SACHA("AttnPolicy", gym.make("POMAPF-v0", num_agents=4, map_size=8, density=0.15, max_episode_steps=16),
                  learning_starts=16, batch_size=8, buffer_size=200, seed=0, policy_kwargs=SMALL)
    assert isinstance(model.env, AgentVecEnv) and model.n_envs == 4
    assert model.env.envs[0].max_episode_steps == 16
    model.learn(80)
    assert model.num_timesteps >= 80


def test_sacha_refuses_a_wrapper_it_would_bypass() -> None:
    with pytest.raises(TypeError, match="FlattenObservation"):
        SACHA("AttnPolicy", gym.wrappers.FlattenObservation(gym.make("POMAPF-v0", num_agents=4, map_size=8, density=0.15)),
              policy_kwargs=SMALL)
